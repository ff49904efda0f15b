"""The task interface: what a priority level of the whole-body controller needs from a task."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from opspace._validate import held_entry
from opspace.errors import ConfigError
from opspace.model import RobotData


class Task(ABC):
    """A task of dimension ``dim``: its Jacobian, ``J̇ q̇`` and its desired acceleration ``F*``.

    ``compute(data)`` is called once per servo cycle with an updated :class:`RobotData` and returns
    ``(J, Jdot_v, F_star)`` with shapes ``(dim, nv)``, ``(dim,)``, ``(dim,)``; ``F*`` is the desired
    task acceleration of the decoupled system ``ẍ = F*`` (m/s², rad/s²). After ``compute`` the task
    exposes ``error`` (its position-level error, for logging).

    A task with a compiled form also defines ``compiled(data)``: the kernel's typed description of
    itself (``opspace.backend.spec``), holding views of the task's own arrays, which the kernel
    then evaluates instead of calling ``compute`` (see ``docs/architecture.md``). Without one (the
    default, None) the compiled cycle calls ``compute``.
    """

    dim: int
    name: str = "task"

    @abstractmethod
    def compute(self, data: RobotData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ...

    def compiled(self, data: RobotData):  # noqa: ARG002 - the default: no compiled form
        """The kernel's description of this task, or None (``compute`` runs)."""
        return None

    def hold(self, data: RobotData) -> None:  # noqa: ARG002, B027 - a hook, no-op by default
        """Called by the controller before the task's first cycle, with ``data`` updated: a task
        whose target was never set takes the current value as its target (it holds still rather
        than aiming at a default such as the world origin)."""

    def sensed_force(self, sensors) -> np.ndarray | None:  # noqa: ARG002 - hook for force tasks
        """Force-controlled tasks override this; motion tasks return None."""
        return None


def compiled_form(obj, data: RobotData, own: str = "compute"):
    """``obj.compiled(data)``, or None when ``obj`` has no compiled form — or when its ``own``
    method (``compute`` for a task, ``gradient`` for a behaviour) was redefined below the class
    that defines ``compiled``, or on the object itself: then its own code is what it means, and it
    runs inside the compiled cycle."""
    compiled = getattr(obj, "compiled", None)
    if compiled is None or own in vars(obj):
        return None
    mro = type(obj).__mro__
    defines_compiled = next((c for c in mro if "compiled" in vars(c)), None)
    defines_own = next((c for c in mro if own in vars(c)), None)
    if defines_own is not None and defines_own is not defines_compiled and \
            issubclass(defines_own, defines_compiled):
        return None
    return compiled(data)


def gains(kp: float, kv: float | None, name: str) -> tuple[float, float]:
    """Validate PD gains (kp in 1/s², kv in 1/s); kv defaults to critical damping 2√kp."""
    kp = float(kp)
    kv = 2.0 * np.sqrt(max(kp, 0.0)) if kv is None else float(kv)
    if not (np.isfinite(kp) and kp >= 0 and np.isfinite(kv) and kv >= 0):
        raise ConfigError(f"{name}: gains must be finite and non-negative, got kp={kp}, kv={kv}")
    return kp, kv


def gain(i: int, doc: str) -> property:
    """A PD gain kept in the task's ``gains`` array at index ``i`` (the compiled form views that
    array): reads as a float; set it with a finite value ≥ 0 (ConfigError otherwise)."""
    return held_entry("gains", i, doc)
