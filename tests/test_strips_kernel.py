"""The compiled strip update (``opspace._strips``) against the numpy reference: kinematics, point
Jacobians (through ``Σ Jᵀ F``), distances, forces, tunnel, ``Δq`` and whole update sequences, on
random configurations and obstacles of every kind (spheres, capsules, boxes, people)."""

from __future__ import annotations

import functools

import mujoco
import numpy as np
import pytest

from opspace import backend, robots
from opspace.bench.strips import _model_from_xml, humanoid_mjcf
from opspace.errors import StateError
from opspace.strips import Obstacles, compiled, protective_hull_from_mujoco
from opspace.strips.kinematics import BatchKinematics
from opspace.strips.strip import ElasticStrip, JointTask, StripParams, internal_forces

pytestmark = [pytest.mark.compiled,
              pytest.mark.skipif(not compiled.enabled(), reason="opspace._strips not built / off")]

TOL = dict(rtol=1e-12, atol=1e-12)


@functools.cache
def _kin(which, backend_name=None):
    """(model, its batched kinematics) of ``which`` loaded with the backend ``backend_name``: the
    strips made on them follow that backend (made once per session: strips only read them)."""
    if which == "platform":
        model = robots.stanford_platform(backend=backend_name)
        mj = mujoco.MjModel.from_xml_path(str(model.mjcf_path))
        return model, BatchKinematics(model, protective_hull_from_mujoco(mj))
    # composite joints (several hinges in one body)
    model = _model_from_xml(humanoid_mjcf(), backend_name)
    mj = mujoco.MjModel.from_xml_path(str(model.mjcf_path))
    return model, BatchKinematics(model, protective_hull_from_mujoco(mj, max_overshoot=0.03))


@pytest.fixture(scope="module", params=["platform", "humanoid27"])
def robot(request):
    """(compiled model, its kinematics, the reference model's kinematics)."""
    model, kin = _kin(request.param, "compiled")
    return model, kin, _kin(request.param, "reference")[1]


def _obstacles(rng, pts, n_each=6, human=True, moving=False, turns=False):
    """Obstacles of every kind placed near random control points (many within d0, some
    penetrating), a third of them tagged human; with ``moving`` random velocities (m/s); with
    ``turns`` turning points within 0.3 m of each reference point (some axes without, some on
    the wrong side)."""
    def near(k):
        return pts[rng.integers(0, pts.shape[0], k)] + rng.normal(0.0, 0.25, (k, 3))

    rot = np.array([np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(n_each)])
    rot *= np.sign(np.linalg.det(rot))[:, None, None]
    ca = near(n_each)
    N = 3 * n_each
    o = Obstacles(sphere_centres=near(n_each), sphere_radii=rng.uniform(0.02, 0.2, n_each),
                     capsule_a=ca, capsule_b=ca + rng.normal(0.0, 0.3, (n_each, 3)),
                     capsule_radii=rng.uniform(0.02, 0.15, n_each),
                     box_centres=near(n_each), box_rotations=rot,
                     box_half_sizes=rng.uniform(0.02, 0.3, (n_each, 3)),
                     human=(rng.random(N) < 0.33) if human else np.zeros(N, bool),
                     velocity=rng.normal(0.0, 0.3, (N, 3)) if moving else None)
    if turns:
        from dataclasses import replace

        from opspace.strips.clearance import obstacle_bounds

        c = obstacle_bounds(o)[0]
        lo = c - rng.uniform(0.0, 0.3, (N, 3))
        hi = c + rng.uniform(0.0, 0.3, (N, 3))
        lo[rng.random((N, 3)) < 0.2] = -np.inf
        hi[rng.random((N, 3)) < 0.2] = np.inf
        wrong = rng.random((N, 3)) < 0.1  # the obstacle has left its learned range
        lo[wrong] = c[wrong] + 0.1
        hi[wrong] = np.maximum(hi[wrong], lo[wrong])
        o = replace(o, turn_lo=lo, turn_hi=hi)
    return o


def _pair(kin, ref_kin, Q, params, **kw):
    """The same strip on the compiled model's kinematics (the kernel) and on the reference
    model's (the numpy code): each follows its model's backend."""
    fast = ElasticStrip(kin, Q, params, **kw)
    ref = ElasticStrip(ref_kin, Q, params, **kw)
    assert fast._kernel is not None and ref._kernel is None
    return fast, ref


@pytest.mark.parametrize("human,turns", [(False, False), (True, False), (True, True)])
def test_kernel_evaluation_equals_numpy_reference(robot, human, turns):
    """(With people, the obstacles also move and the strip meets them where they will be; with
    turns, reflected at their learned turning points.)"""
    model, kin, ref_kin = robot
    rng = np.random.default_rng(7 + human + 2 * turns)
    nq = model.nq
    q_posture = rng.uniform(-1, 1, nq)
    q_posture[0] = np.nan
    params = StripParams(spacing=50.0, k_posture=3.0, move_start=False, predict=2.0)
    checked = 0
    for _ in range(4):
        K = int(rng.integers(3, 25))
        Q = rng.uniform(-1.5, 1.5, (K, nq))
        fast, ref = _pair(kin, ref_kin, Q, params, q_posture=q_posture)
        fast.Q = ref.Q = Q
        if human:
            fast.speed = ref.speed = 0.4
        rest = rng.uniform(0.0, 0.4, (K - 1, kin.P))
        rest[1, :3] = 0.0  # degenerate rest pair: r = 1/2
        fast.rest, ref.rest = rest.copy(), rest.copy()
        obs = _obstacles(rng, kin.points(Q).reshape(-1, 3), human=human, moving=human,
                         turns=turns)
        a, b = fast.evaluate(obs), ref._evaluate_numpy(obs)
        for x, y in [(a.st.points, b.st.points), (a.st.R, b.st.R), (a.st.o, b.st.o),
                     (a.st.axis, b.st.axis), (a.cl.distance, b.cl.distance),
                     (a.cl.human_distance, b.cl.human_distance), (a.cl.force, b.cl.force),
                     (a.cl.potential, b.cl.potential), (a.steps, b.steps), (a.seg, b.seg),
                     (a.tun.gaps, b.tun.gaps), (fast.rest, ref.rest)]:
            np.testing.assert_allclose(x, y, **TOL)
        # Δq = α W⁻¹ Σ Jᵀ F sums terms much larger than the result: its round-off is bounded by
        # ε Σ |terms|, with Σ |terms| ≤ α max W⁻¹ Σ_i |F_i| (1 + |p_i|) (|J_i| ≤ 1 + |p_i|)
        F = internal_forces(b.st.points, ref.rest, params.k_c) + b.cl.force
        terms = (np.linalg.norm(F, axis=2) * (1 + np.linalg.norm(b.st.points, axis=2))).sum(1)
        bound = params.step * fast.Winv.max() * terms.max()
        np.testing.assert_allclose(a.dq, b.dq, rtol=0, atol=1e-13 * bound)
        np.testing.assert_array_equal(a.cl.human, b.cl.human)
        np.testing.assert_array_equal(a.tun.in_collision, b.tun.in_collision)
        np.testing.assert_array_equal(a.tun.broken, b.tun.broken)
        assert a.tun.connected == b.tun.connected
        assert a.cl.pairs == b.cl.pairs > 0
        for x, y in [(a.min_clearance, b.min_clearance), (a.length, b.length),
                     (a.min_clearance_human, b.min_clearance_human)]:
            assert x == pytest.approx(y, rel=1e-12, abs=1e-12)
        # the test exercises repulsion, penetration and (with people) the human flags
        assert np.count_nonzero(b.cl.potential) > 10 and b.cl.distance.min() < 0.0
        assert not human or b.cl.human.any()
        checked += np.count_nonzero(b.cl.force.any(axis=-1))
    assert checked > 100


@pytest.mark.parametrize("turns", [False, True])
def test_kernel_is_free_equals_numpy_reference(robot, turns):
    """is_free's compiled clearance (no kinematic state, no forces) against the numpy one: the
    same distances (to people too) on random configurations against moving obstacles met where
    they will be when the robot leaving ``start`` gets there (reflected at turning points), and
    the same free/blocked answers at margins around the distances found."""
    from opspace.strips.clearance import strip_clearance

    model, kin, ref_kin = robot
    rng = np.random.default_rng(21 + turns)
    params = StripParams(predict=2.0)
    for _ in range(3):
        Q = rng.uniform(-1.5, 1.5, (int(rng.integers(1, 20)), model.nq))
        fast, ref = _pair(kin, ref_kin, np.stack([Q[0], Q[0] + 0.1]), params)
        fast.speed = ref.speed = 0.4
        obs = _obstacles(rng, kin.points(Q).reshape(-1, 3), moving=True, turns=turns)
        start = rng.uniform(-1.5, 1.5, model.nq)
        for st in (None, start):
            d, hd = compiled.clearance(fast._kernel, Q, obs, st, 0.0 if st is None else 0.4,
                                       params.predict, 0.5)
            t = None if st is None else np.minimum(
                np.linalg.norm(kin.points(Q) - kin.points(st)[0], axis=2).max(axis=1) / 0.4,
                params.predict)
            st_ref = ref_kin.forward(Q)
            cl = strip_clearance(st_ref.points, st_ref.group_centres, ref_kin.group_lo,
                                 ref_kin.group_hi, ref_kin.group_radius, ref_kin.radii, obs,
                                 d_cap=0.5, d0=0.5, k_r=1.0, d0_human=0.5, t=t)
            np.testing.assert_allclose(d, cl.distance, **TOL)
            np.testing.assert_allclose(hd, cl.human_distance, **TOL)
            assert d.min() < 0.5 and hd.min() < 0.5  # some within the cap, to people too
            for m in np.quantile(d.min(axis=1), [0.25, 0.5, 0.75]) + 1e-7:
                np.testing.assert_array_equal(fast.is_free(Q, obs, margin=m, start=st),
                                              ref.is_free(Q, obs, margin=m, start=st))


def test_human_distance_is_the_hulls_least_distance_to_people(robot):
    """``ElasticStrip.human_distance`` (the speed and separation monitoring's distance), compiled
    and numpy, against brute force: for every control sphere and every person (spheres and
    capsules, here), the distance of its centre to her surface less its radius, the point-to-
    segment distance written out (boxes: the reference's distances), the least of them; capped
    at ``d_cap``; +inf without people."""
    from dataclasses import replace

    from opspace.strips.geometry import distance_matrix

    model, kin, ref_kin = robot
    rng = np.random.default_rng(5)
    fast, ref = _pair(kin, ref_kin, np.zeros((2, model.nq)), StripParams())
    for _ in range(4):
        q = rng.uniform(-1.5, 1.5, model.nq)
        pts = kin.points(q[None])[0]
        obs = _obstacles(rng, pts, n_each=4)
        obs = replace(obs, human=np.arange(obs.n) % 2 == 1)  # people of every kind, and not
        sph = obs.human[:obs.n_spheres]
        cap = obs.human[obs.n_spheres:obs.n_spheres + obs.n_capsules]
        d = [np.linalg.norm(pts - c, axis=1) - r
             for c, r in zip(obs.sphere_centres[sph], obs.sphere_radii[sph], strict=True)]
        for a, b, r in zip(obs.capsule_a[cap], obs.capsule_b[cap], obs.capsule_radii[cap],
                           strict=True):
            u = np.clip((pts - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
            d.append(np.linalg.norm(pts - (a + u[:, None] * (b - a)), axis=1) - r)
        box = obs.human[obs.n_spheres + obs.n_capsules:]
        d += list(distance_matrix(pts, obs)[obs.n_spheres + obs.n_capsules:][box])
        want = float((np.array(d) - kin.radii).min())
        for cap_m in (10.0, 0.5 * want if want > 0 else 10.0):
            assert fast.human_distance(q, obs, d_cap=cap_m) == pytest.approx(min(want, cap_m),
                                                                              abs=1e-12)
            assert ref.human_distance(q, obs, d_cap=cap_m) == pytest.approx(min(want, cap_m),
                                                                             abs=1e-12)
    nobody = _obstacles(rng, pts, human=False)
    assert fast.human_distance(q, nobody) == ref.human_distance(q, nobody) == np.inf
    from opspace.errors import ConfigError
    for strip in (fast, ref):  # bad input: named, never a NaN distance
        with pytest.raises(StateError, match="human_distance q"):
            strip.human_distance(np.full(model.nq, np.nan), obs)
        with pytest.raises(StateError, match="human_distance q"):
            strip.human_distance(q[:-1], obs)
        with pytest.raises(ConfigError, match="d_cap"):
            strip.human_distance(q, obs, d_cap=0.0)
    with pytest.raises(StateError, match="select"):
        distance_matrix(pts, obs, select=np.ones(obs.n - 1, bool))


def test_kernel_generalized_force_is_the_jacobian_transpose(robot):
    """``Δq`` of the kernel with only repulsion on one configuration equals α W⁻¹ Jᵀ F from the
    explicit point Jacobians (an independent computation of Σ Jᵀ F)."""
    model, kin, ref_kin = robot
    rng = np.random.default_rng(3)
    Q = rng.uniform(-1.0, 1.0, (3, model.nq))
    params = StripParams(spacing=50.0, k_c=1e-9, max_step=1e9)
    fast, _ = _pair(kin, ref_kin, Q, params)
    fast.Q = Q
    obs = _obstacles(rng, kin.points(Q).reshape(-1, 3), human=False)
    ev = fast.evaluate(obs)
    J = kin.point_jacobians(kin.forward(Q))  # (K, P, 3, nv)
    F = ev.cl.force.copy()
    F[1] += params.k_c * 0.0  # (k_c ≈ 0: the internal force is negligible at 1e-9)
    want = params.step * np.einsum("kpcv,kpc->kv", J, F) * fast.Winv
    want[-1] = 0.0
    scale = np.abs(want).max()
    assert scale > 1e-3
    np.testing.assert_allclose(ev.dq, want, rtol=0, atol=1e-7 * scale)


def test_kernel_and_reference_updates_agree_over_a_run():
    """Whole updates (task projection, insertion, removal) on a transport strip with a moving
    obstacle: both strips stay the same configurations."""
    model, kin = _kin("platform", "compiled")
    ref_kin = _kin("platform", "reference")[1]
    arm = [f"joint{i}" for i in range(1, 7)]
    q0 = np.r_[-2.0, 0.0, 0.0, robots.PUMA_POSTURES["qn"]]
    q1 = np.r_[2.0, 0.0, 0.0, robots.PUMA_POSTURES["qn"]]
    active = np.zeros(model.nv, bool)
    active[:3] = True
    fast, ref = _pair(kin, ref_kin, np.array([q0, q1]), StripParams(),
                      task=JointTask(model, arm), active=active)
    events = 0
    for t in range(120):
        obs = Obstacles(sphere_centres=[[0.0, 1.2 - 0.01 * t, 0.6]], sphere_radii=[0.3],
                        capsule_a=[[0.5, -1.0, 0.0]], capsule_b=[[0.5, -1.0, 1.5]],
                        capsule_radii=[0.2], human=[False, True])
        sa, sb = fast.update(obs), ref.update(obs)
        assert (sa.failure, sa.n, sa.inserted, sa.removed) == (sb.failure, sb.n, sb.inserted,
                                                              sb.removed)
        events += sa.inserted + sa.removed
        np.testing.assert_allclose(fast.Q, ref.Q, rtol=0, atol=1e-9)
    assert events > 0 and np.abs(fast.Q[:, 1]).max() > 0.05  # the strip did deform


def test_strips_follow_their_models_backend_not_the_process_default(robot):
    """A strip (and the obstacle potential) on a compiled model's kinematics uses the kernel, on
    a reference model's the numpy code, whatever the process default says."""
    from opspace.behaviors.obstacles import ObstacleAvoidance

    model, kin, ref_kin = robot
    for default in ("reference", "compiled"):
        with backend.use(default):
            _pair(kin, ref_kin, np.zeros((3, model.nq)), StripParams(spacing=50.0))
            assert ObstacleAvoidance(kin)._kernel is not None
            assert ObstacleAvoidance(ref_kin)._kernel is None


def test_kernel_rejects_bad_configurations(robot):
    model, kin, ref_kin = robot
    Q = np.zeros((3, model.nq))
    fast, _ = _pair(kin, ref_kin, Q, StripParams(spacing=50.0))
    fast.Q = Q.copy()
    fast.Q[1, 2] = np.nan
    with pytest.raises(StateError):
        fast.evaluate(Obstacles())
    fast.Q = np.zeros((3, model.nq + 1))
    with pytest.raises(StateError):
        fast.evaluate(Obstacles())


@pytest.mark.parametrize("d0_human", [None, 0.5])
def test_obstacle_avoidance_behaviour_kernel_equals_reference(robot, d0_human):
    """The posture potential V_obstacle, its gradient (N·m) and the clearance through the strip
    kernel equal the numpy reference, with and without people, with a coordinate mask."""
    from opspace.behaviors.obstacles import ObstacleAvoidance

    model, kin, ref_kin = robot
    rng = np.random.default_rng(3)
    mask = np.arange(3, kin.nv) if kin.nv > 3 else None
    fast = ObstacleAvoidance(kin, k_r=400.0, d0=0.3, d0_human=d0_human, dofs=mask)
    ref = ObstacleAvoidance(ref_kin, k_r=400.0, d0=0.3, d0_human=d0_human, dofs=mask)
    assert fast._kernel is not None and ref._kernel is None
    active = 0
    for _ in range(20):
        q = model.neutral() + rng.normal(0.0, 0.3, model.nq)
        o = _obstacles(rng, kin.points(q[None])[0])
        fast.set_obstacles(o)
        ref.set_obstacles(o)
        (Vf, gf, df), (Vr, gr, dr) = fast._eval(q), ref._eval(q)
        scale = 1.0 + np.abs(gr).max()
        np.testing.assert_allclose(gf, gr, rtol=1e-11, atol=1e-11 * scale)
        np.testing.assert_allclose([Vf, df], [Vr, dr], rtol=1e-11, atol=1e-12)
        active += bool(np.any(gr))
    assert active >= 15  # the obstacles really act


def _bent_run(*strips, updates=70):
    """``updates`` whole updates of the strips against a sphere crossing them (its velocity
    sensed, m/s, so a strip meets it where it will be) and a person standing aside, the robot
    advancing along each strip as the executor moves it; yields their statuses after each."""
    for t in range(updates):
        y = -1.0 + 0.025 * t
        obs = Obstacles(sphere_centres=[[0.1, y, 0.5]], sphere_radii=[0.3],
                        capsule_a=[[0.8, -1.1, 0.0]], capsule_b=[[0.8, -1.1, 1.6]],
                        capsule_radii=[0.2], human=[False, True],
                        velocity=[[0.0, 1.25, 0.0], [0.0, 0.0, 0.0]])
        yield [s.update(obs) for s in strips]
        for s in strips:
            s.advance_start(0.3)
            if t % 15 == 14:
                s.drop_first()


def test_whole_compiled_update_equals_numpy_reference():
    """The whole update as one kernel call (compiled.update_strip: evaluation, straightening
    towards the chord with the shortcut's check, failures, insertion and removal) against the
    numpy reference on a transport strip bent by a crossing obstacle that then leaves: the same
    configurations, rest lengths, targets and status after every update, to ~1e-12. A reference
    with the straightening perturbed by 1e-6 parts leaves that tolerance: the comparison sees
    the straightening."""
    from dataclasses import replace

    model, kin = _kin("platform", "compiled")
    ref_kin = _kin("platform", "reference")[1]
    arm = [f"joint{i}" for i in range(1, 7)]
    q0 = np.r_[-1.6, 0.0, 0.0, robots.PUMA_POSTURES["qn"]]
    q1 = np.r_[1.6, 0.0, 0.0, robots.PUMA_POSTURES["qn"]]
    active = np.zeros(model.nv, bool)
    active[:3] = True
    params = StripParams(predict=0.5, straighten=0.3, shortcut_margin=0.25, k_c=55.0,
                         max_step=0.02, spacing=0.2)
    kw = dict(task=JointTask(model, arm), active=active)
    fast, ref = _pair(kin, ref_kin, np.array([q0, q1]), params, **kw)
    off = ElasticStrip(ref_kin, np.array([q0, q1]), replace(params, straighten=0.3 * (1 + 1e-6)),
                       **kw)
    for s in (fast, ref, off):
        s.speed = 0.4
    checks = {"free": 0, "blocked": 0}
    chord_free = ref._chord_free

    def counted(obs):  # the reference's shortcut checks, counted
        free = chord_free(obs)
        checks["free" if free else "blocked"] += 1
        return free

    ref._chord_free = counted
    events, bend, worst_off = 0, 0.0, 0.0
    for sa, sb, _ in _bent_run(fast, ref, off):
        assert (sa.failure, sa.n, sa.inserted, sa.removed, sa.gaps, sa.pairs, sa.message,
                sa.ahead) == (sb.failure, sb.n, sb.inserted, sb.removed, sb.gaps, sb.pairs,
                              sb.message, sb.ahead)
        for x, y in [(sa.moved, sb.moved), (sa.min_clearance, sb.min_clearance),
                     (sa.min_clearance_human, sb.min_clearance_human), (sa.length, sb.length)]:
            assert x == pytest.approx(y, rel=1e-12, abs=1e-12)
        for x, y in [(fast.Q, ref.Q), (fast.rest, ref.rest), (fast.targets, ref.targets),
                     (fast.segment_lengths(), ref.segment_lengths())]:
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast.last_clearance().distance,
                                   ref.last_clearance().distance, rtol=0, atol=1e-12)
        events += sa.inserted + sa.removed
        bend = max(bend, float(np.abs(ref.Q[:, 1]).max()))
        if off.n == ref.n:
            worst_off = max(worst_off, float(np.abs(off.Q - ref.Q).max()))
    # the run bent the strip, changed its structure and checked the shortcut both ways
    assert bend > 0.1 and events > 0 and checks["free"] > 0 and checks["blocked"] > 0
    assert worst_off > 1e-9  # the perturbed reference is seen (1000× the tolerance)

