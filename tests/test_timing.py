"""Timing a path against predicted obstacle motion: the earliest schedule of a hand-made free
grid, the batched space-time check against a layer-by-layer static one, and an executor that
waits for a sphere to cross instead of driving into it."""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
import pytest

from opspace import robots
from opspace.strips import Obstacles, protective_hull_from_mujoco
from opspace.strips.clearance import predicted_shift
from opspace.strips.execution import StripExecutor, Timing
from opspace.strips.geometry import kind_ranges
from opspace.strips.kinematics import BatchKinematics
from opspace.strips.planner import straight_line
from opspace.strips.strip import ElasticStrip, JointTask, StripParams
from opspace.strips.timing import earliest_schedule, free_grid, sample_path

ARM = [f"joint{i}" for i in range(1, 7)]
Q_ARM = robots.PUMA_POSTURES["qn"]


@pytest.fixture(scope="module")
def model():
    return robots.stanford_platform()


@pytest.fixture(scope="module")
def kin(model):
    return BatchKinematics(model, protective_hull_from_mujoco(
        mujoco.MjModel.from_xml_path(str(model.mjcf_path))))


def strip_of(model, kin, params=None):
    active = np.zeros(model.nv, bool)
    active[:3] = True
    return ElasticStrip(kin, straight_line(np.r_[-2.0, 0.0, 0.0, Q_ARM], np.r_[2.0, 0.0, 0.0, Q_ARM]),
                        params or StripParams(), task=JointTask(model, ARM), active=active)


def test_earliest_schedule_waits_first_then_drives_through():
    """4 nodes, node 2 blocked in layers 0–4: with the layer before counted (lag 0), node 2 is
    usable from layer 6, so the end (node 3) is reached at layer 7; waiting as early as
    possible, the robot waits at node 0 until layer 4 and then moves a node per layer."""
    free = np.ones((4, 12), bool)
    free[2, :5] = False
    sc = earliest_schedule(free, ds=0.1, dt=0.25, lag_layers=0)
    assert sc.arrival == pytest.approx(7 * 0.25)
    assert sc.waits == ((0.0, 4 * 0.25),)
    # node 3 blocked in layers 0–5: the same; then nodes 1–3 closed from layer 3: no way through
    free = np.ones((4, 12), bool)
    free[3, :6] = False
    sc = earliest_schedule(free, ds=0.1, dt=0.25, lag_layers=0)
    assert sc.arrival == pytest.approx(7 * 0.25) and sc.waits == ((0.0, 4 * 0.25),)
    free[0, :] = True
    free[1:, 3:] = False
    assert earliest_schedule(free, ds=0.1, dt=0.25, lag_layers=0) is None


def test_free_grid_matches_the_obstacles_moved_layer_by_layer(model, kin):
    """The batched check (broad phase + predicted shift at each pair's time) equals a static
    check against the obstacles translated by their predicted displacement, layer by layer —
    a sphere with learned turning points (reflected), a capsule without (held after ``trust``)
    and a standing box."""
    strip = strip_of(model, kin)
    obs = Obstacles(sphere_centres=[[0.0, -0.8, 0.5]], sphere_radii=[0.15],
                    capsule_a=[[1.0, 0.9, 0.1]], capsule_b=[[1.0, 0.9, 1.1]], capsule_radii=[0.1],
                    box_centres=[[0.0, 1.5, 0.5]], box_half_sizes=[[3.0, 0.05, 0.5]],
                    velocity=[[0.0, 0.3, 0.0], [0.0, -0.2, 0.0], [0.0, 0.0, 0.0]],
                    turn_lo=[[-np.inf, -0.9, -np.inf], [-np.inf] * 3, [-np.inf] * 3],
                    turn_hi=[[np.inf, 0.6, np.inf], [np.inf] * 3, [np.inf] * 3])
    nodes, _ = sample_path(kin, strip.Q, 0.2)
    times = np.arange(0.0, 12.01, 0.5)
    F = free_grid(strip, nodes, obs, times, margin=0.1, trust=3.0)
    (_, s0, s1), (_, _, c1), (_, _, b1) = kind_ranges(obs)
    for k, t in enumerate(times):
        d = predicted_shift(obs, np.arange(obs.n), np.array([t, min(t, 3.0), 0.0]))
        moved = replace(obs, sphere_centres=obs.sphere_centres + d[s0:s1],
                        capsule_a=obs.capsule_a + d[s1:c1], capsule_b=obs.capsule_b + d[s1:c1],
                        velocity=None, turn_lo=None, turn_hi=None)
        assert np.array_equal(F[:, k], strip.is_free(nodes, moved, margin=0.1)), t
    assert not F.all() and F.any()  # the sphere does block some nodes at some times


def test_executor_waits_for_a_crossing_sphere_and_never_meets_it(model, kin):
    """A sphere sweeps back and forth across the line ahead, between y = −0.5 and 2.5 m at
    0.5 m/s (turning points known), coming down onto it at the start: the executor with timing
    waits (the line is blocked for 5 s), its reference never comes within the margin of the
    sphere where it actually is, and it reaches the goal (then the line is clear: straight)."""
    strip = strip_of(model, kin, StripParams(predict=4.0))
    y0, v, lo, hi = 0.75, 0.5, -0.5, 2.5
    L = hi - lo
    clock = {"t": 0.0}

    def perceive():  # a triangle wave going down from y0 at t = 0
        u = (hi - y0 + v * clock["t"]) % (2 * L)  # 0 at hi, going down
        y, vy = (hi - u, -v) if u < L else (lo + u - L, v)
        return Obstacles(sphere_centres=[[0.0, y, 0.5]], sphere_radii=[0.2],
                         velocity=[[0.0, vy, 0.0]], turn_lo=[[-np.inf, lo, -np.inf]],
                         turn_hi=[[np.inf, hi, np.inf]])

    ex = StripExecutor(strip, perceive, speed=0.5, update_every=10,
                       timing=Timing(period=0.5, margin=0.15))
    worst = np.inf
    for _ in range(12000):
        ex.step()
        clock["t"] = ex.time
        if ex.tick % 10 == 0:
            worst = min(worst, float(strip.clearance(ex.q_ref[None], perceive()).distance.min()))
        if ex.v == 0.0 and ex.remaining() < 0.005:
            break
    assert abs(ex.q_ref[0] - 2.0) < 0.005 and abs(ex.q_ref[1]) < 0.05 and ex.waits >= 1
    assert worst > 0.1  # the margin, less what the strip's own repulsion may take
