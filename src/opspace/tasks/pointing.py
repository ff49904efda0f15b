"""Pointing task: turn an axis of a frame towards a point (gaze) or a direction (upright torso)."""

from __future__ import annotations

import math

import numpy as np

from opspace._validate import finite_vector
from opspace.errors import ConfigError
from opspace.model import RobotData
from opspace.tasks.base import Task, gains

AXES = {"x": 0, "y": 1, "z": 2}
_TINY = 1e-12


def axis_index(axis: str, name: str) -> int:
    """Index (0, 1, 2) of a frame axis named ``'x'``, ``'y'`` or ``'z'``; ConfigError otherwise."""
    if axis not in AXES:
        raise ConfigError(f"{name}: axis must be 'x', 'y' or 'z', got {axis!r}")
    return AXES[axis]


def cross(a, b) -> np.ndarray:
    """``a × b`` of two 3-vectors (``np.cross`` costs ~40 µs per call on small arrays)."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


class PointingTask(Task):
    """Turn the ``axis`` of ``frame`` towards a target point or direction (2-D, rad).

    Task coordinates: the frame's rotation about its two axes perpendicular to ``axis``
    (``Y = R [e_a, e_b]``), so ``J = Yᵀ J_ω`` (2 × nv) and ``J̇ q̇ = Yᵀ (J̇ q̇)_ω``
    (``Ẏᵀ ω = 0``). With ``u = R e_axis``, the target line ``d̂`` (unit: to the point from the
    frame origin, or the given direction) and ``φ`` the rotation vector that takes ``u`` to ``d̂``
    (``|φ| = ∠(u, d̂)``, ``φ ⊥ u``): error ``e = −Yᵀ φ`` (rad) and
    ``F* = −k_p e − k_v Yᵀ (ω − ω_d)`` (rad/s²) with ``ω_d = d̂ × (ṗ_t − ṗ) / ρ`` the angular
    velocity of the line of sight (zero for a fixed direction).

    ``set_target(point=…, velocity=…)`` (m, m/s) or ``set_target(direction=…)`` (world).
    After ``compute``: ``error`` (2,) and ``angle`` = ∠(u, d̂) (rad).
    """

    dim = 2

    def __init__(self, frame: str, axis: str = "x", kp: float = 100.0, kv: float | None = None,
                 name: str = "pointing"):
        self.frame, self.name = frame, name
        ax = axis_index(axis, name)
        self.axis = ax
        self.perp = [i for i in range(3) if i != ax]
        self.kp, self.kv = gains(kp, kv, name)
        self.point: np.ndarray | None = None
        self.velocity = np.zeros(3)
        self.direction = np.array([1.0, 0.0, 0.0])
        self.error = np.zeros(2)
        self.angle = 0.0
        self._fid: int | None = None

    def set_target(self, point=None, velocity=None, direction=None) -> None:
        if (point is None) == (direction is None):
            raise ConfigError(f"{self.name}: give exactly one of point= or direction=")
        if point is not None:
            self.point = finite_vector(point, 3, f"{self.name}.point")
            self.velocity = (np.zeros(3) if velocity is None
                             else finite_vector(velocity, 3, f"{self.name}.velocity"))
        else:
            d = finite_vector(direction, 3, f"{self.name}.direction")
            nd = np.linalg.norm(d)
            if nd < _TINY:
                raise ConfigError(f"{self.name}: direction must be non-zero")
            self.point, self.direction, self.velocity = None, d / nd, np.zeros(3)

    def assign_point(self, point, velocity) -> None:
        """Servo-loop setter: the target point (m) and its velocity (m/s), world frame, taken as
        they are, without :meth:`set_target`'s checks. For trajectories validated once before the
        loop (finite float64 (3,) arrays); the task keeps references to them."""
        self.point, self.velocity = point, velocity

    def compute(self, data: RobotData):
        if self._fid is None:
            self._fid = data.model.frame_id(self.frame)
        J6 = data.jacobian(self._fid)
        p, R = data.frame_pose(self._fid)
        u = R[:, self.axis]
        Y = R[:, self.perp]
        twist = J6 @ data.v
        w = twist[3:]
        if self.point is None:
            d = self.direction
        else:
            r = self.point - p
            rho = math.sqrt(float(r @ r))
            if rho < 1e-6:
                raise ConfigError(f"{self.name}: target point is at the frame origin")
            d = r / rho
            w = w - cross(d, self.velocity - twist[:3]) / rho  # relative to the line of sight
        cr = cross(u, d)
        s, c = math.sqrt(float(cr @ cr)), float(u @ d)
        self.angle = math.atan2(s, c)
        if s > _TINY:
            phi = cr * (self.angle / s)
        elif c > 0:
            phi = np.zeros(3)
        else:  # opposite: turn about the first perpendicular axis
            phi = Y[:, 0] * np.pi
        self.error = -(phi @ Y)
        F = -self.kp * self.error - self.kv * (w @ Y)
        return Y.T @ J6[3:], data.frame_Jdot_v(self._fid)[3:] @ Y, F
