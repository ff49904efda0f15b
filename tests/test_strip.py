"""Elastic strip: batched kinematics, forces as gradients, tunnel, convergence, obstacles, task
consistency, explicit failures with a safe stop, the global planner, speed and separation."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from opspace import robots
from opspace.behaviors.obstacles import ObstacleAvoidance
from opspace.strips import Obstacles, nearest_obstacle, protective_hull_from_mujoco
from opspace.strips.clearance import strip_clearance
from opspace.strips.execution import SpeedSeparation, StripExecutor
from opspace.strips.kinematics import BatchKinematics
from opspace.strips.planner import RRTConnect, straight_line
from opspace.strips.strip import (
    ElasticStrip,
    FrameTask,
    JointTask,
    StripParams,
    chord_targets,
    internal_forces,
    internal_potential,
)
from opspace.strips.tunnel import check_tunnel

ARM = [f"joint{i}" for i in range(1, 7)]
Q_ARM = robots.PUMA_POSTURES["qn"]


@pytest.fixture(scope="module")
def model():
    return robots.stanford_platform()


@pytest.fixture(scope="module")
def mj(model):
    return mujoco.MjModel.from_xml_path(str(model.mjcf_path))


@pytest.fixture(scope="module")
def kin(model, mj):
    return BatchKinematics(model, protective_hull_from_mujoco(mj))


def transport_strip(model, kin, params=None, y=0.0):
    q0, q1 = np.r_[-2.0, y, 0.0, Q_ARM], np.r_[2.0, y, 0.0, Q_ARM]
    active = np.zeros(model.nv, bool)
    active[:3] = True
    return ElasticStrip(kin, straight_line(q0, q1), params or StripParams(),
                        task=JointTask(model, ARM), active=active)


# ---------------------------------------------------------------------------------------------
# kinematics
# ---------------------------------------------------------------------------------------------


def test_batched_kinematics_matches_mujoco_and_pinocchio(model, mj, kin):
    rng = np.random.default_rng(1)
    Q = rng.uniform(-1.5, 1.5, (6, model.nq))
    st = kin.forward(Q)
    md = mujoco.MjData(mj)
    x, R = kin.frame_poses(st, "ee")
    J = kin.frame_jacobians(st, "ee")
    for k in range(len(Q)):
        md.qpos[:] = Q[k]
        mujoco.mj_kinematics(mj, md)
        np.testing.assert_allclose(st.points[k], kin.hull.world_centres_mujoco(md), atol=1e-12)
        p, Rp = model.frame_pose(Q[k], "ee")
        np.testing.assert_allclose(x[k], p, atol=1e-12)
        np.testing.assert_allclose(R[k], Rp, atol=1e-12)
        np.testing.assert_allclose(J[k], model.jacobian(Q[k], "ee"), atol=1e-12)


def test_generalized_force_is_jacobian_transpose_and_fd(model, kin):
    rng = np.random.default_rng(2)
    Q = rng.uniform(-1.0, 1.0, (3, model.nq))
    st = kin.forward(Q)
    F = rng.normal(size=st.points.shape)
    Jx = kin.point_jacobians(st)
    np.testing.assert_allclose(kin.generalized_force(st, F),
                               np.einsum("kpcv,kpc->kv", Jx, F), atol=1e-10)
    eps = 1e-6
    for d in range(model.nv):
        dq = np.zeros(model.nq)
        dq[d] = eps
        fd = (kin.points(Q + dq) - kin.points(Q - dq)) / (2 * eps)
        np.testing.assert_allclose(fd, Jx[..., d], atol=1e-7)


# ---------------------------------------------------------------------------------------------
# forces are gradients of the stated potentials
# ---------------------------------------------------------------------------------------------


def test_internal_force_is_minus_gradient_of_its_potential():
    rng = np.random.default_rng(3)
    p = rng.normal(size=(5, 4, 3))
    rest = rng.uniform(0.1, 0.3, (4, 4))
    k_c = 7.0
    F = internal_forces(p, rest, k_c)
    eps = 1e-6
    for j in range(1, 4):
        for c in range(3):
            pp, pm = p.copy(), p.copy()
            pp[j, :, c] += eps
            pm[j, :, c] -= eps
            fd = (internal_potential(pp, rest, k_c)[j] - internal_potential(pm, rest, k_c)[j]) / (2 * eps)
            np.testing.assert_allclose(F[j, :, c], -fd, atol=1e-6)
    # the paper's form: k_c (r (p^{j+1} − p^{j−1}) − (p^j − p^{j−1}))
    r = (rest[:-1] / (rest[:-1] + rest[1:]))[..., None]
    np.testing.assert_allclose(F[1:-1], k_c * (r * (p[2:] - p[:-2]) - (p[1:-1] - p[:-2])))
    assert np.all(F[0] == 0) and np.all(F[-1] == 0)


def test_configuration_forces_are_gradients_in_q(model, kin):
    """Σ_i J_iᵀ (F_int + F_ext) = −∂(V_int + V_ext)/∂q^j (neighbours held), by finite differences."""
    params = StripParams()
    strip = transport_strip(model, kin, params)
    obs = Obstacles(sphere_centres=[[0.1, 0.55, 0.6]], sphere_radii=[0.15],
                    capsule_a=[[-0.6, -0.8, 0.0]], capsule_b=[[-0.6, -0.8, 1.2]],
                    capsule_radii=[0.2])
    Q = strip.Q.copy()
    Q[1:-1, 3:] += np.random.default_rng(4).normal(0, 0.2, (Q.shape[0] - 2, 6))  # arm moved too

    def V(Qv, j):
        st = kin.forward(Qv)
        cl = strip_clearance(st.points, st.group_centres, kin.group_lo, kin.group_hi,
                             kin.group_radius, kin.radii, obs, d_cap=1.0, d0=params.d0,
                             k_r=params.k_r)
        return internal_potential(st.points, strip.rest, params.k_c)[j].sum() + cl.potential[j].sum()

    st = kin.forward(Q)
    cl = strip_clearance(st.points, st.group_centres, kin.group_lo, kin.group_hi,
                         kin.group_radius, kin.radii, obs, d_cap=1.0, d0=params.d0, k_r=params.k_r)
    assert np.any(cl.potential > 0)
    Qg = kin.generalized_force(st, internal_forces(st.points, strip.rest, params.k_c) + cl.force)
    eps = 1e-6
    for j in np.flatnonzero(cl.potential.sum(axis=1) > 0)[:3]:
        for d in range(model.nv):
            Qp, Qm = Q.copy(), Q.copy()
            Qp[j, d] += eps
            Qm[j, d] -= eps
            fd = (V(Qp, j) - V(Qm, j)) / (2 * eps)
            # the internal potential of the neighbours also depends on q^j; hold them: compare
            # with the force on configuration j only (V_int^j, V_ext^j)
            assert Qg[j, d] == pytest.approx(-fd, rel=1e-4, abs=1e-5)


def test_obstacle_behavior_gradient_matches_potential(model, kin):
    beh = ObstacleAvoidance(kin, k_r=500.0, d0=0.4)
    beh.set_obstacles(Obstacles(sphere_centres=[[0.5, 0.3, 0.9]], sphere_radii=[0.1]))
    data = model.create_data()
    q = np.r_[0.0, 0.0, 0.2, Q_ARM]
    data.update(q)
    V0 = beh.potential(data)
    assert V0 > 0
    g = beh.gradient(data)
    eps = 1e-6
    for d in range(model.nv):
        dq = np.zeros(model.nq)
        dq[d] = eps
        fd = (beh.potential(data.update(q + dq)) - beh.potential(data.update(q - dq))) / (2 * eps)
        assert g[d] == pytest.approx(fd, rel=1e-4, abs=1e-6)


def test_broad_phase_clearance_equals_brute_force(kin, model):
    rng = np.random.default_rng(5)
    Q = np.zeros((12, model.nq))
    Q[:, 0] = np.linspace(-2, 2, 12)
    Q[:, 3:] = Q_ARM
    st = kin.forward(Q)
    obs = Obstacles(sphere_centres=np.c_[rng.uniform(-2.5, 2.5, (6, 2)), rng.uniform(0, 1.4, 6)],
                    sphere_radii=np.full(6, 0.2),
                    box_centres=[[0.0, 0.9, 0.5]], box_half_sizes=[[0.3, 0.1, 0.5]],
                    human=np.r_[np.zeros(5, bool), True, False])
    cl = strip_clearance(st.points, st.group_centres, kin.group_lo, kin.group_hi,
                         kin.group_radius, kin.radii, obs, d_cap=0.8, d0=0.4, k_r=100.0,
                         d0_human=0.8)
    nn = nearest_obstacle(st.points.reshape(-1, 3), np.tile(kin.radii, 12), obs)
    np.testing.assert_allclose(cl.distance.ravel(), np.minimum(nn.distance, 0.8), atol=1e-12)


# ---------------------------------------------------------------------------------------------
# tunnel
# ---------------------------------------------------------------------------------------------


def test_tunnel_check_detects_a_gap():
    p = np.zeros((3, 1, 3))
    p[:, 0, 0] = [0.0, 0.2, 1.0]
    ok = check_tunnel(p, np.array([[0.3], [0.45], [0.45]]), 0.02)  # 0.8 ≤ 0.9
    assert ok.connected
    gap = check_tunnel(p, np.array([[0.3], [0.3], [0.35]]), 0.02)  # 0.8 > 0.3 + 0.35 = 0.65
    assert not gap.connected and gap.broken.tolist() == [False, True]
    assert gap.gaps[1, 0] == pytest.approx(0.8 - 0.65)
    col = check_tunnel(p, np.array([[0.3], [0.01], [0.3]]), 0.02)
    assert col.in_collision.tolist() == [False, True, False]


def test_strip_inserts_configurations_to_close_gaps(model, kin):
    strip = transport_strip(model, kin, StripParams(spacing=0.6))
    n0 = strip.n
    obs = Obstacles(sphere_centres=[[0.0, 0.78, 0.5]], sphere_radii=[0.3])
    st = strip.update(obs)
    assert st.ok and st.inserted > 0 and strip.n > n0
    # the rest-length ratio is kept: each split segment has half the length
    assert strip.rest.shape == (strip.n - 1, kin.P)


# ---------------------------------------------------------------------------------------------
# behaviour of the strip
# ---------------------------------------------------------------------------------------------


def test_strip_without_obstacles_converges_to_the_straight_line(model, kin):
    strip = transport_strip(model, kin)
    n = strip.n
    strip.Q[1:-1, 1] += 0.25 * np.sin(np.linspace(0, np.pi, n)[1:-1])
    strip.Q[1:-1, 2] += 0.2 * np.sin(np.linspace(0, np.pi, n)[1:-1])
    none = Obstacles()
    for _ in range(2500):
        st = strip.update(none)
        assert st.ok
    assert np.abs(strip.Q[:, 1]).max() < 0.01  # m
    assert np.abs(strip.Q[:, 2]).max() < 0.02  # rad
    np.testing.assert_array_equal(strip.Q[:, 3:], np.tile(Q_ARM, (strip.n, 1)))


def test_chord_targets_are_the_minimum_of_the_internal_potential(model, kin):
    """On a translating base (yaw constant) the chord between anchors, spaced by the rest
    lengths, has V_int = 0 (internal_potential, the spring law) and anchors stay put."""
    strip = transport_strip(model, kin)
    n = strip.n
    rng = np.random.default_rng(3)
    Q = strip.Q.copy()
    Q[1:-1, 1] += rng.uniform(-0.3, 0.3, n - 2)
    Q[1:-1, 0] += rng.uniform(-0.05, 0.05, n - 2)
    anchored = np.zeros(n, bool)
    anchored[[n // 3, n // 2]] = True
    T = chord_targets(Q, strip.rest, anchored)
    np.testing.assert_array_equal(T[anchored], Q[anchored])
    np.testing.assert_array_equal(T[[0, -1]], Q[[0, -1]])
    V = internal_potential(kin.points(T), strip.rest, strip.params.k_c)
    V_bent = internal_potential(kin.points(Q), strip.rest, strip.params.k_c)
    free = ~anchored
    free[[0, -1]] = False
    assert V[free].max() < 1e-20 < V_bent[free].max()


def test_straightening_converges_at_its_rate_without_overshoot(model, kin):
    """Without obstacles, a strip bent by 0.25 m straightens at least as fast as (1 − β)^k
    (β = straighten, the contraction's rate per update) and monotonically; the internal forces
    alone are far slower."""
    beta = 0.03
    out = {}
    for b in (0.0, beta):
        strip = transport_strip(model, kin, StripParams(straighten=b))
        n = strip.n
        strip.Q[1:-1, 1] += 0.25 * np.sin(np.linspace(0, np.pi, n)[1:-1])
        dev = [np.abs(strip.Q[:, 1]).max()]
        for _ in range(150):
            assert strip.update(Obstacles()).ok
            dev.append(np.abs(strip.Q[:, 1]).max())
        out[b] = np.array(dev)
    d = out[beta]
    k = np.arange(d.size)
    assert np.all(d <= 0.25 * (1 - beta) ** k + 1e-9)
    assert np.all(np.diff(d) <= 1e-12)  # no oscillation
    assert d[-1] < 0.01 < 0.1 < out[0.0][-1]


def test_straightening_leaves_configurations_in_an_influence_zone_alone(model, kin):
    """The explicit contraction moves only configurations out of every influence zone: one
    update with and without it differ nowhere else, and a strip bent by an obstacle keeps its
    clearance."""
    obs = Obstacles(sphere_centres=[[0.0, 0.75, 0.5]], sphere_radii=[0.3])
    a = transport_strip(model, kin, StripParams(straighten=0.05))
    b = transport_strip(model, kin)
    for _ in range(300):
        a.update(obs)
        b.update(obs)
    worst = [nearest_obstacle(kin.points(s.Q).reshape(-1, 3), np.tile(kin.radii, s.n),
                              obs).distance.min() for s in (a, b)]
    assert worst[0] >= worst[1] - 0.01
    b = a.copy()
    b.params = StripParams()
    Q0 = a.Q.copy()
    a.update(obs)
    b.update(obs)
    cl = a.last_clearance()
    near = np.any(cl.potential > 0.0, axis=1)
    assert near.any() and (~near[1:-1]).any()
    np.testing.assert_array_equal(a.Q[near], b.Q[near])
    assert np.abs(a.Q[~near] - Q0[~near]).max() > 0.0


def test_shortcut_contracts_to_the_chord_when_it_keeps_the_margin(model, kin):
    """A strip bent by 0.3 m away from a sphere whose influence zone covers the straight line
    (0.33 m from it: within d0, beyond the margin 0.2 m): with ``shortcut_margin`` 0.2 every
    configuration contracts towards the chord (the line y = 0) against the repulsion, and ends
    within 5 cm of it, no nearer the sphere than the margin; without it the configurations in
    the influence zone are held and the strip stays bent by more than 10 cm."""
    obs = Obstacles(sphere_centres=[[0.0, -0.8, 0.5]], sphere_radii=[0.1])
    line = transport_strip(model, kin)
    assert 0.2 < line.clearance(line.Q, obs).distance.min() < StripParams().d0
    out = {}
    for sm in (0.0, 0.2):
        strip = transport_strip(model, kin, StripParams(straighten=0.3, shortcut_margin=sm))
        strip.Q[1:-1, 1] += 0.3 * np.sin(np.linspace(0, np.pi, strip.n)[1:-1])
        for _ in range(200):
            assert strip.update(obs).ok
        out[sm] = (np.abs(strip.Q[:, 1]).max(), strip.clearance(strip.Q, obs).distance.min())
    assert out[0.2][0] < 0.05 < 0.1 < out[0.0][0]
    assert out[0.2][1] >= 0.2


def test_a_strip_straightens_fast_once_its_obstacle_has_left(model, kin):
    """With ``avoid``'s gains (straighten, k_c, max_step, shortcut_margin; 100 Hz strip), a strip
    bent ~0.4 m by a sphere on the line straightens once the sphere has left (moved 3 m away):
    the largest distance of a configuration's base from the straight segment start → goal
    (computed here) never increases (no overshoot, no oscillation) and is below 1 cm after 30
    updates (0.3 s; the bend is undone at ``max_step`` per update, 2 m/s). With a second sphere
    beside the line that it keeps seeing (0.33 m from the line: inside the influence zone,
    beyond the margin) the strip comes as straight as that sphere's repulsion lets it (within
    3 cm, its deviation never growing by more than 10 µm in an update, then still: no creep
    beyond 1 mm) and never nearer it than the margin."""
    from opspace.scenarios.avoid import GAINS

    params = StripParams(**GAINS)
    bend, side = [0.0, 0.7, 0.5], [1.2, -0.8, 0.5]
    pts = kin.points
    for others in ([], [side]):
        obs = Obstacles(sphere_centres=[bend, *others], sphere_radii=[0.3] + [0.1] * len(others))
        strip = transport_strip(model, kin, params)
        a, b = strip.Q[0, :2].copy(), strip.Q[-1, :2].copy()

        def deviation(Q, a=a, b=b):  # m: largest distance of a base from the segment a → b
            t = np.clip((Q[:, :2] - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
            return float(np.linalg.norm(Q[:, :2] - (a + t[:, None] * (b - a)), axis=1).max())

        for _ in range(300):
            assert strip.update(obs).ok
        dev = [deviation(strip.Q)]
        assert dev[0] > 0.3  # bent away from the sphere on the line
        left = Obstacles(sphere_centres=[[0.0, 3.7, 0.5], *others],
                         sphere_radii=[0.3] + [0.1] * len(others))
        worst = np.inf
        for _ in range(60):
            assert strip.update(left).ok
            dev.append(deviation(strip.Q))
            if others:  # the nearest control sphere to the side sphere
                near = nearest_obstacle(pts(strip.Q).reshape(-1, 3), np.tile(kin.radii, strip.n),
                                        Obstacles(sphere_centres=others, sphere_radii=[0.1]))
                worst = min(worst, float(near.distance.min()))
        dev = np.array(dev)
        if not others:
            assert np.all(np.diff(dev) <= 1e-9), np.round(np.diff(dev), 5)
            assert dev[30] < 0.01
        else:
            assert np.all(np.diff(dev) <= 1e-5), np.round(np.diff(dev), 6)  # µm: settling
            assert dev[30] < 0.03 and np.ptp(dev[30:]) < 1e-3
            assert worst >= GAINS["shortcut_margin"]


def test_strip_never_reaches_a_static_obstacle(model, kin):
    strip = transport_strip(model, kin)
    obs = Obstacles(sphere_centres=[[0.0, 0.75, 0.5]], sphere_radii=[0.3])
    worst = np.inf
    for _ in range(400):
        st = strip.update(obs)
        assert st.ok, st.message
        d = nearest_obstacle(kin.points(strip.Q).reshape(-1, 3), np.tile(kin.radii, strip.n), obs)
        worst = min(worst, d.distance.min())
    assert worst > strip.params.d_min
    assert strip.Q[:, 1].min() < -0.05  # bent away from the obstacle


def test_transport_task_keeps_the_arm_posture_exactly(model, kin):
    strip = transport_strip(model, kin)
    obs = Obstacles(sphere_centres=[[0.3, 0.7, 1.0]], sphere_radii=[0.25])
    for _ in range(200):
        strip.update(obs)
    assert np.abs(strip.Q[:, 1]).max() > 0.05
    np.testing.assert_array_equal(strip.Q[:, 3:], np.tile(Q_ARM, (strip.n, 1)))


def test_manipulation_task_keeps_the_effector_path(model, kin):
    """Effector on its path while base and elbow dodge: FrameTask projects Δq into its null space."""
    q0 = np.r_[-0.5, 0.0, 0.0, Q_ARM]
    q1 = np.r_[0.5, 0.0, 0.0, Q_ARM]
    strip = ElasticStrip(kin, straight_line(q0, q1), StripParams(max_step=0.02),
                         task=FrameTask(model, "ee"))
    ee0 = kin.frame_poses(kin.forward(strip.Q), "ee")[0].copy()
    # an obstacle next to the shoulder/elbow pushes the posture, not the effector
    obs = Obstacles(sphere_centres=[[0.0, 0.45, 0.9]], sphere_radii=[0.15])
    for _ in range(150):
        st = strip.update(obs)
        assert st.ok
    moved = np.abs(strip.Q - np.linspace(q0, q1, strip.n)).max()
    assert moved > 0.02
    assert strip.task_error().max() < 2e-3
    ee = kin.frame_poses(kin.forward(strip.Q), "ee")[0]
    assert np.abs(ee[:, 1:] - ee0[0, 1:]).max() < 2e-3  # still on the straight effector line


# ---------------------------------------------------------------------------------------------
# failures are explicit; the robot stops safely
# ---------------------------------------------------------------------------------------------


class CountingPlanner:
    def __init__(self, path=None):
        self.calls = 0
        self.path = path

    def plan(self, q_start, q_goal, is_free):
        self.calls += 1
        return self.path


def run_executor(ex, seconds):
    v, states = [], []
    for _ in range(int(seconds / ex.dt)):
        ex.step()
        v.append(ex.v)
        states.append(ex.state)
    return np.array(v), states


def test_the_reference_arrives_at_the_goal_and_says_so(model, kin):
    """On a free straight strip (4 m of pure base translation: every control point moves the
    base's distance) the reference follows the trapezoidal speed profile — accelerate at a to v,
    cruise, brake at d — and arrives at the strip's end: state "done" and one "arrived" event at
    t = v/(2a) + L/v + v/(2d), the reference within ARRIVAL_TOLERANCE of the goal and at rest,
    never past it. A protective stop then holds the reference at the robot, and the resumed
    executor drives back to the goal and arrives again."""
    from opspace.strips.execution import ARRIVAL_TOLERANCE

    strip = transport_strip(model, kin)
    goal = strip.Q[-1].copy()
    v, a, d = 1.0, 1.0, 2.0
    free = Obstacles()
    ex = StripExecutor(strip, lambda: free, speed=v, accel=a, decel=d, update_every=10)
    L = float(np.linalg.norm(goal[:2] - strip.Q[0, :2]))
    t_arrive = v / (2 * a) + L / v + v / (2 * d)
    x = []
    for _ in range(int((t_arrive + 0.3) / ex.dt)):
        q_ref, qd_ref = ex.step()
        x.append(q_ref[0])
    arrived = [e for e in ex.log.events if e.kind == "arrived"]
    assert len(arrived) == 1 and arrived[0].time == pytest.approx(t_arrive, abs=0.01)
    assert ex.state == "done" and ex.v == 0.0 and not qd_ref.any()
    assert np.abs(q_ref - goal).max() <= ARRIVAL_TOLERANCE
    assert max(x) <= goal[0] + 1e-12  # never past the goal
    # a protective stop after the arrival: held, the reference at the robot (pushed 5 cm back);
    # resumed, it drives to the goal again and arrives again
    ex.protective_stop()
    pushed = goal.copy()
    pushed[0] -= 0.05
    for _ in range(50):
        q_ref, _ = ex.step(pushed)
    assert ex.state == "held" and np.abs(q_ref - pushed).max() < 1e-12
    ex.resume()
    for _ in range(1000):
        q_ref, _ = ex.step()
    assert [e.kind for e in ex.log.events] == ["arrived", "protective_stop", "resumed",
                                               "arrived"]
    assert ex.state == "done" and np.abs(q_ref - goal).max() <= ARRIVAL_TOLERANCE


def test_path_in_collision_is_reported_and_never_driven(model, kin):
    strip = transport_strip(model, kin)
    obs = Obstacles(sphere_centres=[[0.0, 0.0, 0.5]], sphere_radii=[0.3])
    planner = CountingPlanner(None)
    ex = StripExecutor(strip, lambda: obs, planner=planner)
    x0 = strip.Q[0, 0]
    v, states = run_executor(ex, 1.5)
    assert ex.log.events[0].kind == "initial_collision"
    assert v.max() <= 1e-3 and abs(strip.Q[0, 0] - x0) < 1e-3  # never drove on
    assert states[-1] == "stopped" and planner.calls >= 1


def test_closed_tunnel_stops_safely_and_asks_for_a_new_path(model, kin):
    strip = transport_strip(model, kin)
    box = {"obs": Obstacles()}
    planner = CountingPlanner(None)
    ex = StripExecutor(strip, lambda: box["obs"], planner=planner, speed=0.5, decel=1.0)
    v1, _ = run_executor(ex, 2.0)
    assert v1[-1] == pytest.approx(0.5)
    # a wall drops across the path ahead of the robot: no way around within the strip
    x = strip.Q[0, 0] + 1.2
    box["obs"] = Obstacles(box_centres=[[x, 0.0, 0.6]], box_half_sizes=[[0.05, 3.0, 0.6]])
    v2, states = run_executor(ex, 1.5)
    assert ex.failures == 1 and ex.log.events[0].kind in ("collision", "tunnel_broken",
                                                           "local_minimum")
    dv = np.diff(np.r_[v1[-1], v2]) / ex.dt
    assert dv.min() >= -1.0 - 1e-9  # decelerated within the limit
    assert v2[-1] == 0.0 and "stopped" in states
    assert planner.calls >= 1
    # the robot's reference stopped short of the wall
    assert strip.Q[0, 0] < x - 0.3


def test_replanning_resumes_on_a_planner_path(model, kin):
    strip = transport_strip(model, kin)
    obs = Obstacles(sphere_centres=[[0.0, 0.0, 0.5]], sphere_radii=[0.3])
    lo = np.r_[-3, -2, -np.pi, Q_ARM]
    hi = np.r_[3, 2, np.pi, Q_ARM]
    active = np.r_[np.ones(3, bool), np.zeros(6, bool)]
    rrt = RRTConnect(lo, hi, active, scale=np.r_[1, 1, 0.3, np.zeros(6)], seed=0)
    ex = StripExecutor(strip, lambda: obs, planner=rrt)
    run_executor(ex, 1.0)
    kinds = [e.kind for e in ex.log.events]
    assert kinds[0] == "initial_collision" and "replanned" in kinds
    assert ex.state == "drive" and strip.is_free(strip.Q, obs).all()


class RecordingPlanner:
    """Wraps a planner and keeps the paths it returned."""

    def __init__(self, planner):
        self.planner, self.paths = planner, []

    def plan(self, q_start, q_goal, is_free):
        path = self.planner.plan(q_start, q_goal, is_free)
        self.paths.append(path)
        return path


def test_replanned_paths_keep_the_plan_margin_or_fall_back_to_d_min(model, kin):
    obs = Obstacles(sphere_centres=[[0.0, 0.0, 0.5]], sphere_radii=[0.3])
    lo, hi = np.r_[-3, -2, -np.pi, Q_ARM], np.r_[3, 2, np.pi, Q_ARM]
    active = np.r_[np.ones(3, bool), np.zeros(6, bool)]

    def replanned(margin):
        rrt = RecordingPlanner(RRTConnect(lo, hi, active, scale=np.r_[1, 1, 0.3, np.zeros(6)],
                                          resolution=0.02, seed=0))
        strip = transport_strip(model, kin)
        ex = StripExecutor(strip, lambda: obs, planner=rrt, plan_margin=margin)
        run_executor(ex, 0.01)
        assert [e.kind for e in ex.log.events][:2] == ["initial_collision", "replanned"]
        path = next(p for p in rrt.paths if p is not None)
        t = np.linspace(0.0, 1.0, 40)[:, None, None]  # the path's edges, densely
        dense = (path[:-1] + t * (path[1:] - path[:-1])).reshape(-1, path.shape[1])
        pts = kin.points(dense)
        d = nearest_obstacle(pts.reshape(-1, 3), np.tile(kin.radii, dense.shape[0]), obs)
        return float(d.distance.min()), len(rrt.paths)

    clear, calls = replanned(0.25)
    assert clear >= 0.25 - 0.01 and calls == 1  # edges checked every 0.02 m
    # a margin no path in the room keeps (2 m): the planner falls back to the strip's d_min
    clear, calls = replanned(2.0)
    assert clear >= StripParams().d_min - 0.01 and calls == 2


def test_rrt_connect_is_deterministic_and_collision_free():
    def free(Q):
        Q = np.atleast_2d(Q)
        return np.linalg.norm(Q[:, :2] - [0.0, 0.0], axis=1) > 0.5

    lo, hi = np.array([-2.0, -2.0]), np.array([2.0, 2.0])
    p1 = RRTConnect(lo, hi, seed=3).plan(np.array([-1.5, 0.0]), np.array([1.5, 0.0]), free)
    p2 = RRTConnect(lo, hi, seed=3).plan(np.array([-1.5, 0.0]), np.array([1.5, 0.0]), free)
    assert p1 is not None
    np.testing.assert_array_equal(p1, p2)
    for a, b in zip(p1[:-1], p1[1:], strict=True):
        t = np.linspace(0, 1, 50)[:, None]
        assert free(a + t * (b - a)).all()


def test_speed_separation_monitoring():
    ssm = SpeedSeparation()
    for d in (0.4, 0.8, 1.5, 3.0):
        v = float(ssm.allowed_speed(d))
        assert v > 0 and float(ssm.protective_distance(v)) == pytest.approx(d)
    assert float(ssm.allowed_speed(0.2)) == 0.0
    # the person's 1.6 m/s during reaction and stopping dominates
    assert float(ssm.protective_distance(0.5)) == pytest.approx(
        1.6 * (0.1 + 0.5) + 0.05 + 0.125 + 0.1 + 0.05)


def test_moving_obstacles_are_met_where_they_will_be(model, kin):
    """With arrival times t, configuration j sees each obstacle translated by v t_j: the same
    distances and forces as a static obstacle set moved there (checked per configuration)."""
    strip = transport_strip(model, kin)
    rng = np.random.default_rng(5)
    v = rng.normal(0.0, 0.5, (3, 3))
    kw = dict(sphere_radii=[0.2], capsule_radii=[0.15], box_half_sizes=[[0.2, 0.2, 0.4]])
    pos = dict(sphere_centres=np.array([[0.0, 0.6, 0.5]]), capsule_a=np.array([[1.0, -0.5, 0.0]]),
               capsule_b=np.array([[1.0, -0.5, 1.2]]), box_centres=np.array([[-1.0, 0.5, 0.4]]))
    obs = Obstacles(**pos, **kw, velocity=v)
    t = np.linspace(0.0, 2.0, strip.n)
    st = kin.forward(strip.Q)
    cl = strip._clearance(st, obs, t)
    row = {"sphere_centres": 0, "capsule_a": 1, "capsule_b": 1, "box_centres": 2}
    for j in range(strip.n):
        moved = Obstacles(**{k: x + v[row[k]] * t[j] for k, x in pos.items()}, **kw)
        cj = strip._clearance(kin.forward(strip.Q[j]), moved)
        np.testing.assert_allclose(cl.distance[j], cj.distance[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(cl.force[j], cj.force[0], rtol=0, atol=1e-9)
    assert np.count_nonzero(cl.potential) > 0


def test_a_crossing_obstacle_is_passed_behind(model, kin):
    """A sphere below the line moving across it (+y): met where it is, it pushes the strip ahead
    of it (+y); met where it will be when the robot arrives, the strip bends behind it (−y)."""
    obs = Obstacles(sphere_centres=[[0.5, -0.9, 0.5]], sphere_radii=[0.3],
                    velocity=[[0.0, 0.9, 0.0]])
    side = {}
    for speed in (None, 0.5):
        strip = transport_strip(model, kin, StripParams(predict=2.0))
        strip.speed = speed
        for _ in range(150):
            assert strip.update(obs).ok
        side[speed] = float(strip.Q[1:-1, 1].mean())
    assert side[None] > 0.02 and side[0.5] < -0.02, side


def test_people_get_a_larger_clearance(model, kin):
    def bend(human):
        strip = transport_strip(model, kin)
        obs = Obstacles(capsule_a=[[0.0, 0.9, 0.2]], capsule_b=[[0.0, 0.9, 1.5]],
                        capsule_radii=[0.2], human=[human])
        for _ in range(300):
            strip.update(obs)
        return -strip.Q[:, 1].min()

    assert bend(True) > bend(False) + 0.1


def test_local_minimum_is_reported(model, kin):
    """A detour longer than max_length_ratio × the straight distance is a local minimum."""
    strip = transport_strip(model, kin, StripParams(max_length_ratio=1.02))
    obs = Obstacles(sphere_centres=[[0.0, 0.35, 0.5]], sphere_radii=[0.3])
    kinds = set()
    for _ in range(300):
        st = strip.update(obs)
        if st.failure:
            kinds.add(st.failure)
            break
    assert "local_minimum" in kinds or "initial_collision" in kinds
    strip2 = transport_strip(model, kin, StripParams(max_length_ratio=1.005))
    obs2 = Obstacles(sphere_centres=[[0.0, 0.75, 0.5]], sphere_radii=[0.3])
    fails = [strip2.update(obs2).failure for _ in range(300)]
    assert "local_minimum" in fails


# ---------------------------------------------------------------------------------------------
# obstacles that turn back: learned turning points, reflected prediction
# ---------------------------------------------------------------------------------------------


def _beat(y0, lo, hi, speed, t_end):
    """A Mover going back and forth between lo and hi (m, along y) at speed (m/s), at y0 when
    t = 0 moving towards hi: the world's own piecewise-linear motion (avoid-many's kind)."""
    from opspace.strips.scenario import Mover

    T = (hi - lo) / speed
    t0 = -(y0 - lo) / speed  # when it left lo
    times = t0 + T * np.arange(int(np.ceil((t_end - t0) / T)) + 2)
    ys = np.where(np.arange(times.size) % 2 == 0, lo, hi)
    return Mover("obstacle0", times, np.c_[np.full(times.size, 0.4), ys])


def test_predicted_shift_is_the_triangle_wave_between_learned_turning_points():
    """With its turning points known, the prediction of an obstacle going back and forth is
    where it really is (the world's piecewise-linear Mover) for every horizon; without, the
    straight line v t; with only the far one, its mirror image there."""
    from opspace.strips.clearance import predicted_shift

    lo, hi, v, y0 = -0.6, 0.5, 0.25, 0.1
    mv = _beat(y0, lo, hi, v, 30.0)
    c = np.array([[0.4, y0, 0.5]])
    t = np.linspace(0.0, 25.0, 2001)
    base = dict(sphere_centres=c, sphere_radii=[0.1], velocity=[[0.0, v, 0.0]])
    full = Obstacles(**base, turn_lo=[[-np.inf, lo, -np.inf]], turn_hi=[[np.inf, hi, np.inf]])
    truth = np.array([mv.at(tt) for tt in t])
    pred = c[0] + predicted_shift(full, np.zeros(t.size, int), t)
    np.testing.assert_allclose(pred[:, 1], truth[:, 1], atol=1e-9)
    np.testing.assert_array_equal(pred[:, [0, 2]], np.tile(c[0, [0, 2]], (t.size, 1)))
    free = predicted_shift(Obstacles(**base), np.zeros(t.size, int), t)
    np.testing.assert_allclose(free[:, 1], v * t, atol=1e-12)
    one = Obstacles(**base, turn_hi=[[np.inf, hi, np.inf]])
    y1 = y0 + predicted_shift(one, np.zeros(t.size, int), t)[:, 1]
    np.testing.assert_allclose(y1, np.where(y0 + v * t > hi, 2 * hi - y0 - v * t, y0 + v * t),
                               atol=1e-12)


def test_perception_learns_where_an_obstacle_turns_back():
    """Perception, fed a mocap sphere going back and forth as the scenario moves it, records
    its turning points within the distance it moves in one velocity window, and only after it
    has turned there."""
    from opspace.strips.perception import Perception

    xml = """<mujoco><worldbody><body name="obstacle0" mocap="true" pos="0.4 0 0.5">
      <geom type="sphere" size="0.1"/></body></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    lo, hi, v = -0.6, 0.5, 0.25
    mv = _beat(0.1, lo, hi, v, 12.0)
    per = Perception(m, obstacle_prefixes=("obstacle",))
    seen = []
    for i in range(12000):
        d.time = i * 1e-3
        d.mocap_pos[0, :2] = mv.at(d.time)
        mujoco.mj_kinematics(m, d)
        if i % 5 == 0:
            o = per(d)
            seen.append((d.time, o.turn_lo, o.turn_hi))
    tol = v * per.window + 1e-9
    for tt, tlo, thi in seen:
        t_hi = (hi - 0.1) / v  # first time at hi; at lo after another (hi − lo)/v
        if tt < t_hi:
            assert tlo is None or not np.isfinite(tlo).any()
            assert thi is None or not np.isfinite(thi).any()
    _, tlo, thi = seen[-1]
    assert hi - tol <= thi[0, 1] <= hi and lo <= tlo[0, 1] <= lo + tol
    assert not np.isfinite(tlo[0, [0, 2]]).any() and not np.isfinite(thi[0, [0, 2]]).any()


def test_perception_reads_the_scene_as_the_checked_obstacles():
    """Perception's obstacles (built without the constructor's checks) are those the checked
    constructor makes of the scene's geoms — a sphere, a capsule (its axis the geom's z), a
    turned box — with their velocities; the arrays are read-only, and a non-finite pose is a
    StateError."""
    from opspace.errors import StateError
    from opspace.strips.perception import Perception

    xml = """<mujoco><worldbody>
      <body name="obstacle0" mocap="true" pos="0.4 0 0.5"><geom type="sphere" size="0.1"/></body>
      <body name="person0" mocap="true" pos="1 1 0.9" euler="0.3 0 0">
        <geom type="capsule" size="0.2 0.6"/></body>
      <body name="walls" pos="0 -2 0.5" euler="0 0 0.4"><geom type="box" size="2 0.1 0.5"/></body>
      </worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    per = Perception(m, obstacle_prefixes=("obstacle", "person", "walls"))
    for i in range(3):
        d.time = 0.06 * i
        d.mocap_pos[0, 0] = 0.4 + 0.5 * d.time  # 0.5 m/s along x
        mujoco.mj_kinematics(m, d)
        o = per(d)
    ax = d.geom_xmat[1].reshape(3, 3)[:, 2] * m.geom_size[1, 1]
    ref = Obstacles(sphere_centres=d.geom_xpos[[0]], sphere_radii=m.geom_size[[0], 0],
                    capsule_a=d.geom_xpos[[1]] - ax, capsule_b=d.geom_xpos[[1]] + ax,
                    capsule_radii=m.geom_size[[1], 0], box_centres=d.geom_xpos[[2]],
                    box_rotations=d.geom_xmat[[2]].reshape(1, 3, 3),
                    box_half_sizes=m.geom_size[[2]], human=[False, True, False],
                    velocity=[[0.5, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    for f in ("sphere_centres", "sphere_radii", "capsule_a", "capsule_b", "capsule_radii",
              "box_centres", "box_rotations", "box_half_sizes", "human", "capsule_axis",
              "capsule_inv_l2", "capsule_perp"):
        np.testing.assert_array_equal(getattr(o, f), getattr(ref, f), err_msg=f)
        assert not getattr(o, f).flags.writeable, f
    np.testing.assert_allclose(o.velocity, ref.velocity, atol=1e-9)
    d.mocap_pos[0, 0] = np.nan
    mujoco.mj_kinematics(m, d)
    with pytest.raises(StateError, match="not finite"):
        per(d)
