"""The compiled kernel (opspace._kernel via opspace._fast) against the numpy reference.

The reference is the readable numpy code of model.py, dynamics.py and control.py, run on models
built with the kernel switched off (``_fast.disabled()``); the kernel side is driven directly
through ``opspace._fast``, so these tests mean the same before and after model.py / control.py
use the kernel. Tolerance: 1e-9 relative (to the largest entry). No timings are asserted here
(``benchmarks/bench_kernel.py`` measures them).
"""

import numpy as np
import pytest

from opspace import WholeBodyController, _fast, robots
from opspace.behaviors import BaseArmCoordination, JointLimitAvoidance, NominalPosture
from opspace.dynamics import inverse_inertia_robust, operational_space, task_space
from opspace.errors import ConfigError, StateError
from opspace.model import RobotModel
from opspace.tasks import OrientationTask, PoseTask, PositionTask, PostureTask

pytestmark = [pytest.mark.compiled,
              pytest.mark.skipif(not _fast.enabled(),
                                 reason="opspace._kernel is not built, or OPSPACE_KERNEL=0")]

ARM = [f"joint{i}" for i in range(1, 7)]
Q_ARM = robots.PUMA_POSTURES["qn"]
RTOL = 1e-9


def close(a, b, rtol=RTOL, what=""):
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape, f"{what}: shape {a.shape} != {b.shape}"
    scale = max(1.0, float(np.abs(b).max(initial=0.0)))
    err = float(np.abs(a - b).max(initial=0.0))
    assert err <= rtol * scale, f"{what}: max |Δ| = {err:.3g} > {rtol:g} × {scale:.3g}"


def close_dynamics(k, data):
    """The kernel's A, A⁻¹, b + g and g equal the numpy reference's at the same state."""
    close(k.M, data.M, what="M")
    close(k.Minv, data.Minv, what="Minv")
    close(k.nle, data.nle, what="nle")
    close(k.g, data.g, what="g")


def span_projector(X):
    """Orthogonal projector onto the column span of X (a basis-free comparison of subspaces)."""
    if X.shape[1] == 0:
        return np.zeros((X.shape[0], X.shape[0]))
    Q, _ = np.linalg.qr(X)
    return Q @ Q.T


def reference_model(path) -> RobotModel:
    with _fast.disabled():
        return RobotModel.from_mjcf(path)


@pytest.fixture(scope="module", params=["platform", "puma", "humanoid"])
def robot(request):
    """(numpy-reference model, kernel model) of one robot."""
    path = {"platform": robots.stanford_platform_path, "puma": robots.puma560_path,
            "humanoid": robots.humanoid24_path}[request.param]()
    ref = reference_model(path)
    assert ref.kernel_model is None if hasattr(ref, "kernel_model") else True
    km = _fast.kernel_model(ref)
    assert km is not None, "the kernel's model disagrees with Pinocchio's Python model"
    return ref, km


def random_state(model, rng, spread=0.9):
    lo, hi = model.limits.q_lower.copy(), model.limits.q_upper.copy()
    lo[~np.isfinite(lo)], hi[~np.isfinite(hi)] = -1.5, 1.5
    q = 0.5 * (lo + hi) + spread * 0.5 * (hi - lo) * rng.uniform(-1, 1, model.nq)
    return q, rng.normal(size=model.nv)


def effector(model) -> str:
    return "ee" if "ee" in model.frame_names else "right_hand"


# ------------------------------------------------------------------------------------ model
def test_frames_match_python_pinocchio(robot):
    ref, km = robot
    assert (km.nq, km.nv) == (ref.nq, ref.nv)
    assert km.frame_names() == [f.name for f in ref.pin_model.frames]


def test_model_quantities(robot):
    ref, km = robot
    k = _fast.new_kernel(km)
    data = ref.create_data()
    rng = np.random.default_rng(0)
    fids = sorted({ref.frame_id(effector(ref)), len(ref.frame_names) - 1, 1})
    for _ in range(10):
        q, v = random_state(ref, rng)
        data.update(q, v)
        k.update(q, v)
        close_dynamics(k, data)
        close(k.q, q, what="q")
        close(k.v, v, what="v")
        for fid in fids:
            close(k.frame_jacobian(fid), data.jacobian(fid), what=f"J[{fid}]")
            close(k.frame_Jdot_v(fid), data.frame_Jdot_v(fid), what=f"Jdot_v[{fid}]")
            p, R = k.frame_pose(fid)
            p0, R0 = data.frame_pose(fid)
            close(p, p0, what="p")
            close(R, R0, what="R")


def test_views_are_read_only_and_follow_updates(robot):
    ref, km = robot
    k = _fast.new_kernel(km)
    M = k.M
    assert not M.flags.writeable
    with pytest.raises(ValueError):
        M[0, 0] = 1.0
    q, v = random_state(ref, np.random.default_rng(1))
    k.update(q, v)
    close(M, ref.mass_matrix(q), what="view after update")


def test_bad_state_raises_the_reference_errors(robot):
    ref, km = robot
    k = _fast.new_kernel(km)
    q, v = random_state(ref, np.random.default_rng(2))
    bad = q.copy()
    bad[1] = np.nan
    with pytest.raises(StateError, match=r"q has non-finite entries at indices \[1\]"):
        _fast.update(k, bad, v, ref.nq, ref.nv)
    with pytest.raises(StateError, match="v must have shape"):
        _fast.update(k, q, v[:-1], ref.nq, ref.nv)
    # lists and integer arrays are converted, as np.asarray does in the reference
    q2, v2 = _fast.update(k, list(q), np.zeros(ref.nv, dtype=int), ref.nq, ref.nv)
    assert isinstance(q2, np.ndarray) and q2.dtype == float and v2.dtype == float
    close(k.M, ref.mass_matrix(q), what="M after converted input")


# ------------------------------------------------------------------------------------ dynamics
@pytest.fixture(autouse=True)
def exact_dead_coordinates(monkeypatch):
    """The reference's Λ with exactly zero rows/columns for dead task coordinates, as the kernel.

    A coordinate with s_ref,i = 0 (a zero row of J: the frame cannot move along it) gets d_i =
    1e-12 d_max in inverse_inertia_robust; in exact arithmetic Λ is 0 in its row and column, in
    floating point it holds LAPACK's eigenvector round-off amplified by 1e12 (~1e-5), which reaches
    μ and the torques. The kernel returns the exact zeros; the reference gets them here. Elsewhere
    (every s_ref,i > 0) this changes nothing.
    """
    import opspace.control
    import opspace.dynamics

    original = opspace.dynamics.inverse_inertia_robust

    def exact(Lambda_inv, rcond=opspace.dynamics.DEFAULT_RCOND, scale=None):
        Lam, rank, dropped = original(Lambda_inv, rcond, scale)
        dead = (np.diagonal(Lambda_inv) if scale is None else np.asarray(scale)) == 0.0
        if dead.any():
            Lam = Lam.copy()
            Lam[dead], Lam[:, dead] = 0.0, 0.0
        return Lam, rank, dropped

    monkeypatch.setattr(opspace.dynamics, "inverse_inertia_robust", exact)
    monkeypatch.setattr(opspace.control, "inverse_inertia_robust", exact)


def compare_os(f, o, what):
    for name in ("J", "Lambda", "Lambda_inv", "Jbar", "N", "mu", "p"):
        close(getattr(f, name), getattr(o, name), what=f"{what}: {name}")
    assert f.rank == o.rank, what
    assert f.dropped.shape == o.dropped.shape, what
    # dropped = D U_dropped: at dead coordinates D amplifies round-off by 1e12 (see above)
    dead = np.any(np.diagonal(o.Lambda_inv) == 0.0)
    close(span_projector(f.dropped), span_projector(o.dropped), 1e-4 if dead else 1e-7,
          f"{what}: dropped span")


@pytest.mark.parametrize("rows", [None, slice(0, 3), slice(3, 6), [0, 1, 2, 5], [],
                                  np.array([True, False, True, False, False, True])])
def test_operational_space(robot, rows):
    ref, km = robot
    k = _fast.new_kernel(km)
    data = ref.create_data()
    fid = ref.frame_id(effector(ref))
    rng = np.random.default_rng(3)
    for _ in range(8):
        q, v = random_state(ref, rng)
        o = operational_space(data, q, v, effector(ref), rows=rows)
        k.update(q, v)
        compare_os(_fast.operational_space(k, fid, rows, 1e-3), o, f"rows={rows}")


def test_task_space_arbitrary_jacobian(robot):
    ref, km = robot
    k = _fast.new_kernel(km)
    data = ref.create_data()
    rng = np.random.default_rng(4)
    for m in (1, 4, ref.nv):
        q, v = random_state(ref, rng)
        data.update(q, v)
        k.update(q, v)
        J, Jdv = rng.normal(size=(m, ref.nv)), rng.normal(size=m)
        compare_os(_fast.task_space(k, J, Jdv, 1e-3), task_space(data, J, Jdv, 1e-3), f"m={m}")


PUMA_SINGULAR = ([0.3, -0.6, 0.4, 0.5, 0.0, 0.2],  # wrist: q5 = 0
                 [0.0, 0.3, -1.52371, 0.0, 0.7, 0.0],  # elbow stretched
                 [0.0, 1.30897, -1.0, 0.0, 0.7, 0.0],  # shoulder (see test_control)
                 [0.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # the PUMA's zero pose


def puma_singular_states(model):
    """The PUMA's exact singularities, the platform's base anywhere."""
    out = []
    for arm in PUMA_SINGULAR:
        q = model.neutral()
        q[[model.dof_index(j) for j in ARM]] = arm
        if "base_x" in model.dof_names:
            q[:3] = [0.4, -0.2, 0.7]
        out.append(q)
    return out


def test_singular_configurations():
    """Rank-deficient tasks: ranks, Λ and the dropped directions match the reference."""
    for path in (robots.puma560_path(), robots.stanford_platform_path()):
        ref = reference_model(path)
        k = _fast.new_kernel(_fast.kernel_model(ref))
        data = ref.create_data()
        fid = ref.frame_id("ee")
        rng = np.random.default_rng(5)
        n_singular = 0
        for q in puma_singular_states(ref):
            v = rng.normal(size=ref.nv)
            for rcond in (1e-3, 1e-2, 0.3):
                o = operational_space(data, q, v, "ee", rcond=rcond)
                k.update(q, v)
                f = _fast.operational_space(k, fid, None, rcond)
                compare_os(f, o, f"{path.name} rcond={rcond}")
                n_singular += o.rank < 6
        assert n_singular > 0  # the cases above really are singular


def test_zero_and_degenerate_jacobians(robot):
    ref, km = robot
    k = _fast.new_kernel(km)
    data = ref.create_data()
    q, v = random_state(ref, np.random.default_rng(6))
    data.update(q, v)
    k.update(q, v)
    J = np.zeros((3, ref.nv))
    J[1, 0] = 1.0  # one row only: rank 1 of 3, with two rows exactly zero
    for Jt in (np.zeros((2, ref.nv)), J, np.vstack([J[1], J[1], 2 * J[1]])):
        Jdv = np.ones(Jt.shape[0])
        compare_os(_fast.task_space(k, Jt, Jdv, 1e-3), task_space(data, Jt, Jdv, 1e-3),
                   f"J={Jt[:, :2].tolist()}")


@pytest.mark.parametrize("frame", ["head", "r_foot", "waist_pitch", "chest"])
def test_frames_with_fewer_joints_than_task_rows(frame):
    """Frames moved by 1–5 joints (humanoid): rank-deficient 6-D tasks, some rows of J exactly 0."""
    ref = reference_model(robots.humanoid24_path())
    k = _fast.new_kernel(_fast.kernel_model(ref))
    data = ref.create_data()
    rng = np.random.default_rng(12)
    for _ in range(5):
        q, v = random_state(ref, rng)
        o = operational_space(data, q, v, frame)
        k.update(q, v)
        f = _fast.operational_space(k, ref.frame_id(frame), None, 1e-3)
        assert o.rank < 6
        compare_os(f, o, frame)


@pytest.mark.parametrize("m", [1, 3, 6])
def test_robust_inverse_threshold_cases(m):
    """Λ⁻¹ = J A⁻¹ Jᵀ with chosen eigenvalues: all kept, some below rcond, all exactly zero."""
    ref = reference_model(robots.puma560_path())
    k = _fast.new_kernel(_fast.kernel_model(ref))
    q = np.array(PUMA_SINGULAR[0]) + 0.3
    data = ref.create_data().update(q)
    k.update(q, np.zeros(ref.nv))
    rng = np.random.default_rng(7 + m)
    w, V = np.linalg.eigh(data.M)
    A_half = (V * np.sqrt(w)) @ V.T  # J = L^½ Q A^½ gives J A⁻¹ Jᵀ = L for orthonormal rows Q
    Q = np.linalg.qr(rng.normal(size=(ref.nv, ref.nv)))[0][:m]
    for s in ([1.0] * m, np.geomspace(1.0, 1e-7, m), [0.0] * m, [3.0] + [0.0] * (m - 1)):
        U = np.linalg.qr(rng.normal(size=(m, m)))[0]
        L_half = (U * np.sqrt(np.asarray(s, float))) @ U.T
        J = L_half @ Q @ A_half
        o = task_space(data, J, np.ones(m))
        f = _fast.task_space(k, J, np.ones(m), 1e-3)
        compare_os(f, o, f"s={np.round(s, 8).tolist()}")
        assert f.rank == inverse_inertia_robust(o.Lambda_inv)[1]


# ------------------------------------------------------------------------------------ control
def controllers(model, mode):
    """Controllers built like the scenarios': pose + posture, three levels, projected posture."""
    fixed = "base_x" not in model.dof_names
    q_nom = model.neutral()
    if "joint1" in model.dof_names:
        q_nom[[model.dof_index(j) for j in ARM]] = Q_ARM
    if fixed or "joint1" not in model.dof_names:
        behaviours = [NominalPosture(model, q_nom, k=16.0), JointLimitAvoidance(model)]
    else:
        behaviours = [BaseArmCoordination(model, ARM, Q_ARM, k_base=16.0, k_arm=16.0),
                      JointLimitAvoidance(model)]
    ee = effector(model)
    two = [PoseTask(ee, kp_pos=100.0, kp_rot=60.0), PostureTask(behaviours, kv=8.0)]
    three = [PositionTask(ee, kp=80.0), OrientationTask(ee, kp=50.0, kv=3.0),
             PostureTask(behaviours, kv=np.full(model.nv, 6.0))]
    return [WholeBodyController(model, two, posture_mode=mode),
            WholeBodyController(model, three, posture_mode=mode)]


def set_targets(ctl, model, q, rng):
    x, R = model.frame_pose(q, effector(model))
    for t in ctl.tasks:
        if isinstance(t, PoseTask):
            t.set_target(x + rng.normal(scale=0.05, size=3), R, rng.normal(size=3),
                         rng.normal(size=3), rng.normal(size=3), rng.normal(size=3))
        elif isinstance(t, PositionTask):
            t.set_target(x + rng.normal(scale=0.05, size=3), rng.normal(size=3),
                         rng.normal(size=3))
        elif isinstance(t, OrientationTask):
            t.set_target(R, rng.normal(size=3), rng.normal(size=3))


def kernel_cycle(ctl, k, data, q, v, sensors=None):
    """One kernel controller cycle at (q, v): what WholeBodyController.compute does with it."""
    data.update(q, v)  # the reference data serves the tasks that run their own compute()
    k.update(q, v)
    return _fast.controller_compute(ctl, k, data, sensors)


@pytest.mark.parametrize("mode", ["priority", "projected"])
def test_prioritized_torques(robot, mode):
    ref, km = robot
    rng = np.random.default_rng(8)
    for ctl in controllers(ref, mode):
        k = _fast.new_kernel(km)
        data = ref.create_data()
        for _ in range(6):
            q, v = random_state(ref, rng, spread=0.7)
            set_targets(ctl, ref, q, rng)
            tau_ref = ctl.compute(q, v)
            levels_ref = list(ctl.levels)
            G_ref, sat_ref = ctl.tau_unclipped.copy(), ctl.saturated
            errors_ref = [np.copy(t.error) for t in ctl.tasks]
            tau = kernel_cycle(ctl, k, data, q, v)
            close(ctl.tau_unclipped, G_ref, what=f"{mode}: Γ")
            close(tau, tau_ref, what=f"{mode}: τ")
            assert ctl.levels == levels_ref
            assert ctl.saturated == sat_ref
            for t, e in zip(ctl.tasks, errors_ref, strict=True):
                close(t.error, e, what=f"{t.name}.error")
        # the kernel evaluated every standard task itself (no fall-back to task.compute)
        for t in ctl.tasks:
            assert t._opspace_kernel_ok is True, (
                f"{type(t).__name__}: the kernel's evaluator no longer matches its compute(); "
                "update kernel/kernel.cpp + opspace/_fast.py (or drop it from _fast)")


def test_prioritized_at_singular_states():
    ref = reference_model(robots.puma560_path())
    k = _fast.new_kernel(_fast.kernel_model(ref))
    data = ref.create_data()
    rng = np.random.default_rng(9)
    for ctl in controllers(ref, "priority"):
        for q in puma_singular_states(ref):
            v = rng.normal(size=ref.nv)
            set_targets(ctl, ref, q, rng)
            tau_ref = ctl.compute(q, v)
            levels_ref, G_ref = list(ctl.levels), ctl.tau_unclipped.copy()
            tau = kernel_cycle(ctl, k, data, q, v)
            close(ctl.tau_unclipped, G_ref, what="Γ (singular)")
            close(tau, tau_ref, what="τ (singular)")
            assert ctl.levels == levels_ref


class _ForceTask(PositionTask):
    """A subclass (runs its own compute()) with a force hook, as unified motion/force tasks."""

    def blend_force(self, F, Lambda, sensors):
        return 0.5 * F + Lambda @ sensors["f"]


class _NoisyPose(PoseTask):
    pass


def test_force_hook_and_unknown_tasks():
    ref = reference_model(robots.stanford_platform_path())
    k = _fast.new_kernel(_fast.kernel_model(ref))
    data = ref.create_data()
    rng = np.random.default_rng(10)
    posture = PostureTask([NominalPosture(ref, ref.neutral(), k=9.0)], kv=4.0)
    ctl = WholeBodyController(ref, [_ForceTask("ee"), _NoisyPose("ee"), posture])
    for _ in range(4):
        q, v = random_state(ref, rng)
        x, R = ref.frame_pose(q, "ee")
        ctl.tasks[0].set_target(x + 0.01)
        ctl.tasks[1].set_target(x, R)
        sensors = {"f": rng.normal(size=3)}
        tau_ref = ctl.compute(q, v, sensors)
        G_ref = ctl.tau_unclipped.copy()
        tau = kernel_cycle(ctl, k, data, q, v, sensors)
        close(ctl.tau_unclipped, G_ref, what="Γ with force hook")
        close(tau, tau_ref, what="τ with force hook")


def test_a_task_that_changed_falls_back_to_its_own_compute():
    """The first kernel evaluation of a task is checked against task.compute(): a mismatch warns
    and that task then always runs its own code, so the torques stay the reference's."""
    ref = reference_model(robots.puma560_path())
    k = _fast.new_kernel(_fast.kernel_model(ref))
    data = ref.create_data()
    pose = PoseTask("ee")
    original = pose.compute
    pose.compute = lambda d: tuple(np.asarray(a) * s for a, s in zip(original(d), (1, 1, 2), strict=True))
    ctl = WholeBodyController(ref, [pose, PostureTask([JointLimitAvoidance(ref)], kv=5.0)])
    q, v = random_state(ref, np.random.default_rng(11))
    x, R = ref.frame_pose(q, "ee")
    pose.set_target(x + 0.02, R)
    tau_ref = ctl.compute(q, v)
    with pytest.warns(RuntimeWarning, match="differs from its compute"):
        tau = kernel_cycle(ctl, k, data, q, v)
    assert pose._opspace_kernel_ok is False
    close(tau, tau_ref, what="τ after fall-back")
    close(kernel_cycle(ctl, k, data, q, v), tau_ref, what="τ, second cycle")


def test_switch_off():
    path = robots.puma560_path()
    with _fast.disabled():
        assert not _fast.enabled()
        assert _fast.kernel_model(reference_model(path)) is None
    assert _fast.enabled()


FLOATING_MJCF = """<mujoco model="floating">
  <worldbody>
    <body name="trunk" pos="0 0 1">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="10" diaginertia="0.3 0.4 0.5"/>
      <body name="link1" pos="0.2 0 0">
        <joint name="ball" type="ball" armature="0.05"/>
        <inertial pos="0.1 0 0" mass="2" diaginertia="0.01 0.02 0.02"/>
        <body name="link2" pos="0.3 0 0">
          <joint name="hinge" type="hinge" axis="0 1 0" range="-2 2" armature="0.1"/>
          <inertial pos="0.1 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
          <site name="tip" pos="0.2 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def test_free_flyer_and_ball_joints(tmp_path):
    """nq ≠ nv (quaternions): model quantities, operational space and a manifold posture."""
    import pinocchio as pin

    path = tmp_path / "floating.xml"
    path.write_text(FLOATING_MJCF)
    ref = reference_model(path)
    assert ref.nq == ref.nv + 2
    km = _fast.kernel_model(ref)
    assert km is not None
    k = _fast.new_kernel(km)
    data = ref.create_data()
    fid = ref.frame_id("tip")
    q_nom = pin.randomConfiguration(ref.pin_model, -np.ones(ref.nq), np.ones(ref.nq))
    ctl = WholeBodyController(ref, [PositionTask("tip"), PostureTask(
        [NominalPosture(ref, q_nom, k=4.0), JointLimitAvoidance(ref)], kv=2.0)])
    rng = np.random.default_rng(13)
    for _ in range(5):
        q = pin.randomConfiguration(ref.pin_model, -np.ones(ref.nq), np.ones(ref.nq))
        v = rng.normal(size=ref.nv)
        data.update(q, v)
        k.update(q, v)
        close_dynamics(k, data)
        close(k.frame_Jdot_v(fid), data.frame_Jdot_v(fid), what="Jdot_v")
        compare_os(_fast.operational_space(k, fid, None, 1e-3),
                   operational_space(data, q, v, "tip"), "tip")
        ctl.tasks[0].set_target(ref.frame_pose(q, "tip")[0] + 0.1)
        tau_ref = ctl.compute(q, v)
        close(kernel_cycle(ctl, k, data, q, v), tau_ref, what="τ")
    assert all(t._opspace_kernel_ok for t in ctl.tasks)


# ------------------------------------------------------------------------------------ humanoid
def humanoid_states(ref, rng, n):
    """Random states near the humanoid's home posture, elbows in (self-collision active)."""
    from opspace.robots import humanoid as hm

    for _ in range(n):
        q = np.array(hm.POSTURES["home"]) + rng.uniform(-0.25, 0.25, ref.nq)
        q[ref.dof_index("l_shoulder_roll")], q[ref.dof_index("r_shoulder_roll")] = 0.02, -0.02
        yield q, rng.normal(scale=0.5, size=ref.nv)


@pytest.mark.parametrize("hierarchy", ["levels", "paper"])
def test_humanoid_cycle(hierarchy):
    """The humanoid's whole cycle (stacked hands, pointing tasks, self-collision, upright torso
    and gaze potentials) in one kernel call against the numpy reference."""
    from opspace.recipes import humanoid_controller as make_controller
    from opspace.robots import humanoid as hm

    ref = reference_model(robots.humanoid24_path())
    k = _fast.new_kernel(_fast.kernel_model(ref))
    data = ref.create_data()
    ctl, parts = make_controller(ref, hierarchy)
    sca = parts["self_collision"]
    rng = np.random.default_rng(14)
    active = 0
    for i, (q, v) in enumerate(humanoid_states(ref, rng, 6)):
        for task, f in ((parts["left"], hm.LEFT_HAND), (parts["right"], hm.RIGHT_HAND)):
            x, R = ref.frame_pose(q, f)
            task.set_target(x + rng.normal(scale=0.03, size=3), R, rng.normal(size=3),
                            rng.normal(size=3), rng.normal(size=3), rng.normal(size=3))
        if hierarchy == "levels":
            parts["gaze"].set_target(point=rng.normal([0.5, 0.0, 1.1], 0.1),
                                     velocity=rng.normal(size=3))
            # the opposite direction (the pointing error's degenerate branch) once
            parts["torso"].set_target(direction=(0.0, 0.0, -1.0) if i == 0 else
                                      rng.normal([0.0, 0.0, 1.0], 0.1))
        else:
            parts["gaze"].set_target(rng.normal([0.5, 0.0, 1.1], 0.1))
        active += int(np.sum(sca.distances(data.update(q)) < sca.d0))
        tau_ref = ctl.compute(q, v)
        levels_ref, G_ref = list(ctl.levels), ctl.tau_unclipped.copy()
        objs = [*ctl.tasks, parts["left"].position, parts["left"].orientation, parts["right"]]
        errors_ref = [np.copy(t.error) for t in objs]
        angles_ref = [t.angle for t in ctl.tasks if hasattr(t, "angle")]
        tau = kernel_cycle(ctl, k, data, q, v)
        close(ctl.tau_unclipped, G_ref, rtol=1e-10, what=f"{hierarchy}: Γ")
        close(tau, tau_ref, rtol=1e-10, what=f"{hierarchy}: τ")
        assert ctl.levels == levels_ref
        for t, e in zip(objs, errors_ref, strict=True):
            close(t.error, e, rtol=1e-10, what=f"{t.name}.error")
        close([t.angle for t in ctl.tasks if hasattr(t, "angle")], angles_ref, what="angles")
    assert active >= 6, "the states should exercise the self-collision potential"
    assert all(t._opspace_kernel_ok is True for t in ctl.tasks)
    assert ctl.tasks[-1].torque.shape == (ref.nv,)


def test_self_collision_gradient_with_overlapping_capsules():
    """The kernel's capsule distances and gradient (N·m) against SelfCollisionAvoidance's numpy
    code, with a large d0 (most pairs active, some overlapping)."""
    from opspace.behaviors import SelfCollisionAvoidance

    ref = reference_model(robots.humanoid24_path())
    k = _fast.new_kernel(_fast.kernel_model(ref))
    data = ref.create_data()
    sca = SelfCollisionAvoidance(ref, d0=0.3, k=400.0)
    ctl = WholeBodyController(ref, [PostureTask([sca], kv=0.0)])
    rng = np.random.default_rng(15)
    overlap = 0
    for q, v in humanoid_states(ref, rng, 5):
        q = q + rng.uniform(-0.6, 0.6, ref.nq)
        overlap += int(np.sum(sca.distances(data.update(q)) < 0))
        tau_ref = ctl.compute(q, v)
        grad_ref = sca.gradient(data.update(q, v))
        tau = kernel_cycle(ctl, k, data, q, v)
        close(ctl.tasks[0].error, grad_ref, rtol=1e-10, what="∇V self-collision")
        close(tau, tau_ref, rtol=1e-10, what="τ")
    assert overlap > 0
    assert ctl.tasks[0]._opspace_kernel_ok is True


class _Repel:
    """A behaviour the kernel does not know (its own gradient)."""

    name = "repel"

    def __init__(self, nv):
        self.w = np.linspace(0.5, 1.5, nv)

    def gradient(self, data):
        return self.w * np.sin(data.q)


def test_plan_follows_changed_task_lists_and_unknown_parts():
    """Unknown behaviours and tasks inside a stack run their own code from the kernel; replacing
    a controller's, a stack's or a posture's list rebuilds the plan."""
    from opspace.robots import humanoid as hm
    from opspace.tasks import PointingTask, TaskStack

    ref = reference_model(robots.humanoid24_path())
    k = _fast.new_kernel(_fast.kernel_model(ref))
    data = ref.create_data()
    left, right = PoseTask(hm.LEFT_HAND), _NoisyPose(hm.RIGHT_HAND)
    stack = TaskStack([left, right], name="hands")
    gaze = PointingTask(hm.HEAD, "x", kp=50.0, name="gaze")
    gaze.set_target(point=(1.0, 0.2, 1.4))
    posture = PostureTask([NominalPosture(ref, ref.neutral(), k=9.0), _Repel(ref.nv)], kv=4.0)
    ctl = WholeBodyController(ref, [stack, gaze, posture])
    rng = np.random.default_rng(16)
    changes = [lambda: posture.behaviors.append(JointLimitAvoidance(ref)),
               lambda: stack.tasks.pop(),
               lambda: setattr(ctl, "tasks", [stack, posture]),
               lambda: None]
    for change, (q, v) in zip(changes, humanoid_states(ref, rng, 4), strict=True):
        for t, f in ((left, hm.LEFT_HAND), (right, hm.RIGHT_HAND)):
            x, R = ref.frame_pose(q, f)
            t.set_target(x + 0.02, R)
        stack.dim = sum(t.dim for t in stack.tasks)
        tau_ref = ctl.compute(q, v)
        levels_ref = list(ctl.levels)
        tau = kernel_cycle(ctl, k, data, q, v)
        close(tau, tau_ref, rtol=1e-10, what="τ")
        close(stack.error, np.concatenate([t.error for t in stack.tasks]), what="stack error")
        assert ctl.levels == levels_ref
        change()
    with pytest.raises(ConfigError, match="frame origin"):  # the reference's error, typed
        gaze.set_target(point=ref.frame_pose(q, hm.HEAD)[0])
        ctl.tasks = [gaze]
        kernel_cycle(ctl, k, data, q, v)


def test_capsule_distances():
    """SelfCollisionAvoidance.distances in the kernel against its numpy closest points."""
    from opspace.behaviors import SelfCollisionAvoidance

    ref = reference_model(robots.humanoid24_path())
    k = _fast.new_kernel(_fast.kernel_model(ref))
    data = ref.create_data()
    sca = SelfCollisionAvoidance(ref)
    rng = np.random.default_rng(17)
    for q, v in humanoid_states(ref, rng, 4):
        q = q + rng.uniform(-0.6, 0.6, ref.nq)
        k.update(q, v)
        d_ref = sca.distances(data.update(q, v))
        close(_fast.capsule_distances(k, sca), d_ref, rtol=1e-12, what="capsule distances")
