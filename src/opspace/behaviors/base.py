"""The behaviour interface."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from opspace.model import RobotData, RobotModel


class Behavior(ABC):
    """A posture potential ``V(q)`` (J) with its gradient ``∇V`` (nv,) in N·m or N.

    A behaviour with a compiled form also defines ``compiled(data)``: the kernel's typed
    description of itself (``opspace.backend.spec``) holding views of its own arrays; without one
    (the default, None) the compiled cycle calls ``gradient`` (see ``docs/architecture.md``).
    """

    name: str = "behavior"

    def compiled(self, data: RobotData):  # noqa: ARG002 - the default: no compiled form
        """The kernel's description of this behaviour, or None (``gradient`` runs)."""
        return None

    @abstractmethod
    def potential(self, data: RobotData) -> float:
        """``V(q)`` at ``data.q`` (J)."""

    @abstractmethod
    def gradient(self, data: RobotData) -> np.ndarray:
        """``∂V/∂q`` (nv,) at ``data.q`` (N·m/rad, N/m × m = N)."""


def joint_inertia(model: RobotModel, q=None) -> np.ndarray:
    """``diag A(q)`` (nv,): each coordinate's own inertia (kg·m², kg), at ``q`` (default neutral)."""
    return np.diag(model.mass_matrix(model.neutral() if q is None else q)).copy()
