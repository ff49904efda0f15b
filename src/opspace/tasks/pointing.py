"""Pointing task: turn an axis of a frame towards a point (gaze) or a direction (upright torso)."""

from __future__ import annotations

import math

import numpy as np

from opspace import backend
from opspace._validate import HeldArray, finite_vector
from opspace.errors import ConfigError
from opspace.model import RobotData
from opspace.tasks.base import Task, gain, gains

AXES = {"x": 0, "y": 1, "z": 2}
_TINY = 1e-12


def axis_index(axis: str, name: str) -> int:
    """Index (0, 1, 2) of a frame axis named ``'x'``, ``'y'`` or ``'z'``; ConfigError otherwise."""
    if axis not in AXES:
        raise ConfigError(f"{name}: axis must be 'x', 'y' or 'z', got {axis!r}")
    return AXES[axis]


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
    velocity = HeldArray((3,))  # of the target point (m/s)
    direction = HeldArray((3,))  # unit
    kp = gain(0, "stiffness (1/s²)")
    kv = gain(1, "damping (1/s)")

    def __init__(self, frame: str, axis: str = "x", kp: float = 100.0, kv: float | None = None,
                 name: str = "pointing"):
        self.frame, self.name = frame, name
        ax = axis_index(axis, name)
        self.axis = ax
        self.perp = [i for i in range(3) if i != ax]
        self.gains = np.array(gains(kp, kv, name))
        self._point = np.zeros(3)  # the target point (m) while aim[0] = 1
        self._aim = np.zeros(1)  # 1: at a point, 0: along a direction
        self.velocity = np.zeros(3)
        self.direction = np.array([1.0, 0.0, 0.0])
        self.error = np.zeros(2)
        self._angle = np.zeros(1)
        self._fid: int | None = None

    @property
    def point(self) -> np.ndarray | None:
        """The target point (m, world), or None when the target is a direction."""
        return self._point if self._aim[0] > 0.0 else None

    @property
    def angle(self) -> float:
        """∠(u, d̂) (rad) at the last evaluation."""
        return float(self._angle[0])

    def set_target(self, point=None, velocity=None, direction=None) -> None:
        if (point is None) == (direction is None):
            raise ConfigError(f"{self.name}: give exactly one of point= or direction=")
        if point is not None:
            self._point[:] = finite_vector(point, 3, f"{self.name}.point")
            self.velocity = np.zeros(3) if velocity is None else velocity
            self._aim[0] = 1.0
        else:
            d = finite_vector(direction, 3, f"{self.name}.direction")
            nd = np.linalg.norm(d)
            if nd < _TINY:
                raise ConfigError(f"{self.name}: direction must be non-zero")
            self.direction = d / nd
            self.velocity = np.zeros(3)
            self._aim[0] = 0.0

    def assign_point(self, point, velocity) -> None:
        """Servo-loop setter: the target point (m) and its velocity (m/s), world frame, copied in
        as they are, without :meth:`set_target`'s checks. For trajectories validated once before
        the loop (finite float64 (3,) arrays)."""
        np.copyto(self._point, point)
        np.copyto(self.velocity, velocity)
        self._aim[0] = 1.0

    def frame_id(self, data: RobotData) -> int:
        if self._fid is None:
            self._fid = data.model.frame_id(self.frame)
        return self._fid

    def compute(self, data: RobotData):
        fid = self.frame_id(data)
        J6 = data.jacobian(fid)
        p, R = data.frame_pose(fid)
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
            w = w - np.cross(d, self.velocity - twist[:3]) / rho  # relative to the line of sight
        cr = np.cross(u, d)
        s, c = math.sqrt(float(cr @ cr)), float(u @ d)
        self._angle[0] = angle = math.atan2(s, c)
        if s > _TINY:
            phi = cr * (angle / s)
        elif c > 0:
            phi = np.zeros(3)
        else:  # opposite: turn about the first perpendicular axis
            phi = Y[:, 0] * np.pi
        self.error[:] = -(phi @ Y)
        F = -self.kp * self.error - self.kv * (w @ Y)
        return Y.T @ J6[3:], data.frame_Jdot_v(fid)[3:] @ Y, F

    def compiled(self, data: RobotData):
        return backend.spec.PointingSpec(self.name, self.frame_id(data), self.axis, self._point,
                                         self.velocity, self.direction, self._aim, self.gains,
                                         self.error, self._angle)
