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


class HeldArray:
    """A float64 array attribute an object keeps for good: assigning to it checks the value (shape,
    finite: StateError) and copies it into the same array, so that views of the array — the
    compiled kernel's (``docs/architecture.md``) — stay valid. The first assignment (in the
    object's ``__init__``) creates the array; ``shape`` None takes that value's shape.
    """

    def __init__(self, shape: tuple[int, ...] | None = None):
        self.shape = shape

    def __set_name__(self, owner, name: str) -> None:
        self.name, self.slot = name, "_held_" + name

    def __get__(self, obj, owner=None):
        if obj is None:
            return self
        try:
            return obj.__dict__[self.slot]
        except KeyError:
            raise AttributeError(self.name) from None

    def __set__(self, obj, value) -> None:
        held = obj.__dict__.get(self.slot)
        what = f"{getattr(obj, 'name', type(obj).__name__)}.{self.name}"
        if held is None:
            shape = self.shape if self.shape is not None else np.shape(value)
            obj.__dict__[self.slot] = np.array(finite_array(value, tuple(shape), what), dtype=float)
        else:
            held[...] = finite_array(value, held.shape, what)


def held_entry(array: str, i: int, doc: str) -> property:
    """A non-negative scalar parameter kept as entry ``i`` of the object's float64 array
    attribute ``array`` (which the compiled kernel views): reads as a float; assigning checks
    it (finite, ≥ 0: ConfigError) and writes it in place."""

    def get(self) -> float:
        return float(getattr(self, array)[i])

    def put(self, value) -> None:
        value = float(value)
        if not (math.isfinite(value) and value >= 0):
            from opspace.errors import ConfigError

            raise ConfigError(f"{getattr(self, 'name', type(self).__name__)}: must be finite and "
                              f"≥ 0, got {value}")
        getattr(self, array)[i] = value

    return property(get, put, doc=doc)
