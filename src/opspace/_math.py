"""Small shared vector and rotation helpers (the one place for them; Pinocchio's ``exp3`` /
``log3`` are used directly where a rotation vector is wanted)."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin


def cross3(a, b) -> np.ndarray:
    """``a × b`` for two 3-vectors (``np.cross`` costs ~10× more on single vectors)."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def skew(v) -> np.ndarray:
    """``[v]×`` (3 × 3), so that ``skew(a) @ b == np.cross(a, b)``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def yaw_matrix(yaw: float) -> np.ndarray:
    """``Rz(yaw)`` (3 × 3): the rotation by ``yaw`` (rad) about the world's vertical axis."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array(((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0)))


_ZERO3 = np.zeros(3)


def quat_of(R) -> np.ndarray:
    """The unit quaternion ``[w x y z]`` (4,) of the rotation matrix ``R`` (3 × 3); of the two,
    the one Eigen's ``Quaternion(R)`` picks.  Through ``pin.SE3ToXYZQUAT``: building a
    ``pin.Quaternion`` from a numpy matrix leaks about 70 B a call (pin 4.1.0), which grew a
    long carry's memory by ~0.35 MB a simulated minute."""
    x, y, z, w = pin.SE3ToXYZQUAT(pin.SE3(np.asarray(R, dtype=float), _ZERO3))[3:].tolist()
    return np.array((w, x, y, z))


def matrix_of(quat) -> np.ndarray:
    """The rotation matrix (3 × 3) of the quaternion ``[w x y z]``, normalised first (a
    quaternion read from a message is unit only to its sender's rounding)."""
    w, x, y, z = np.asarray(quat, dtype=float).tolist()
    return pin.Quaternion(w, x, y, z).normalized().toRotationMatrix()
