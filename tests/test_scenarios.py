"""Scenario runs: the run folder, determinism, replay from scene.xml + log.npz, the CLI."""

import json

import mujoco
import numpy as np
import pytest

from opspace import scenarios
from opspace.cli import main as cli_main


@pytest.fixture(scope="module")
def reach_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reach")
    metrics = scenarios.run("reach", scenarios.RunConfig(out=out, duration=0.6, progress=False,
                                                         video=False))
    return out, metrics


def test_run_folder_is_complete(reach_run):
    out, metrics = reach_run
    for name in ("scene.xml", "log.npz", "log.mcap", "metrics.json", "meta.json", "report.html"):
        assert (out / name).is_file(), name
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["ee_rms_err_m"] == pytest.approx(metrics["ee_rms_err_m"])
    log = np.load(out / "log.npz")
    assert log["qpos"].shape[0] == log["time"].shape[0] == 600
    np.testing.assert_allclose(np.diff(log["time"]), 0.001, atol=1e-12)  # 1 kHz servo


def test_reach_log_is_the_line_and_the_kinematics_of_the_logged_configurations(reach_run):
    """reach samples its line once and derives channels after the run: each logged target is the
    minimum-jerk line at the logged time, and each logged effector position, base position and
    arm deviation is the forward kinematics (Pinocchio, fresh data) of the logged qpos and its
    arm's distance to the nominal posture."""
    from opspace.recipes import Q_ARM
    from opspace.scenarios import reach
    from opspace.trajectory import min_jerk

    out, _ = reach_run
    log = np.load(out / "log.npz")
    s = reach.ReachSession(duration=0.6, record=False)
    for i in (0, 1, 299, 599):
        q = log["qpos"][i, s.port.qadr]
        x_d = min_jerk(s.x0, s.x0 + reach.MOVE, reach.MOVE_TIME, float(log["time"][i]))[0]
        np.testing.assert_allclose(log["ee_target"][i], x_d, atol=1e-12)
        x = s.model.frame_pose(q, s.task.position.frame)[0]
        np.testing.assert_allclose(log["ee_pos"][i], x, atol=1e-9)
        assert log["ee_err"][i] == pytest.approx(np.linalg.norm(x - x_d), abs=1e-9)
        np.testing.assert_array_equal(log["base_xy"][i], q[:2])
        assert log["arm_dev"][i] == pytest.approx(np.linalg.norm(q[s.arm_idx] - Q_ARM), rel=1e-12)


def test_log_replays_in_plain_mujoco(reach_run):
    """scene.xml + log.npz reproduce the run: re-simulating from logged state and ctrl matches."""
    out, _ = reach_run
    m = mujoco.MjModel.from_xml_path(str(out / "scene.xml"))
    d = mujoco.MjData(m)
    log = np.load(out / "log.npz")
    for i in (0, 250, 598):
        d.qpos[:], d.qvel[:], d.ctrl[:] = log["qpos"][i], log["qvel"][i], log["ctrl"][i]
        d.time = log["time"][i]
        mujoco.mj_step(m, d)
        np.testing.assert_allclose(d.qpos, log["qpos"][i + 1], atol=1e-10)


def test_same_seed_same_log(reach_run, tmp_path):
    out, _ = reach_run
    scenarios.run("reach", scenarios.RunConfig(out=tmp_path, duration=0.6, progress=False,
                                               video=False))
    a, b = np.load(out / "log.npz"), np.load(tmp_path / "log.npz")
    assert set(a.files) == set(b.files)
    for k in a.files:
        np.testing.assert_array_equal(a[k], b[k])
    assert (out / "log.mcap").read_bytes() == (tmp_path / "log.mcap").read_bytes()


def test_cli_reports_errors_by_type(capsys):
    assert cli_main(["run", "no-such-scenario"]) == 2
    err = capsys.readouterr().err
    assert "ConfigError" in err and "no-such-scenario" in err and "reach" in err
    assert cli_main(["list"]) == 0
    assert "reach" in capsys.readouterr().out


def test_scene_xml_is_the_plant_even_after_other_models_load(tmp_path):
    """scene.xml is the plant's MJCF, whatever MuJoCo loaded afterwards in the same process."""
    from opspace import robots
    from opspace.sim import Plant

    plant = Plant(robots.platform_room(poses=[(0.0, 0.0, 0.0)]))
    robots.puma560()  # loads another MJCF through MuJoCo
    plant.save_xml(tmp_path / "scene.xml")
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "scene.xml"))
    assert (m.nq, m.nbody, m.ngeom) == (plant.model.nq, plant.model.nbody, plant.model.ngeom)
