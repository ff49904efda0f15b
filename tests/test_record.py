"""The run log (opspace.sim.Recorder): each sample holds the plant's state as MuJoCo has it at
that step (time, qpos, qvel, ctrl, mocap poses) plus the channels, and log.npz holds the same."""

from __future__ import annotations

import numpy as np
import pytest

from opspace import robots
from opspace.robots import humanoid as hm
from opspace.sim import Plant, Recorder


@pytest.mark.parametrize("scene", ["humanoid", "room"])
def test_samples_are_the_plant_state_of_their_step(scene, tmp_path):
    """Random controls and mocap poses each step: every recorded row equals the MjData fields
    read at that step (mocap only in a scene that has mocap bodies); a channel holds what was
    given; log.npz loads back equal; samples beyond ``steps`` are dropped."""
    xml = hm.humanoid_scene(tuple(hm.BOX_START)) if scene == "humanoid" else \
        robots.platform_room(poses=[(0.0, 0.0, 0.0)])
    plant = Plant(xml)
    plant.reset("home")
    m, d = plant.model, plant.data
    steps = 6
    rec = Recorder(plant, steps)
    rec.channel("x", (2,))
    rng = np.random.default_rng(1)
    expected = []
    for _ in range(steps + 2):
        d.ctrl[:] = rng.uniform(-1.0, 1.0, m.nu)
        if m.nmocap:
            d.mocap_pos[:] = rng.normal(size=(m.nmocap, 3))
        x = rng.normal(size=2)
        rec.record(x=x)
        expected.append({"time": d.time, "qpos": d.qpos.copy(), "qvel": d.qvel.copy(),
                         "ctrl": d.ctrl.copy(), "x": x, **({"mocap_pos": d.mocap_pos.copy(),
                                                            "mocap_quat": d.mocap_quat.copy()}
                                                           if m.nmocap else {})})
        plant.step()
    log = rec.log()
    assert rec.n == steps and set(log) == set(expected[0])
    assert ("mocap_pos" in log) == (scene == "humanoid")
    for i in range(steps):
        for k, v in expected[i].items():
            np.testing.assert_array_equal(log[k][i], v)
    saved = np.load(rec.save(tmp_path))
    for k, v in log.items():
        np.testing.assert_array_equal(saved[k], v)
        assert saved[k].shape == v.shape
