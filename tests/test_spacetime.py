"""Space-time planning: a timed path through spheres crossing the robot's line keeps the stated
clearance from where the spheres are at every time (checked independently, on the control
spheres of the hull along the interpolated path, every 10 ms), never outruns the base's speed,
and waits or detours where the straight drive would meet them."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from opspace import robots
from opspace.errors import ConfigError
from opspace.strips import Obstacles, protective_hull_from_mujoco
from opspace.strips.kinematics import BatchKinematics
from opspace.strips.spacetime import SpaceTimePlanner

Q_ARM = robots.PUMA_POSTURES["qn"]


@pytest.fixture(scope="module")
def kin():
    model = robots.stanford_platform()
    return BatchKinematics(model, protective_hull_from_mujoco(
        mujoco.MjModel.from_xml_path(str(model.mjcf_path))))


def _base_strip(kin):
    """The platform's strip along y = 0 from x = −2 to 2 m, its base coordinates free (the arm
    held by a joint task), obstacles met where they will be 4 s ahead."""
    from opspace.strips.planner import straight_line
    from opspace.strips.strip import ElasticStrip, JointTask, StripParams

    model = robots.stanford_platform()
    active = np.zeros(model.nv, bool)
    active[:3] = True
    return ElasticStrip(kin, straight_line(np.r_[-2.0, 0.0, 0.0, Q_ARM],
                                           np.r_[2.0, 0.0, 0.0, Q_ARM]),
                        StripParams(predict=4.0),
                        task=JointTask(model, [f"joint{i}" for i in range(1, 7)]), active=active)


def _sphere_clearance(kin, Q, centres, radii) -> np.ndarray:
    """(K,) least surface distance (m) of the hull's control spheres at Q (K, nq) to spheres
    centres (K, N, 3), radii (N,): ‖p_i − c_n‖ − ρ_i − r_n, minimised over i and n."""
    p = kin.points(Q)  # (K, P, 3)
    d = np.linalg.norm(p[:, :, None, :] - centres[:, None, :, :], axis=3)
    return (d - kin.radii[None, :, None] - radii[None, None, :]).min(axis=(1, 2))


def test_timed_path_keeps_clearance_from_crossing_spheres_at_every_time(kin):
    v, dt, margin = 0.4, 0.25, 0.15
    c0 = np.array([[-0.6, -1.6, 0.45], [0.8, 1.8, 0.95], [0.0, 2.0, 0.45]])
    vel = np.array([[0.0, 0.3, 0.0], [0.0, -0.25, 0.0], [0.0, 0.0, 0.0]])  # the third stands
    r = np.array([0.15, 0.15, 0.3])
    obs = Obstacles(sphere_centres=c0, sphere_radii=r, velocity=vel)
    pl = SpaceTimePlanner(kin, (-2.8, -2.4), (2.8, 2.4), speed=v, cell=0.05, dt=dt,
                          horizon=30.0, margin=margin, trust=30.0)
    qs, qg = np.r_[-2.2, 0.0, 0.0, Q_ARM], np.r_[2.2, 0.0, 0.0, Q_ARM]
    path = pl.plan(qs, qg, obs)
    assert path is not None and path.reached
    assert np.allclose(path.Q[0], qs) and np.allclose(path.Q[-1], qg)
    # never faster than v (the first step from the exact start to a cell centre, the last from
    # the goal's cell to the goal: half a cell's diagonal more)
    step = np.linalg.norm(np.diff(path.Q[:, :2], axis=0), axis=1)
    assert np.all(step[1:-1] <= v * dt + 1e-9) and step.max() <= v * dt + 0.05 / np.sqrt(2) + 1e-9
    # the clearance, every 10 ms after the first layer, from the spheres where they are
    t = np.arange(dt, path.times[-1] + 1e-9, 0.01)
    Q = np.array([path.at(ti)[0] for ti in t])
    centres = c0[None] + vel[None] * t[:, None, None]
    clear = _sphere_clearance(kin, Q, centres, r)
    v_o = np.linalg.norm(vel, axis=1).max()
    assert clear.min() >= margin - (v + v_o) * dt / 2 - 1e-9
    # the straight drive at v meets the first sphere: the path had to wait or go round
    t2 = np.arange(0.0, 4.4 / v, 0.01)
    Qs = qs + np.minimum(v * t2 / 4.4, 1.0)[:, None] * (qg - qs)
    assert _sphere_clearance(kin, Qs, c0[None] + vel[None] * t2[:, None, None], r).min() < 0.0
    # and it arrives later than the straight drive, but not absurdly
    assert 4.4 / v < path.times[-1] < 3 * 4.4 / v
    # q̇ of the timed path is its slope
    k = len(t) // 2
    q1, qd = path.at(t[k])
    q2, _ = path.at(t[k] + 1e-6)
    assert np.allclose((q2 - q1) / 1e-6, qd, atol=1e-6)


def test_towards_the_goal_when_it_is_not_reachable_in_the_horizon(kin):
    """A wall of standing spheres across the room: no way to the goal; the path goes to the
    reachable cell nearest it, free of the wall."""
    ys = np.arange(-2.4, 2.41, 0.2)
    c = np.c_[np.zeros_like(ys), ys, np.full_like(ys, 0.45)]
    obs = Obstacles(sphere_centres=c, sphere_radii=np.full(ys.size, 0.15))
    pl = SpaceTimePlanner(kin, (-2.8, -2.4), (2.8, 2.4), speed=0.4, horizon=8.0)
    path = pl.plan(np.r_[-2.2, 0.0, 0.0, Q_ARM], np.r_[2.2, 0.0, 0.0, Q_ARM], obs)
    assert path is not None and not path.reached
    assert -2.2 + 0.5 < path.Q[-1, 0] < 0.0  # it went towards the wall, stopped before it
    clear = _sphere_clearance(kin, path.Q, np.repeat(c[None], len(path.Q), 0),
                              np.full(ys.size, 0.15))
    assert clear[1:].min() >= 0.15


def test_bad_bounds_are_named(kin):
    with pytest.raises(ConfigError, match="lower < upper"):
        SpaceTimePlanner(kin, (1.0, 0.0), (0.0, 1.0), speed=0.4)
    with pytest.raises(ConfigError, match="speed"):
        SpaceTimePlanner(kin, (0.0, 0.0), (1.0, 1.0), speed=0.0)


def test_executor_follows_timed_paths_after_a_failure_and_keeps_clear(kin):
    """A sphere stands on the strip's line and another sweeps back and forth across it (turning
    points known): the strip's first update fails (the plan is in collision), the executor
    stops and follows space-time paths, planned again every 0.5 s; its reference reaches the
    goal and keeps more than half the margin from the spheres where they actually are."""
    from opspace.strips.execution import StripExecutor

    strip = _base_strip(kin)
    y0, v, lo, hi = 0.0, 0.3, -1.2, 1.2
    L = hi - lo
    clock = {"t": 0.0}

    def perceive():  # a triangle wave between lo and hi, at y0 going up at t = 0
        u = (y0 - lo + v * clock["t"]) % (2 * L)
        y, vy = (lo + u, v) if u < L else (hi - (u - L), -v)
        return Obstacles(sphere_centres=[[-0.6, 0.0, 0.45], [0.9, y, 0.45]],
                         sphere_radii=[0.2, 0.2], velocity=[[0.0, 0.0, 0.0], [0.0, vy, 0.0]],
                         turn_lo=[[-np.inf] * 3, [-np.inf, lo, -np.inf]],
                         turn_hi=[[np.inf] * 3, [np.inf, hi, np.inf]])

    planner = SpaceTimePlanner(kin, (-2.7, -2.7), (2.7, 2.7), speed=0.4, horizon=20.0)
    ex = StripExecutor(strip, perceive, speed=0.4, update_every=10, spacetime=planner,
                       spacetime_period=0.5)
    worst = np.inf
    for _ in range(25000):
        q, _ = ex.step()
        clock["t"] = ex.time
        if ex.tick % 10 == 0:
            o = perceive()
            worst = min(worst, float(_sphere_clearance(kin, q[None], o.sphere_centres[None],
                                                       o.sphere_radii)[0]))
        if ex.state == "done":
            break
    assert ex.failures >= 1 and ex.timed is not None and ex.state == "done"
    assert np.allclose(ex.q_ref[:2], [2.0, 0.0], atol=1e-9)
    assert worst > 0.5 * planner.margin


def test_dilation_by_the_move_disk_is_the_union_of_the_moved_cells():
    """_dilate (two shift passes over the disk's rows) against its definition: cell c is True
    when c − (i, j) is a True cell for some move (i, j), on grids larger and smaller than the
    disk."""
    from opspace.strips.spacetime import _dilate, _disk_rows

    rng = np.random.default_rng(3)
    for r in (0.5, 1.0, 2.8, 3.3):
        w = int(np.floor(r))
        moves = np.array([(i, j) for i in range(-w, w + 1) for j in range(-w, w + 1)
                          if i * i + j * j <= r * r])
        for shape in ((23, 17), (2, 9), (1, 1), (4, 3)):
            A = rng.random(shape) < 0.1
            want = np.zeros_like(A)
            for x, y in zip(*np.nonzero(A), strict=True):
                for i, j in moves:
                    if 0 <= x + i < shape[0] and 0 <= y + j < shape[1]:
                        want[x + i, y + j] = True
            assert np.array_equal(_dilate(A, _disk_rows(moves)), want), (r, shape)


def test_blocked_cells_with_the_broad_phase_are_those_of_every_sphere_and_obstacle(kin):
    """The cells the planner blocks (each obstacle evaluated only within the hull's reach of the
    base) are those where some control sphere, the base on the cell, is closer than the margin
    (+ the rounding) to some obstacle, every sphere against every obstacle (a box, spheres)."""
    pl = SpaceTimePlanner(kin, (-2.0, -1.5), (2.0, 1.5), speed=0.4, cell=0.1)
    obs = Obstacles(sphere_centres=[[0.5, 0.4, 0.5], [-1.2, -0.9, 1.2]], sphere_radii=[0.2, 0.1],
                    box_centres=[[1.9, 0.0, 0.5]], box_half_sizes=[[0.05, 2.0, 0.5]],
                    human=[False, True, False])
    q = np.r_[0.0, 0.0, 0.3, Q_ARM]
    q[:2] = 0.0
    pts0 = kin.points(q[None])[0]
    gx, gy = np.meshgrid(np.arange(-2.0, 2.01, 0.1), np.arange(-1.5, 1.51, 0.1), indexing="ij")
    xy = np.c_[gx.ravel(), gy.ravel()]
    for margin in (0.0, 0.15):
        got = pl._blocked(pts0, obs, xy, margin)
        need = np.where(obs.human, max(margin, pl.d_min_human), margin) + 0.1 / np.sqrt(2.0)
        want = np.zeros(len(xy), dtype=bool)
        for k, (x, y) in enumerate(xy):
            p = pts0 + [x, y, 0.0]
            ds = np.linalg.norm(p[:, None] - obs.sphere_centres[None], axis=2) \
                - obs.sphere_radii - kin.radii[:, None]  # (P, 2)
            lo = np.abs(p - obs.box_centres[0]) - obs.box_half_sizes[0]  # axis-aligned box
            db = np.where(lo.max(axis=1) > 0, np.linalg.norm(np.maximum(lo, 0), axis=1),
                          lo.max(axis=1)) - kin.radii
            want[k] = bool(np.any(ds < need[:2]) or np.any(db < need[2]))
        assert 0 < want.sum() < len(xy)  # some cells blocked, not all
        assert np.array_equal(got, want)


def test_a_surprise_plans_again_once_the_gap_after_the_last_plan_has_passed(kin):
    """On a timed path, a sphere turns back 30 ms after a plan where no turning point is known
    (its sensed velocity flips: a surprise). The executor does not plan again at once: its next
    plan comes SURPRISE_GAP s after the last one, at the first strip update from then (every
    10 ms), well before the periodic one (0.5 s); without a surprise the plans come every 0.5 s."""
    from opspace.strips.execution import SURPRISE_GAP, StripExecutor

    strip = _base_strip(kin)
    clock, plans, turn = {"t": 0.0}, [], {}

    def perceive():  # a sphere on the line (the failure), another going up, then back down
        t, t1 = clock["t"], turn.get("at", np.inf)
        y, vy = (-1.5 + 0.3 * t, 0.3) if t < t1 else (-1.5 + 0.3 * t1 - 0.3 * (t - t1), -0.3)
        return Obstacles(sphere_centres=[[-0.6, 0.0, 0.45], [1.2, y, 0.45]],
                         sphere_radii=[0.2, 0.2], velocity=[[0.0, 0.0, 0.0], [0.0, vy, 0.0]])

    planner = SpaceTimePlanner(kin, (-2.7, -2.7), (2.7, 2.7), speed=0.4, horizon=20.0)
    plan = planner.plan
    planner.plan = lambda *a: plans.append(round(clock["t"], 6)) or plan(*a)
    ex = StripExecutor(strip, perceive, speed=0.4, update_every=10, spacetime=planner,
                       spacetime_period=0.5)
    while len(plans) < 5 and ex.tick < 20000:
        ex.step()
        clock["t"] = ex.time
        if len(plans) == 3 and "at" not in turn:
            turn["at"] = plans[2] + 0.03
    assert ex.timed is not None
    tick = 0.001  # (the clock read by perceive is the executor's of the step before)
    assert np.allclose(np.diff(plans[:3]), 0.5, atol=tick + 1e-9)  # periodic before it
    assert plans[2] + SURPRISE_GAP - tick - 1e-9 <= plans[3] <= plans[2] + SURPRISE_GAP + 0.011
    assert plans[4] == pytest.approx(plans[3] + 0.5, abs=tick + 1e-9)  # periodic again after
