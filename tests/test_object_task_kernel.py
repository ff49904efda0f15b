"""The compiled ObjectTask (kernel/kernel.cpp ObjectSpec) against its numpy reference
(cooperation/grasp.py ObjectTask.compute / blend_force with its SplitWrenches), in closed loop:
a two-robot decentralized team carries the load in the MuJoCo plant with the compiled backend,
and a reference-backend team receives the same observations every servo period (grasp, load
ramp, the start of the lift). Their torques must agree to round-off; a third team, whose
reference ObjectTask has its position stiffness 0.1 % off, must not (the comparison can fail)."""

from __future__ import annotations

import numpy as np
import pytest
from twins import close

from opspace import backend, robots
from opspace.cooperation import ChannelModel, Mission, carry_scene
from opspace.cooperation.runner import LocalTeam, TeamSession, Variant

pytestmark = [pytest.mark.compiled,
              pytest.mark.skipif(not backend.available(), reason="the compiled kernel is not built")]

STEPS = 300  # grasp at 200, then 0.1 s of the ramp (the split and the observer at work)


class Twins:
    """The session's (compiled) team, stepped with the reference teams on the same input."""

    def __init__(self, team, others):
        self.team, self.others, self.diffs = team, others, [[] for _ in others]

    def step(self, i, t, obs):
        taus = self.team.step(i, t, obs)
        for k, o in enumerate(self.others):
            ref = o.step(i, t, obs)
            self.diffs[k].append(max(float(np.abs(a - b).max()) for a, b in zip(taus, ref,
                                                                                 strict=True)))
            if k == 0:
                for a, b in zip(taus, ref, strict=True):
                    close(a, b, 1e-11, f"torques at step {i}")
        return taus

    def __getattr__(self, name):
        return getattr(self.team, name)


def test_compiled_object_task_agrees_with_the_reference_in_closed_loop():
    sc = carry_scene(2)
    p0 = sc.object_pos
    mission = Mission(2, sc.load, sc.grasp_points, p0, sc.object_R, [-25.0],
                      path=[(0.0, p0.tolist(), 0.0), (0.5, (p0 + [0, 0.05, 0.05]).tolist(), 0.1)])
    variant = Variant("v", channel=ChannelModel(1000, 0.0))
    mission.channel, mission.sync = variant.channel, variant.sync  # (as TeamSession sets them)

    def team(kind):
        return LocalTeam(mission, [robots.stanford_platform(backend=kind) for _ in range(2)],
                         0.001, variant)

    fast, ref, off = team("compiled"), team("reference"), team("reference")
    for a in off.agents:
        a.task.kp_pos *= 1.001
    twins = Twins(fast, [ref, off])
    s = TeamSession(sc, mission, variant, duration=STEPS * 0.001, team=twins)
    for _ in range(STEPS):
        s.step()
    a = fast.agents[0]
    forms = [type(f).__name__ for f in a.ctl.compiled_forms[0]]
    assert forms == ["ObjectSpec"], forms  # the kernel evaluated the task, no Python callback
    assert a.t_grasp is not None and np.abs(a.task.wrench).max() > 1.0  # the split was at work
    same, perturbed = max(twins.diffs[0]), max(twins.diffs[1])
    assert same < 1e-10 and perturbed > 1e-6, (same, perturbed)  # N·m (same: ~2e-12)
