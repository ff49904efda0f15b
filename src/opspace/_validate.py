"""Boundary checks shared by every public function (Drake style: loud preconditions)."""

from __future__ import annotations

import math

import numpy as np

from opspace.errors import StateError


def _all_finite(a: np.ndarray) -> bool:
    """True iff every entry is finite. A plain Python sum of the entries is finite iff they all are
    (or it overflowed: then the exact check decides); several times cheaper than
    ``np.isfinite(a).all()`` on the small arrays of a servo loop, and it raises no FP warnings."""
    return math.isfinite(sum(a.ravel().tolist())) or bool(np.isfinite(a).all())


def finite_vector(x, n: int, name: str) -> np.ndarray:
    """Return ``x`` as a float64 vector of length ``n``; raise StateError naming ``name``."""
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (n,):
        raise StateError(f"{name} must have shape ({n},), got {a.shape}")
    if not math.isfinite(sum(a.tolist())) and not np.isfinite(a).all():  # see _all_finite
        bad = np.flatnonzero(~np.isfinite(a)).tolist()
        raise StateError(f"{name} has non-finite entries at indices {bad}")
    return a


def finite_array(x, shape: tuple[int, ...], name: str) -> np.ndarray:
    """Return ``x`` as a float64 array of ``shape``; raise StateError naming ``name``."""
    a = np.asarray(x, dtype=np.float64)
    if a.shape != shape:
        raise StateError(f"{name} must have shape {shape}, got {a.shape}")
    if not _all_finite(a):
        raise StateError(f"{name} has non-finite entries")
    return a


def rotation_matrix(x, name: str, tol: float = 1e-6) -> np.ndarray:
    """Return ``x`` as a (3, 3) rotation matrix: ``RᵀR = I`` within ``tol`` and ``det R = +1``;
    raise StateError naming ``name`` otherwise. (Cheap enough for a servo loop: ~3 µs.)"""
    R = finite_array(x, (3, 3), name)
    a, b, c, d, e, f, g, h, i = R.ravel().tolist()  # scalar arithmetic: no numpy call overhead
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    orth = max(abs(a * a + b * b + c * c - 1.0), abs(d * d + e * e + f * f - 1.0),
               abs(g * g + h * h + i * i - 1.0), abs(a * d + b * e + c * f),
               abs(a * g + b * h + c * i), abs(d * g + e * h + f * i))  # R Rᵀ − I
    if det <= 0.0 or orth > tol:
        raise StateError(f"{name} is not a rotation matrix (det {det:.3g})")
    return R
