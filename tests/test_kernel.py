"""The compiled backend against the numpy reference, through the public API.

Every robot is loaded twice from the same file, ``backend="reference"`` (the readable numpy code
of model.py, dynamics.py, control.py and the tasks' ``compute`` / behaviours' ``gradient``) and
``backend="compiled"`` (kernel/kernel.cpp, fed by the tasks' and behaviours' compiled forms);
the same task objects serve both controllers. Tolerance: 1e-10 relative (to the largest entry).
No timings are asserted here (``opspace bench`` measures them).
"""

import numpy as np
import pytest
from twins import RTOL, close, pair

from opspace import WholeBodyController, backend, robots
from opspace.behaviors import BaseArmCoordination, JointLimitAvoidance, NominalPosture
from opspace.dynamics import inverse_inertia_robust, operational_space, task_space
from opspace.errors import BackendError, ConfigError, StateError
from opspace.model import RobotModel
from opspace.tasks import OrientationTask, PoseTask, PositionTask, PostureTask, Task

pytestmark = [pytest.mark.compiled,
              pytest.mark.skipif(not backend.available(), reason="opspace._kernel is not built")]

ARM = [f"joint{i}" for i in range(1, 7)]
Q_ARM = robots.PUMA_POSTURES["qn"]


def close_dynamics(fast, ref):
    """A, A⁻¹, b + g and g of two RobotData at the same state are equal."""
    close(fast.M, ref.M, what="M")
    close(fast.Minv, ref.Minv, what="Minv")
    close(fast.nle, ref.nle, what="nle")
    close(fast.g, ref.g, what="g")


def span_projector(X):
    """Orthogonal projector onto the column span of X (a basis-free comparison of subspaces)."""
    if X.shape[1] == 0:
        return np.zeros((X.shape[0], X.shape[0]))
    Q, _ = np.linalg.qr(X)
    return Q @ Q.T


@pytest.fixture(scope="module", params=["platform", "puma", "humanoid"])
def robot(request):
    """(numpy-reference model, compiled model) of one robot."""
    return pair({"platform": robots.stanford_platform_path, "puma": robots.puma560_path,
                 "humanoid": robots.humanoid24_path}[request.param]())


def random_state(model, rng, spread=0.9):
    lo, hi = model.limits.q_lower.copy(), model.limits.q_upper.copy()
    lo[~np.isfinite(lo)], hi[~np.isfinite(hi)] = -1.5, 1.5
    q = 0.5 * (lo + hi) + spread * 0.5 * (hi - lo) * rng.uniform(-1, 1, model.nq)
    return q, rng.normal(size=model.nv)


def effector(model) -> str:
    return "ee" if "ee" in model.frame_names else "right_hand"


# ------------------------------------------------------------------------------------ backend
def test_backend_choice_per_model(monkeypatch):
    path = robots.puma560_path()
    assert backend.resolve(None) == backend.default()
    with backend.use("reference"):
        assert RobotModel.from_mjcf(path).backend == "reference"
        assert RobotModel.from_mjcf(path, backend="compiled").backend == "compiled"
    with pytest.raises(BackendError, match="must be one of"):
        RobotModel.from_mjcf(path, backend="fast")
    data = RobotModel.from_mjcf(path, backend="reference").create_data()
    assert data.backend == "reference" and data.kernel is None
    # not built: an explicit choice names how to build it; the default falls back
    monkeypatch.setattr(backend, "_kernel", None)
    assert not backend.available() and backend.default() == "reference"
    with pytest.raises(BackendError, match="make setup"):
        RobotModel.from_mjcf(path, backend="compiled")
    assert RobotModel.from_mjcf(path).backend == "reference"


def test_every_robot_factory_takes_the_models_backend():
    """robots.puma560 / stanford_platform / humanoid24 and robots.load choose per model, whatever
    the default: both models live side by side and agree."""
    rng = np.random.default_rng(5)
    for factory, name in ((robots.puma560, "puma"), (robots.stanford_platform, "platform"),
                          (robots.humanoid24, "humanoid")):
        with backend.use("reference"):  # the default does not decide an explicit choice
            fast = factory(backend="compiled")
            by_name = robots.load(name, backend="compiled")
        ref = factory(backend="reference")
        assert (fast.backend, by_name.backend, ref.backend) == ("compiled", "compiled",
                                                                "reference")
        assert robots.load(name, backend="reference").backend == "reference"
        q, v = random_state(ref, rng)
        close_dynamics(fast.create_data().update(q, v), ref.create_data().update(q, v))
    with backend.use("reference"):  # a URDF robot of the catalogue, likewise
        ur5 = robots.load("ur5", backend="compiled")
    assert ur5.backend == "compiled" and robots.load("ur5", backend="reference").backend == \
        "reference"
    with pytest.raises(BackendError, match="must be one of"):
        robots.load("puma", backend="fast")


def test_model_without_a_file_cannot_be_compiled():
    ref = RobotModel.from_mjcf(robots.puma560_path(), backend="reference")
    with pytest.raises(BackendError, match="MJCF or URDF"):
        RobotModel(ref.pin_model, name="bare", source=ref.source, dof_names=ref.dof_names,
                   limits=ref.limits, backend="compiled")


# ------------------------------------------------------------------------------------ model
def test_frames_match_python_pinocchio(robot):
    ref, fast = robot
    km = fast.kernel_model
    assert (km.nq, km.nv) == (ref.nq, ref.nv)
    assert km.frame_names() == [f.name for f in ref.pin_model.frames]


def test_model_quantities(robot):
    ref, fast = robot
    dc, dr = fast.create_data(), ref.create_data()
    rng = np.random.default_rng(0)
    fids = sorted({ref.frame_id(effector(ref)), len(ref.frame_names) - 1, 1})
    for _ in range(10):
        q, v = random_state(ref, rng)
        dr.update(q, v)
        dc.update(q, v)
        close_dynamics(dc, dr)
        close(dc.kernel.q, q, what="q")
        close(dc.kernel.v, v, what="v")
        for fid in fids:
            close(dc.jacobian(fid), dr.jacobian(fid), what=f"J[{fid}]")
            close(dc.frame_Jdot_v(fid), dr.frame_Jdot_v(fid), what=f"Jdot_v[{fid}]")
            p, R = dc.frame_pose(fid)
            p0, R0 = dr.frame_pose(fid)
            close(p, p0, what="p")
            close(R, R0, what="R")


def test_views_are_read_only_and_follow_updates(robot):
    ref, fast = robot
    data = fast.create_data()
    M = data.M
    assert not M.flags.writeable
    with pytest.raises(ValueError):
        M[0, 0] = 1.0
    q, v = random_state(ref, np.random.default_rng(1))
    data.update(q, v)
    close(M, ref.mass_matrix(q), what="view after update")


def test_bad_state_raises_the_reference_errors(robot):
    ref, fast = robot
    data = fast.create_data()
    q, v = random_state(ref, np.random.default_rng(2))
    bad = q.copy()
    bad[1] = np.nan
    with pytest.raises(StateError, match=r"q has non-finite entries at indices \[1\]"):
        data.update(bad, v)
    with pytest.raises(StateError, match="v must have shape"):
        data.update(q, v[:-1])
    # lists and integer arrays are converted, as np.asarray does in the reference
    data.update(list(q), np.zeros(ref.nv, dtype=int))
    assert isinstance(data.q, np.ndarray) and data.q.dtype == float and data.v.dtype == float
    close(data.M, ref.mass_matrix(q), what="M after converted input")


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
    ref, fast = robot
    dc, dr = fast.create_data(), ref.create_data()
    rng = np.random.default_rng(3)
    for _ in range(8):
        q, v = random_state(ref, rng)
        compare_os(operational_space(dc, q, v, effector(ref), rows=rows),
                   operational_space(dr, q, v, effector(ref), rows=rows), f"rows={rows}")


def test_operational_space_of_a_model_uses_its_own_data(robot):
    """``operational_space(model, …)`` updates the model's one RobotData (no allocation per
    call) and gives what a RobotData of one's own gives."""
    ref, fast = robot
    rng = np.random.default_rng(31)
    for model in (ref, fast):
        data = model.data
        assert model.data is data
        for _ in range(3):
            q, v = random_state(ref, rng)
            o = operational_space(model, q, v, effector(ref))
            assert model.data is data and np.array_equal(data.q, q)
            compare_os(o, operational_space(model.create_data(), q, v, effector(ref)), "model")


def test_task_space_arbitrary_jacobian(robot):
    ref, fast = robot
    dc, dr = fast.create_data(), ref.create_data()
    rng = np.random.default_rng(4)
    for m in (1, 4, ref.nv):
        q, v = random_state(ref, rng)
        dr.update(q, v)
        dc.update(q, v)
        J, Jdv = rng.normal(size=(m, ref.nv)), rng.normal(size=m)
        compare_os(task_space(dc, J, Jdv, 1e-3), task_space(dr, J, Jdv, 1e-3), f"m={m}")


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
        ref, fast = pair(path)
        dc, dr = fast.create_data(), ref.create_data()
        rng = np.random.default_rng(5)
        n_singular = 0
        for q in puma_singular_states(ref):
            v = rng.normal(size=ref.nv)
            for rcond in (1e-3, 1e-2, 0.3):
                o = operational_space(dr, q, v, "ee", rcond=rcond)
                compare_os(operational_space(dc, q, v, "ee", rcond=rcond), o,
                           f"{path.name} rcond={rcond}")
                n_singular += o.rank < 6
        assert n_singular > 0  # the cases above really are singular


def test_zero_and_degenerate_jacobians(robot):
    ref, fast = robot
    dc, dr = fast.create_data(), ref.create_data()
    q, v = random_state(ref, np.random.default_rng(6))
    dr.update(q, v)
    dc.update(q, v)
    J = np.zeros((3, ref.nv))
    J[1, 0] = 1.0  # one row only: rank 1 of 3, with two rows exactly zero
    for Jt in (np.zeros((2, ref.nv)), J, np.vstack([J[1], J[1], 2 * J[1]])):
        Jdv = np.ones(Jt.shape[0])
        compare_os(task_space(dc, Jt, Jdv, 1e-3), task_space(dr, Jt, Jdv, 1e-3),
                   f"J={Jt[:, :2].tolist()}")


@pytest.mark.parametrize("frame", ["head", "r_foot", "waist_pitch", "chest"])
def test_frames_with_fewer_joints_than_task_rows(frame):
    """Frames moved by 1–5 joints (humanoid): rank-deficient 6-D tasks, some rows of J exactly 0."""
    ref, fast = pair(robots.humanoid24_path())
    dc, dr = fast.create_data(), ref.create_data()
    rng = np.random.default_rng(12)
    for _ in range(5):
        q, v = random_state(ref, rng)
        o = operational_space(dr, q, v, frame)
        assert o.rank < 6
        compare_os(operational_space(dc, q, v, frame), o, frame)


@pytest.mark.parametrize("m", [1, 3, 6])
def test_robust_inverse_threshold_cases(m):
    """Λ⁻¹ = J A⁻¹ Jᵀ with chosen eigenvalues: all kept, some below rcond, all exactly zero."""
    ref, fast = pair(robots.puma560_path())
    q = np.array(PUMA_SINGULAR[0]) + 0.3
    dr = ref.create_data().update(q)
    dc = fast.create_data().update(q)
    rng = np.random.default_rng(7 + m)
    w, V = np.linalg.eigh(dr.M)
    A_half = (V * np.sqrt(w)) @ V.T  # J = L^½ Q A^½ gives J A⁻¹ Jᵀ = L for orthonormal rows Q
    Q = np.linalg.qr(rng.normal(size=(ref.nv, ref.nv)))[0][:m]
    for s in ([1.0] * m, np.geomspace(1.0, 1e-7, m), [0.0] * m, [3.0] + [0.0] * (m - 1)):
        U = np.linalg.qr(rng.normal(size=(m, m)))[0]
        L_half = (U * np.sqrt(np.asarray(s, float))) @ U.T
        J = L_half @ Q @ A_half
        o = task_space(dr, J, np.ones(m))
        f = task_space(dc, J, np.ones(m), 1e-3)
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


def twin(ctl, model):
    """The same controller (class, options and the very same task objects) on ``model``."""
    return type(ctl)(model, ctl.tasks, posture_mode=ctl.posture_mode, tau_limit=ctl.tau_limit,
                     rcond=ctl.rcond)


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


def outputs(ctl, objs=()):
    """What a cycle leaves: levels, Γ, saturation and every task's (and ``objs``') error."""
    return (list(ctl.levels), ctl.tau_unclipped.copy(), ctl.saturated,
            [np.copy(t.error) for t in (*ctl.tasks, *objs)])


def compare_cycles(ctl_ref, ctl_fast, q, v, sensors=None, rtol=RTOL, objs=(), what=""):
    """One cycle of each controller at (q, v) (shared tasks): equal torques, Γ, levels, errors."""
    tau_ref = ctl_ref.compute(q, v, sensors)
    levels, G, sat, errors = outputs(ctl_ref, objs)
    tau = ctl_fast.compute(q, v, sensors)
    close(ctl_fast.tau_unclipped, G, rtol, what=f"{what} Γ")
    close(tau, tau_ref, rtol, what=f"{what} τ")
    assert ctl_fast.levels == levels
    assert ctl_fast.saturated == sat
    for t, e in zip((*ctl_fast.tasks, *objs), errors, strict=True):
        close(t.error, e, rtol, what=f"{t.name}.error")
    return tau


@pytest.mark.parametrize("mode", ["priority", "projected"])
def test_prioritized_torques(robot, mode):
    ref, fast = robot
    rng = np.random.default_rng(8)
    for ctl in controllers(ref, mode):
        ctl_fast = twin(ctl, fast)
        for _ in range(6):
            q, v = random_state(ref, rng, spread=0.7)
            set_targets(ctl, ref, q, rng)
            compare_cycles(ctl, ctl_fast, q, v, what=mode)
        # every level ran from its compiled form (no Python part in the plan)
        assert all(not callable(p) for lv in ctl_fast.compiled_forms for p in lv)


def test_prioritized_at_singular_states():
    ref, fast = pair(robots.puma560_path())
    rng = np.random.default_rng(9)
    for ctl in controllers(ref, "priority"):
        ctl_fast = twin(ctl, fast)
        for q in puma_singular_states(ref):
            v = rng.normal(size=ref.nv)
            set_targets(ctl, ref, q, rng)
            compare_cycles(ctl, ctl_fast, q, v, what="singular")


class _ForceTask(PositionTask):
    """A subclass with a force hook, as unified motion/force tasks (its compiled form stays)."""

    def blend_force(self, F, Lambda, sensors):
        return 0.5 * F + Lambda @ sensors["f"]


class _ScaledPose(PoseTask):
    """A user's subclass that changes compute() (and not compiled()): its own code must run."""

    def compute(self, data):
        J, Jdv, F = super().compute(data)
        return J, Jdv, 0.5 * F


class _Damped(Task):
    """A Python-only task, as a user writes one: damp the effector's linear velocity,
    F* = −k ẋ (m/s²), error = ẋ (m/s)."""

    dim = 3

    def __init__(self, frame, k=5.0):
        self.frame, self.k, self.name = frame, k, "damped"
        self.error = np.zeros(3)

    def compute(self, data):
        J = data.jacobian(self.frame)[:3]
        self.error[:] = J @ data.v
        return J, data.frame_Jdot_v(self.frame)[:3], -self.k * self.error


def test_force_hook_subclasses_and_python_tasks_in_the_compiled_cycle():
    """A force hook, a subclass whose compute() changed (it runs, not the parent's compiled
    form), a compute() replaced on the object, and a Python-only task: the compiled cycle
    gives the reference's torques with all of them."""
    ref, fast = pair(robots.stanford_platform_path())
    rng = np.random.default_rng(10)
    posture = PostureTask([NominalPosture(ref, ref.neutral(), k=9.0)], kv=4.0)
    patched = PositionTask("ee", kp=30.0, name="patched")
    original = patched.compute
    patched.compute = lambda d: tuple(np.asarray(a) * s for a, s in
                                      zip(original(d), (1, 1, 2), strict=True))
    ctl = WholeBodyController(ref, [_ForceTask("ee"), _ScaledPose("ee"), patched,
                                    _Damped("flange"), posture])
    ctl_fast = twin(ctl, fast)
    for _ in range(4):
        q, v = random_state(ref, rng)
        x, R = ref.frame_pose(q, "ee")
        ctl.tasks[0].set_target(x + 0.01)
        ctl.tasks[1].set_target(x, R)
        patched.set_target(x - 0.02)
        compare_cycles(ctl, ctl_fast, q, v, {"f": rng.normal(size=3)}, what="hooks")
    kinds = [[callable(p) for p in lv] for lv in ctl_fast.compiled_forms]
    assert kinds == [[False], [True], [True], [True], [False]], kinds


def test_worked_example_the_pointing_task():
    """docs/architecture.md's worked example: PointingTask's compiled form (PointingSpec) in
    the compiled cycle equals its compute() — towards a moving point, along a direction, and
    with the axis pointing exactly away (the degenerate branch) — and fills the task's own
    error and angle."""
    from opspace.robots import humanoid as hm
    from opspace.tasks import PointingTask

    ref, fast = pair(robots.humanoid24_path())
    gaze = PointingTask(hm.HEAD, "x", kp=40.0, name="gaze")
    posture = PostureTask([NominalPosture(ref, ref.neutral(), k=4.0)], kv=3.0)
    ctl = WholeBodyController(ref, [gaze, posture])
    ctl_fast = twin(ctl, fast)
    rng = np.random.default_rng(18)
    error = gaze.error
    for i, (q, v) in enumerate(humanoid_states(ref, rng, 6)):
        if i % 3 == 0:
            gaze.set_target(point=rng.normal([0.8, 0.0, 1.3], 0.2), velocity=rng.normal(size=3))
        elif i % 3 == 1:
            gaze.set_target(direction=rng.normal(size=3))
        else:
            gaze.set_target(direction=-ref.frame_pose(q, hm.HEAD)[1][:, 0])
        ctl.compute(q, v)
        angle_ref = gaze.angle
        compare_cycles(ctl, ctl_fast, q, v, rtol=1e-10, what=f"pointing {i}")
        close(gaze.angle, angle_ref, 1e-12, "angle")
        if i % 3 == 2:
            assert gaze.angle == pytest.approx(np.pi)
    assert gaze.error is error
    assert type(ctl_fast.compiled_forms[0][0]).__name__ == "PointingSpec"


def test_custom_force_command_of_a_controller_subclass():
    class Soft(WholeBodyController):
        @staticmethod
        def blend_force(task, F, Lambda, sensors):
            return 0.8 * F

    ref, fast = pair(robots.puma560_path())
    posture = PostureTask([JointLimitAvoidance(ref)], kv=5.0)
    ctl = Soft(ref, [PoseTask("ee"), posture])
    ctl_fast = twin(ctl, fast)
    q, v = random_state(ref, np.random.default_rng(11))
    x, R = ref.frame_pose(q, "ee")
    ctl.tasks[0].set_target(x + 0.02, R)
    compare_cycles(ctl, ctl_fast, q, v, what="custom force command")


def test_targets_gains_and_outputs_are_the_tasks_own_arrays():
    """set_target and gain changes reach the compiled cycle through the views (no rebuild of the
    plan), and the kernel fills the task's own error array in place."""
    ref, fast = pair(robots.puma560_path())
    pose = PoseTask("ee", kp_pos=50.0, kp_rot=40.0)
    ctl = WholeBodyController(ref, [pose, PostureTask([JointLimitAvoidance(ref)], kv=5.0)])
    ctl_fast = twin(ctl, fast)
    error = pose.error
    q, v = random_state(ref, np.random.default_rng(12))
    x, R = ref.frame_pose(q, "ee")
    for dx, kp in ((0.01, 50.0), (0.05, 80.0), (-0.03, 10.0)):
        pose.set_target(x + dx, R)
        pose.position.kp = kp
        pose.orientation.kv = 0.1 * kp
        compare_cycles(ctl, ctl_fast, q, v, what=f"kp={kp}")
        forms = ctl_fast.compiled_forms
    assert pose.error is error and pose.position.error.base is error
    assert ctl_fast.compiled_forms is forms
    close(error[:3], ref.frame_pose(q, "ee")[0] - (x - 0.03), 1e-12, "error = x − x_d")
    with pytest.raises(StateError):
        pose.position.x_d = [1.0, 2.0]
    with pytest.raises(ConfigError):
        pose.position.kp = -1.0


def test_the_strip_base_task_compiled_form():
    """The avoidance controller's joint-space base task (ConfigurationTask, the elastic strip's
    base coordinates) runs from its compiled form (ConfigurationSpec), not as a Python part: the
    same torques and error as its numpy compute at random states and targets; its error is
    ``q_base − q_d`` of the state, and gain changes reach the kernel through its own array."""
    import mujoco

    from opspace.recipes import avoidance_controller
    from opspace.strips.hull import protective_hull_from_mujoco
    from opspace.strips.kinematics import BatchKinematics

    ref, fast = pair(robots.stanford_platform_path())
    kin = BatchKinematics(ref, protective_hull_from_mujoco(
        mujoco.MjModel.from_xml_path(str(ref.mjcf_path))))
    q0 = ref.neutral()
    q0[3:] = Q_ARM
    ctl, base, avoid, _ = avoidance_controller(ref, kin, q0)
    ctl_fast = twin(ctl, fast)
    rng = np.random.default_rng(14)
    for kp in (100.0, 100.0, 30.0):
        q, v = random_state(ref, rng, spread=0.5)
        base.set_target(q[:3] + rng.normal(scale=0.1, size=3), rng.normal(size=3),
                        rng.normal(size=3))
        base.kp, base.kv = kp, 0.3 * kp
        compare_cycles(ctl, ctl_fast, q, v, what=f"base kp={kp}")
        close(base.error, q[:3] - base.q_d, 1e-12, "error = q − q_d")
    assert not callable(ctl_fast.compiled_forms[0][0])  # the base level: its spec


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
    ref, fast = pair(path)
    assert ref.nq == ref.nv + 2
    dc, dr = fast.create_data(), ref.create_data()
    fid = ref.frame_id("tip")
    q_nom = pin.randomConfiguration(ref.pin_model, -np.ones(ref.nq), np.ones(ref.nq))
    ctl = WholeBodyController(ref, [PositionTask("tip"), PostureTask(
        [NominalPosture(ref, q_nom, k=4.0), JointLimitAvoidance(ref)], kv=2.0)])
    ctl_fast = twin(ctl, fast)
    rng = np.random.default_rng(13)
    for _ in range(5):
        q = pin.randomConfiguration(ref.pin_model, -np.ones(ref.nq), np.ones(ref.nq))
        v = rng.normal(size=ref.nv)
        dr.update(q, v)
        dc.update(q, v)
        close_dynamics(dc, dr)
        close(dc.frame_Jdot_v(fid), dr.frame_Jdot_v(fid), what="Jdot_v")
        compare_os(operational_space(dc, q, v, "tip"), operational_space(dr, q, v, "tip"), "tip")
        ctl.tasks[0].set_target(ref.frame_pose(q, "tip")[0] + 0.1)
        compare_cycles(ctl, ctl_fast, q, v, what="floating")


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

    ref, fast = pair(robots.humanoid24_path())
    ctl, parts = make_controller(ref, hierarchy)
    ctl_fast = twin(ctl, fast)
    sca = parts["self_collision"]
    rng = np.random.default_rng(14)
    data = ref.create_data()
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
        ctl.compute(q, v)
        angles_ref = [t.angle for t in ctl.tasks if hasattr(t, "angle")]
        objs = (parts["left"].position, parts["left"].orientation, parts["right"])
        compare_cycles(ctl, ctl_fast, q, v, rtol=1e-10, objs=objs, what=hierarchy)
        close([t.angle for t in ctl.tasks if hasattr(t, "angle")], angles_ref, what="angles")
    assert active >= 6, "the states should exercise the self-collision potential"
    assert all(not callable(p) for lv in ctl_fast.compiled_forms for p in lv)
    assert ctl.tasks[-1].torque.shape == (ref.nv,)


def test_self_collision_gradient_with_overlapping_capsules():
    """The kernel's capsule distances and gradient (N·m) against SelfCollisionAvoidance's numpy
    code, with a large d0 (most pairs active, some overlapping)."""
    from opspace.behaviors import SelfCollisionAvoidance

    ref, fast = pair(robots.humanoid24_path())
    data = ref.create_data()
    sca = SelfCollisionAvoidance(ref, d0=0.3, k=400.0)
    ctl = WholeBodyController(ref, [PostureTask([sca], kv=0.0)])
    ctl_fast = twin(ctl, fast)
    rng = np.random.default_rng(15)
    overlap = 0
    for q, v in humanoid_states(ref, rng, 5):
        q = q + rng.uniform(-0.6, 0.6, ref.nq)
        overlap += int(np.sum(sca.distances(data.update(q)) < 0))
        grad_ref = sca.gradient(data.update(q, v))
        compare_cycles(ctl, ctl_fast, q, v, rtol=1e-10, what="self-collision")
        close(ctl_fast.tasks[0].error, grad_ref, rtol=1e-10, what="∇V self-collision")
    assert overlap > 0


class _Repel:
    """A behaviour without a compiled form (its own gradient), as a user writes one."""

    name = "repel"

    def __init__(self, nv):
        self.w = np.linspace(0.5, 1.5, nv)

    def gradient(self, data):
        return self.w * np.sin(data.q)


def test_plan_follows_changed_task_lists_and_unknown_parts():
    """Unknown behaviours and tasks inside a stack run their own code from the kernel; changing
    a controller's, a stack's or a posture's list rebuilds the plan."""
    from opspace.robots import humanoid as hm
    from opspace.tasks import PointingTask, TaskStack

    ref, fast = pair(robots.humanoid24_path())
    left, right = PoseTask(hm.LEFT_HAND), _ScaledPose(hm.RIGHT_HAND)
    stack = TaskStack([left, right], name="hands")
    gaze = PointingTask(hm.HEAD, "x", kp=50.0, name="gaze")
    gaze.set_target(point=(1.0, 0.2, 1.4))
    posture = PostureTask([NominalPosture(ref, ref.neutral(), k=9.0), _Repel(ref.nv)], kv=4.0)
    ctl = WholeBodyController(ref, [stack, gaze, posture])
    ctl_fast = twin(ctl, fast)
    rng = np.random.default_rng(16)
    plans = []
    changes = [lambda: posture.behaviors.append(JointLimitAvoidance(ref)),
               lambda: stack.tasks.pop(),
               lambda: [setattr(c, "tasks", [stack, posture]) for c in (ctl, ctl_fast)],
               lambda: None]
    for change, (q, v) in zip(changes, humanoid_states(ref, rng, 4), strict=True):
        for t, f in ((left, hm.LEFT_HAND), (right, hm.RIGHT_HAND)):
            x, R = ref.frame_pose(q, f)
            t.set_target(x + 0.02, R)
        stack.dim = sum(t.dim for t in stack.tasks)
        compare_cycles(ctl, ctl_fast, q, v, rtol=1e-10, what="changed lists")
        close(stack.error, np.concatenate([t.error for t in stack.tasks]), what="stack error")
        plans.append(ctl_fast.compiled_forms)
        change()
    assert len({id(p) for p in plans[:3]}) == 3 and plans[3] is not plans[2]
    with pytest.raises(ConfigError, match="frame origin"):  # the reference's error, typed
        gaze.set_target(point=ref.frame_pose(q, hm.HEAD)[0])
        ctl_fast.tasks = [gaze]
        ctl_fast.compute(q, v)


def test_capsule_distances():
    """SelfCollisionAvoidance.distances in the kernel against its numpy closest points."""
    from opspace.behaviors import SelfCollisionAvoidance

    ref, fast = pair(robots.humanoid24_path())
    dc, dr = fast.create_data(), ref.create_data()
    sca = SelfCollisionAvoidance(ref)
    rng = np.random.default_rng(17)
    for q, v in humanoid_states(ref, rng, 4):
        q = q + rng.uniform(-0.6, 0.6, ref.nq)
        close(sca.distances(dc.update(q, v)), sca.distances(dr.update(q, v)), rtol=1e-12,
              what="capsule distances")
