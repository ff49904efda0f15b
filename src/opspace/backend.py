"""The compiled backend: the one module that knows the kernels ``opspace._kernel`` and ``opspace._strips``.

Two backends compute the same quantities:

- ``"reference"`` — the readable numpy code (:mod:`opspace.model`, :mod:`opspace.dynamics`,
  :mod:`opspace.control`, the tasks' ``compute`` and the behaviours' ``gradient``): the definition,
  and the tests' oracle;
- ``"compiled"`` — ``kernel/kernel.cpp`` (the controller cycle, with ``operational_space``) and
  ``kernel/strips.cpp`` (the elastic-strip update), built by ``make setup``.

The choice is made per model: ``RobotModel.from_mjcf(path, backend="compiled" | "reference")``
(likewise ``from_urdf``); every :class:`~opspace.model.RobotData` of that model then uses it.
``backend=None`` takes :func:`default`: compiled where built, unless the environment variable
``OPSPACE_KERNEL=0`` selects the reference (CI runs the suite again that way), or inside
``with use("reference"):``.

Tasks and behaviours that have a compiled form hand the kernel a typed description of themselves
(their ``compiled(model)`` method returns one of the spec types below, holding views of the
object's own arrays); see ``docs/architecture.md``. This module imports no task, behaviour or
controller module.

Pinocchio objects cannot be handed from eigenpy to nanobind, so the kernel builds its own
``pinocchio::Model`` from the robot's file (MJCF or URDF) with the same parser of the same
library (``libpinocchio`` of the ``pin`` wheel, imported first below) and takes the armature
from the Python model. :func:`compile_model` checks that both models agree (frames, A, b + g at a
test state) before use.
"""

from __future__ import annotations

import contextlib
import os
import warnings
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from opspace._validate import finite_vector
from opspace.errors import BackendError

try:  # load the pin wheel's libpinocchio first: the kernel links (and must use) the same files
    import pinocchio as _pin

    from opspace import _kernel
except ImportError:  # not built (e.g. a plain source checkout): the numpy reference is used
    _kernel = None
else:
    if _kernel.PINOCCHIO_VERSION != _pin.__version__:  # built against another libpinocchio
        warnings.warn(f"opspace._kernel was built for Pinocchio {_kernel.PINOCCHIO_VERSION}, "
                      f"not {_pin.__version__}: using the numpy reference", RuntimeWarning,
                      stacklevel=2)
        _kernel = None

try:
    from opspace import _strips
except ImportError:
    _strips = None

__all__ = ["BACKENDS", "available", "default", "resolve", "use", "compile_model", "spec",
           "reflex_spec", "observer_spec", "strips_kernel"]

BACKENDS = ("compiled", "reference")
HOW_TO_BUILD = ("build it with `make setup` (or `pip install -e .` with a C++17 compiler and "
                "CMake; the kernel links the `pin` wheel's libpinocchio)")

_env_off = os.environ.get("OPSPACE_KERNEL", "1").strip().lower() in ("0", "false", "no", "off")
_preferred: str | None = None  # set by use()

#: The kernel's seam types, or None when it is not built: the compiled forms of tasks
#: (``TaskSpec`` and its kinds ``FrameTaskSpec``, ``PointingSpec``, ``ConfigurationSpec``,
#: ``HybridSpec`` with its ``WristSensorSpec``, ``ObjectSpec``) and of behaviours
#: (``BehaviourSpec``: ``NominalSpec``, ``LimitsSpec``, ``CoordinationSpec``,
#: ``SelfCollisionSpec``, ``UprightSpec``, ``GazeSpec``), ``PostureSpec``, the controller's
#: ``TaskLevel`` and ``Plan``, the reflexes' ``ReflexSpec`` (:func:`reflex_spec`) and the
#: disturbance observer's ``ObserverSpec`` (:func:`observer_spec`).
#: A task's ``compiled(data)`` builds its spec from these.
spec = None if _kernel is None else SimpleNamespace(
    **{name: getattr(_kernel, name) for name in dir(_kernel) if name.endswith("Spec")},
    TaskLevel=_kernel.TaskLevel, Plan=_kernel.Plan)


def available() -> bool:
    """True when the compiled kernel was built and imports."""
    return _kernel is not None


def default() -> str:
    """The backend of a model built with ``backend=None``: ``"compiled"`` where built, unless
    ``OPSPACE_KERNEL=0`` or inside ``with use("reference"):``."""
    if _preferred is not None:
        return _preferred
    return "compiled" if _kernel is not None and not _env_off else "reference"


def resolve(backend: str | None) -> str:
    """``backend`` checked (``"compiled"`` or ``"reference"``; None → :func:`default`).

    Raises BackendError for another name, or for ``"compiled"`` when the kernel is not built."""
    if backend is None:
        return default()
    if backend not in BACKENDS:
        raise BackendError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "compiled" and _kernel is None:
        raise BackendError(f"the compiled backend (opspace._kernel) is not built: {HOW_TO_BUILD}")
    return backend


@contextlib.contextmanager
def use(backend: str):
    """``with use("reference"): model = robots.puma560()``: models built inside (with
    ``backend=None``) use ``backend``. For code that builds models through factories."""
    global _preferred
    old, _preferred = _preferred, resolve(backend)
    try:
        yield
    finally:
        _preferred = old


# ---------------------------------------------------------------------------------- model / data
def compile_model(pin_model, *, mjcf: Path | None = None, urdf: Path | None = None,
                  floating_base: bool = False):
    """The kernel's constant model (``_kernel.Model``) of the robot described by ``mjcf`` or
    ``urdf``, checked against Pinocchio's Python model ``pin_model``.

    The two must have the same frame names (hence frame ids) and give the same A and b + g at a
    test state. Raises BackendError otherwise (or when there is no file to build from)."""
    if _kernel is None:
        raise BackendError(f"the compiled backend (opspace._kernel) is not built: {HOW_TO_BUILD}")
    armature = np.asarray(pin_model.armature, dtype=float)
    if mjcf is not None:
        km = _kernel.Model.from_mjcf(str(mjcf), armature)
    elif urdf is not None:
        km = _kernel.Model.from_urdf(str(urdf), bool(floating_base), armature)
    else:
        raise BackendError("the compiled backend builds its model from an MJCF or URDF file; "
                           "this model has none (use backend='reference')")
    source = mjcf if mjcf is not None else urdf
    if km.nq != pin_model.nq or km.nv != pin_model.nv or \
            km.frame_names() != [f.name for f in pin_model.frames]:
        raise BackendError(f"{source}: the kernel's model has other coordinates or frames than "
                           "Pinocchio's Python model")
    if not _agrees(km, pin_model):
        raise BackendError(f"{source}: the kernel's A or b + g differ from Pinocchio's Python "
                           "model at a test state")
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


# ---------------------------------------------------------------------------------- reflexes
def reflex_spec(model, tau_step, v_max, lo, hi, state, err_max):
    """The kernel's form of a :class:`~opspace.safety.Reflexes` of ``model`` (a
    ``_kernel.ReflexSpec`` viewing its arrays: torque steps Γ̇_max dt and velocity limits, (nv,)
    or None; the band ``lo``, ``hi`` and ``state``, written; the tracking-error limit (m) or
    None), or None when ``model``'s backend is the reference (or the kernel, built from an
    older kernel.cpp, has no ReflexSpec: ``make setup`` rebuilds it)."""
    kind = getattr(_kernel, "ReflexSpec", None)
    if model.backend != "compiled" or kind is None:
        return None
    return kind(model.nq, model.nv, tau_step, v_max, lo, hi, state, err_max)


# ---------------------------------------------------------------------------------- observer
def observer_spec(model, w_dt, dt, limit, d, A, nle, J, tau, v, held):
    """The kernel's form of a :class:`~opspace.cooperation.observer.DisturbanceObserver` of
    ``model`` (a ``_kernel.ObserverSpec`` viewing its arrays: ``limit`` (nv,); written: the
    estimate ``d`` and the last period's ``A`` (nv × nv), ``nle``, ``J`` (6 × nv), ``tau``,
    ``v`` and ``held`` (1,)), or None when ``model``'s backend is the reference (or the kernel,
    built from an older kernel.cpp, has no ObserverSpec: ``make setup`` rebuilds it)."""
    kind = getattr(_kernel, "ObserverSpec", None)
    if model.backend != "compiled" or kind is None:
        return None
    return kind(model.nv, w_dt, dt, limit, d, A, nle, J, tau, v, held)


# ---------------------------------------------------------------------------------- strips
def strips_kernel(backend: str | None = None):
    """The compiled strip update module (``opspace._strips``) for a model of backend ``backend``
    (a model's ``backend``; None: :func:`default`) when that is ``"compiled"`` and the module is
    built, else None (the numpy reference)."""
    return _strips if (default() if backend is None else backend) == "compiled" else None
