"""The posture task: joint-space behaviours turned into the lowest-priority task."""

from __future__ import annotations

from functools import partial

import numpy as np

from opspace import backend
from opspace.behaviors.base import Behavior
from opspace.errors import ConfigError
from opspace.model import RobotData
from opspace.tasks.base import Task, compiled_form


class PostureTask(Task):
    """The posture as the last task, on all nv coordinates (``J = I``, ``J̇ q̇ = 0``).

    ``Γ_posture = −Σ_b ∇V_b(q) − D q̇`` (N·m), ``D = k_v diag A(q)`` (k_v in 1/s), and the task's
    desired acceleration ``F*_posture = A⁻¹ Γ_posture``. Controlled in its own operational space
    through the null space (``J_{p|prec} = N_prec``), or in the controller's ``"projected"`` mode
    applied as ``Nᵀ (Γ_posture + b + g)``. Either way the posture comes to rest where
    ``Nᵀ ∇V = 0``: the minimum of ``V`` among the configurations that keep the tasks above.

    After ``compute``: ``error`` = ``∇V`` (nv,) and ``torque`` = ``Γ_posture`` (nv,).
    ``behaviors`` is a list the task keeps (change it in place; assigning replaces its contents).
    """

    name = "posture"

    def __init__(self, behaviors: list[Behavior], kv: float | np.ndarray = 10.0):
        if not behaviors:
            raise ConfigError("PostureTask needs at least one behaviour")
        self._behaviors = list(behaviors)
        self._kv = np.array(kv, dtype=float)
        self.kv = kv
        self.dim = 0
        self.error = np.zeros(0)
        self.torque = np.zeros(0)

    @property
    def behaviors(self) -> list[Behavior]:
        return self._behaviors

    @behaviors.setter
    def behaviors(self, behaviors) -> None:
        self._behaviors[:] = list(behaviors)

    @property
    def kv(self) -> np.ndarray:
        """Damping bandwidth (1/s): a scalar or one per coordinate (its shape stays)."""
        return self._kv

    @kv.setter
    def kv(self, kv) -> None:
        kv = np.asarray(kv, dtype=float)
        if not np.all(np.isfinite(kv)) or np.any(kv < 0):
            raise ConfigError(f"posture damping must be finite and ≥ 0, got {kv}")
        if kv.shape != self._kv.shape:
            raise ConfigError(f"posture damping keeps its shape {self._kv.shape}, got {kv.shape}")
        self._kv[...] = kv

    def potential(self, data: RobotData) -> float:
        """Total posture potential ``Σ V_b`` (rad²/s²)."""
        return sum(b.potential(data) for b in self.behaviors)

    def _size(self, nv: int) -> None:
        if self.dim != nv:
            self.dim = nv
            self._J = np.eye(nv)
            self._zero = np.zeros(nv)
            self.error = np.zeros(nv)
            self.torque = np.zeros(nv)

    def compute(self, data: RobotData):
        self._size(data.model.nv)
        grad = self.behaviors[0].gradient(data)
        for b in self.behaviors[1:]:
            grad = grad + b.gradient(data)
        self.error[:] = grad
        self.torque[:] = -grad - self.kv * np.diagonal(data.M) * data.v
        return self._J, self._zero, data.Minv @ self.torque

    def compiled(self, data: RobotData):
        """The posture's behaviours, each by its compiled form or its own ``gradient``."""
        self._size(data.model.nv)
        behaviours = [compiled_form(b, data, "gradient") or partial(b.gradient, data)
                      for b in self.behaviors]
        return backend.spec.PostureSpec(self.name, self._kv, self.error, self.torque, behaviours)
