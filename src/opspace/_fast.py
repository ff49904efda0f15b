"""The compiled kernel ``opspace._kernel`` (``kernel/kernel.cpp``) behind the numpy reference's API.

The kernel is a C++ transcription of :meth:`opspace.model.RobotData.update` and its accessors,
:func:`opspace.dynamics.task_space` / :func:`~opspace.dynamics.inverse_inertia_robust` and
:meth:`opspace.control.WholeBodyController.compute` — one kernel call per cycle on a ``Plan`` of the
hierarchy, with the ``(J, J̇ q̇, F*)`` of the standard tasks (frame, pointing, stacked) and the
gradients of the posture behaviours (see :func:`build_plan`). Same formulas; it only removes the
cost of many small numpy calls. The numpy code stays the reference (``tests/test_kernel.py``
compares the two).

Pinocchio objects cannot be handed from eigenpy to nanobind, so the kernel builds its own
``pinocchio::Model`` from the robot's MJCF file, with the same parser of the same library
(``libpinocchio`` of the ``pin`` wheel, imported first below), and takes the armature from the
Python model. :func:`kernel_model` checks that both models agree (frames, A, b + g) before use.

Off switch: ``OPSPACE_KERNEL=0`` in the environment, :func:`set_enabled` or ``with disabled():``
(models built while disabled use the numpy reference only).
"""

from __future__ import annotations

import contextlib
import os
from typing import TYPE_CHECKING

import numpy as np

from opspace._validate import finite_vector

try:  # load the pin wheel's libpinocchio first: the kernel links (and must use) the same files
    import pinocchio as _pin

    from opspace import _kernel
except ImportError:  # not built (e.g. a plain source checkout): the numpy reference is used
    _kernel = None
else:
    if _kernel.PINOCCHIO_VERSION != _pin.__version__:  # built against another libpinocchio
        import warnings

        warnings.warn(f"opspace._kernel was built for Pinocchio {_kernel.PINOCCHIO_VERSION}, "
                      f"not {_pin.__version__}: using the numpy reference", RuntimeWarning,
                      stacklevel=2)
        _kernel = None

if TYPE_CHECKING:
    from opspace.model import RobotModel

_enabled = os.environ.get("OPSPACE_KERNEL", "1").strip().lower() not in ("0", "false", "no", "off")


def available() -> bool:
    """True when the compiled kernel was built and imports."""
    return _kernel is not None


def enabled() -> bool:
    """True when the kernel is available and switched on (``OPSPACE_KERNEL`` unset or ≠ 0)."""
    return _kernel is not None and _enabled


def set_enabled(on: bool) -> None:
    """Switch the kernel on or off for the models (and their data) created from now on."""
    global _enabled
    _enabled = bool(on)


@contextlib.contextmanager
def disabled():
    """``with disabled(): model = RobotModel.from_mjcf(...)`` gives a numpy-reference model."""
    global _enabled
    old, _enabled = _enabled, False
    try:
        yield
    finally:
        _enabled = old


# ---------------------------------------------------------------------------------- model / data
def kernel_model(model: RobotModel, *, check: bool = True):
    """The kernel's constant model (``_kernel.Model``) for ``model``, or None if not usable.

    None when the kernel is disabled/not built or ``model`` was not loaded from an MJCF file.
    With ``check`` the kernel's model must have the same frame names (hence frame ids) and give
    the same A and b + g as Pinocchio's Python model at a test state; otherwise None (the numpy
    reference is then used, never a wrong model).
    """
    if not enabled() or getattr(model, "mjcf_path", None) is None:
        return None
    pm = model.pin_model
    km = _kernel.Model(str(model.mjcf_path), np.asarray(pm.armature, dtype=float))
    if km.nq != pm.nq or km.nv != pm.nv or km.frame_names() != [f.name for f in pm.frames]:
        return None
    if check and not _agrees(km, pm):
        return None
    return km


def _agrees(km, pm) -> bool:
    rng = np.random.default_rng(12345)
    q = _pin.randomConfiguration(pm, -np.ones(pm.nq), np.ones(pm.nq)) if pm.nq else np.zeros(0)
    v = rng.uniform(-1.0, 1.0, pm.nv)
    pd = pm.createData()
    M = _pin.crba(pm, pd, q)
    M = np.triu(M) + np.triu(M, 1).T
    nle = _pin.nonLinearEffects(pm, pd, q, v)
    k = _kernel.Kernel(km)
    k.update(q, v)
    scale = 1.0 + np.abs(M).max()
    return bool(np.allclose(k.M, M, rtol=1e-9, atol=1e-9 * scale)
                and np.allclose(k.nle, nle, rtol=1e-9, atol=1e-9 * (1.0 + np.abs(nle).max())))


def new_kernel(km):
    """A per-state kernel (``_kernel.Kernel``: pinocchio Data + work buffers) for ``km``."""
    return _kernel.Kernel(km)


def update(k, q, v, nq: int, nv: int):
    """``k.update(q, v)``; returns the (q, v) to store. Bad input raises the reference's StateError."""
    try:
        k.update(q, v)
        return q, v
    except (TypeError, ValueError):  # not float64 arrays, wrong shape or non-finite: be exact
        q = finite_vector(q, nq, "q")
        v = finite_vector(v, nv, "v")
        k.update(q, v)
        return q, v


_ALL_ROWS = [0, 1, 2, 3, 4, 5]


def rows_list(rows) -> list[int]:
    """Row selection of a 6-D frame task (None, a slice, indices or a mask) as a list of indices."""
    if rows is None:
        return _ALL_ROWS
    if isinstance(rows, slice):
        return list(range(6)[rows])
    return [int(r) for r in np.arange(6)[rows]]


# ---------------------------------------------------------------------------------- dynamics
def operational_space(k, fid: int, rows, rcond: float):
    """:class:`opspace.dynamics.OperationalSpace` of frame ``fid`` at the kernel's state."""
    from opspace.dynamics import OperationalSpace

    J, Lam, Li, Jbar, N, mu, p, rank, dropped = k.operational_space(fid, rows_list(rows), rcond)
    return OperationalSpace(J=J, Lambda=Lam, Lambda_inv=Li, Jbar=Jbar, N=N, mu=mu, p=p,
                            rank=rank, dropped=dropped)


def task_space(k, J, Jdot_v, rcond: float):
    """:func:`opspace.dynamics.task_space` for an arbitrary ``(J, J̇ q̇)`` at the kernel's state."""
    from opspace.dynamics import OperationalSpace

    J, Lam, Li, Jbar, N, mu, p, rank, dropped = k.task_space(J, Jdot_v, rcond)
    return OperationalSpace(J=J, Lambda=Lam, Lambda_inv=Li, Jbar=Jbar, N=N, mu=mu, p=p,
                            rank=rank, dropped=dropped)


# ---------------------------------------------------------------------------------- control
# The controller's hierarchy as a kernel Plan (``_kernel.Plan``): every level's tasks and posture
# behaviours, described once; the kernel reads their targets and gains from the Python objects
# each cycle (``Kernel.cycle``) and sets the same attributes their ``compute`` would (``error``,
# ``torque``, ``angle``). Known (exact) types are evaluated in the kernel: PositionTask,
# OrientationTask, PoseTask, PointingTask, TaskStack of those, PostureTask with NominalPosture,
# JointLimitAvoidance, BaseArmCoordination, SelfCollisionAvoidance, UprightTorso, Gaze; any other
# task or behaviour runs its own ``compute(data)`` / ``gradient(data)``, called from the kernel.
# The first evaluation of every known task is checked against its own ``compute`` (``_checked``),
# so a task whose code changed falls back to that code instead of diverging.
_CHECK_ATTRS = ("error", "torque", "angle")
_KINDS: dict | None = None
_LevelInfo = None
_BASE_FORCE_COMMAND = None


def _kinds() -> dict:
    global _KINDS, _LevelInfo, _BASE_FORCE_COMMAND
    if _KINDS is None:
        from opspace.behaviors.humanoid import Gaze, SelfCollisionAvoidance, UprightTorso
        from opspace.behaviors.posture import (
            BaseArmCoordination,
            JointLimitAvoidance,
            NominalPosture,
        )
        from opspace.control import LevelInfo as _LevelInfo
        from opspace.control import WholeBodyController
        from opspace.tasks import (
            OrientationTask,
            PointingTask,
            PoseTask,
            PositionTask,
            PostureTask,
            TaskStack,
        )

        _BASE_FORCE_COMMAND = WholeBodyController._force_command
        _KINDS = {PositionTask: "position", OrientationTask: "orientation", PoseTask: "pose",
                  PointingTask: "pointing", TaskStack: "stack", PostureTask: "posture",
                  NominalPosture: "nominal", JointLimitAvoidance: "limits",
                  BaseArmCoordination: "coordination", SelfCollisionAvoidance: "self_collision",
                  UprightTorso: "upright", Gaze: "gaze"}
    return _KINDS


def _frame_id(data, task) -> int:
    if task._fid is None:
        task._fid = data.model.frame_id(task.frame)
    return task._fid


def _part(task, data, kind) -> tuple:
    """The kernel's description of one task (not a stack, not a posture)."""
    if kind == "position":
        return ("frame", task, task, None, _frame_id(data, task), 0)
    if kind == "orientation":
        return ("frame", task, None, task, _frame_id(data, task), 1)
    if kind == "pose":
        pos, ori = task.position, task.orientation
        if pos._fid is None:
            pos._fid = ori._fid = data.model.frame_id(pos.frame)
        return ("frame", task, pos, ori, pos._fid, 2)
    if kind == "pointing":
        return ("pointing", task, _frame_id(data, task), task.axis)
    return ("python", task, lambda t=task: t.compute(data))


def _behaviour(b, kinds: dict, data) -> tuple:
    kind = kinds.get(type(b))
    if kind == "nominal":
        return ("nominal", b)
    if kind == "limits":
        return ("limits", b, b.iq, b.iv)
    if kind == "coordination" and kinds.get(type(b.arm)) == "nominal":
        return ("coordination", b, b.arm, b.base_frame, b.effector_frame)
    if kind == "self_collision":
        return ("self_collision", b, b.frames, b.a_local, b.b_local, b.i, b.j, b.radius_sum,
                b._bound_sum)
    if kind in ("upright", "gaze"):
        return (kind, b, b.frame, b.axis)
    return ("python", b, lambda b=b: b.gradient(data))


def capsule_distances(k, behaviour) -> np.ndarray:
    """:meth:`SelfCollisionAvoidance.distances` at the kernel's state (m, every pair)."""
    return k.capsule_distances(_behaviour(behaviour, _kinds(), None))


def _close(a, b) -> bool:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and bool(
        np.allclose(a, b, rtol=1e-9, atol=1e-9 * (1.0 + np.abs(b).max(initial=0.0))))


def _checked(k, level: tuple, task, data) -> bool:
    """Compare the kernel's evaluation of ``level`` (one task) with ``task.compute(data)`` once;
    remember the verdict on the task (``_opspace_kernel_ok``)."""
    from opspace.errors import ConfigError

    try:
        plan = _kernel.Plan([level], [], False, ConfigError)
        fast = k.evaluate(plan, 0)
        attrs = {a: np.copy(getattr(task, a)) for a in _CHECK_ATTRS if hasattr(task, a)}
    except Exception:  # e.g. the task's attributes were renamed
        fast, attrs = None, {}
    ref = task.compute(data)  # also leaves the reference's attributes on the task
    ok = fast is not None and len(fast) == len(ref) and \
        all(_close(x, y) for x, y in zip(fast, ref, strict=True)) and \
        all(_close(v, getattr(task, a)) for a, v in attrs.items())
    if not ok:
        import warnings

        warnings.warn(f"opspace kernel: task {task.name!r} ({type(task).__name__}) differs from "
                      "its compute(); using compute() for it", RuntimeWarning, stacklevel=4)
    task._opspace_kernel_ok = ok
    return ok


def _known(k, task, data, kinds) -> tuple | None:
    """The kernel's level description of ``task`` if the kernel evaluates it (checked once)."""
    kind = kinds.get(type(task))
    if kind is None:
        return None
    if kind == "posture":
        level = ("posture", task, None, [_behaviour(b, kinds, data) for b in task.behaviors],
                 False)
    elif kind == "stack":
        parts = []
        for t in task.tasks:
            lv = _known(k, t, data, kinds)
            if lv is None or lv[0] != "tasks" or lv[4]:
                parts.append(_part(t, data, None))
            else:
                parts.extend(lv[3])
        task._opspace_kernel_ok = all(getattr(t, "_opspace_kernel_ok", False) for t in task.tasks)
        return ("tasks", task, None, parts, True)
    else:
        level = ("tasks", task, None, [_part(task, data, kind)], False)
    ok = getattr(task, "_opspace_kernel_ok", None)
    if ok is None:
        ok = _checked(k, level, task, data)
    return level if ok else None


def build_plan(ctl, k, data):
    """The kernel Plan of ``ctl``'s hierarchy (evaluated with ``data`` for the tasks that run
    their own code): ``(plan, data)``."""
    from opspace.errors import ConfigError

    kinds = _kinds()
    custom = type(ctl)._force_command is not _BASE_FORCE_COMMAND
    levels, watch = [], [(ctl, "tasks", list(ctl.tasks))]
    for task in ctl.tasks:
        kind = kinds.get(type(task))
        if kind == "stack":
            watch.append((task, "tasks", list(task.tasks)))
        elif kind == "posture":
            watch.append((task, "behaviors", list(task.behaviors)))
        level = _known(k, task, data, kinds) or \
            ("tasks", task, None, [_part(task, data, None)], False)
        if custom:
            hook = lambda F, L, s, t=task: ctl._force_command(t, F, L, s)  # noqa: E731
        else:
            hook = getattr(task, "blend_force", None)
        levels.append((level[0], level[1], hook, level[3], level[4]))
    last_posture = bool(ctl.tasks) and kinds.get(type(ctl.tasks[-1])) == "posture"
    return _kernel.Plan(levels, watch, last_posture, ConfigError), data


def controller_compute(ctl, k, data, sensors=None) -> np.ndarray:
    """The rest of :meth:`WholeBodyController.compute` once ``data`` (and ``k``) are updated: one
    kernel call (``Kernel.cycle``) on the controller's Plan, built on the first cycle and again
    whenever its task lists change.

    Sets ``ctl.levels``, ``ctl.tau_unclipped`` and ``ctl.saturated`` as the reference does and
    returns the torques clipped to ``ctl.tau_limit``.
    """
    cache = ctl._kernel_plan
    projected = ctl.posture_mode == "projected"
    out = None
    if cache is not None and cache[1] is data:
        out = k.cycle(cache[0], sensors, ctl.rcond, ctl.tau_limit, projected)
    if out is None:  # no plan yet, another data, or the task lists changed
        ctl._kernel_plan = cache = build_plan(ctl, k, data)
        ctl._kernel_levels = None
        out = k.cycle(cache[0], sensors, ctl.rcond, ctl.tau_limit, projected)
    tau, Gamma, ranks, dims, saturated = out
    if ctl._kernel_levels != (ranks, dims):  # LevelInfo objects only when they change
        ctl._kernel_levels = (ranks, dims)
        ctl.levels = [_LevelInfo(t.name, r, m) for t, r, m in zip(ctl.tasks, ranks, dims,
                                                                   strict=True)]
    ctl.tau_unclipped = Gamma
    ctl.saturated = saturated
    return tau
