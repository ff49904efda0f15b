"""Boundary checks shared by every public function (Drake style: loud preconditions)."""

from __future__ import annotations

import math

import numpy as np

from opspace.errors import StateError


def all_finite(a: np.ndarray) -> bool:
    """True iff every entry is finite. A plain Python sum of the entries is finite iff they all are
    (or it overflowed: then the exact check decides); several times cheaper than
    ``np.isfinite(a).all()`` on the small arrays of a servo loop, and it raises no FP warnings."""
    return math.isfinite(sum(a.ravel().tolist())) or bool(np.isfinite(a).all())


def any_true(mask: np.ndarray) -> bool:
    """True iff some entry of the boolean array ``mask`` is; the servo loop's test of a check's
    mask (a membership test of its entries as a list: several times cheaper than ``mask.any()``
    on a few entries)."""
    return True in mask.ravel().tolist()


def _as_float(x, name: str) -> np.ndarray:
    """``x`` as a float64 array; StateError naming ``name`` unless it holds numbers (booleans,
    integers, floats: not strings, ragged lists or objects)."""
    if isinstance(x, np.ndarray) and x.dtype == np.float64:
        return x
    try:
        a = np.asarray(x)
    except (TypeError, ValueError):
        a = None
    if a is None or a.dtype.kind not in "biuf":
        raise StateError(f"{name} must be an array of numbers, got {x!r:.60}")
    return a.astype(np.float64, copy=False)


def finite_vector(x, n: int, name: str) -> np.ndarray:
    """Return ``x`` as a float64 vector of length ``n``; raise StateError naming ``name``."""
    a = _as_float(x, name)
    if a.shape != (n,):
        raise StateError(f"{name} must have shape ({n},), got {a.shape}")
    if not math.isfinite(sum(a.tolist())) and not np.isfinite(a).all():  # see all_finite
        bad = np.flatnonzero(~np.isfinite(a)).tolist()
        raise StateError(f"{name} has non-finite entries at indices {bad}")
    return a


def finite_array(x, shape: tuple[int, ...], name: str) -> np.ndarray:
    """Return ``x`` as a float64 array of ``shape``; raise StateError naming ``name``."""
    a = _as_float(x, name)
    if a.shape != shape:
        raise StateError(f"{name} must have shape {shape}, got {a.shape}")
    if not all_finite(a):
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
        if held is None:
            shape = self.shape if self.shape is not None else np.shape(value)
            obj.__dict__[self.slot] = np.array(finite_array(value, tuple(shape), self._what(obj)),
                                               dtype=float)
        elif (type(value) is np.ndarray and value.dtype == np.float64
              and value.shape == held.shape and all_finite(value)):  # the servo loop's case
            held[...] = value
        else:  # anything else: converted and checked, or a StateError naming the attribute
            held[...] = finite_array(value, held.shape, self._what(obj))

    def _what(self, obj) -> str:
        return f"{getattr(obj, 'name', type(obj).__name__)}.{self.name}"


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


def _range_text(lo, hi, lo_open: bool, hi_open: bool) -> str:
    left = "" if lo is None else f"{lo} {'<' if lo_open else '≤'} "
    right = "" if hi is None else f" {'<' if hi_open else '≤'} {hi}"
    return f"{left}x{right}" if (left or right) else "finite"


def number(x, name: str, lo=None, hi=None, *, lo_open: bool = False, hi_open: bool = False,
           integer: bool = False) -> float | int:
    """Return the scalar parameter ``x`` (a number, or a string from the command line) as a float
    (``integer``: an int), checked finite and in [lo, hi] (``lo_open``/``hi_open``: strict);
    raise ConfigError naming ``name`` and the valid range otherwise. The one check every public
    constructor, setter and option of opspace uses for a scalar."""
    from opspace.errors import ConfigError

    rng = _range_text(lo, hi, lo_open, hi_open)
    kind = "an integer" if integer else "a number"
    if isinstance(x, bool) or (isinstance(x, str) and not x.strip()):
        raise ConfigError(f"{name} must be {kind} ({rng}), got {x!r}")
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be {kind} ({rng}), got {x!r}") from None
    if integer:
        if not (math.isfinite(v) and v == int(v)):
            raise ConfigError(f"{name} must be {kind} ({rng}), got {x!r}")
        v = int(v)
    bad = (not math.isfinite(v) or (lo is not None and (v <= lo if lo_open else v < lo))
           or (hi is not None and (v >= hi if hi_open else v > hi)))
    if bad:
        raise ConfigError(f"{name} must be {kind} with {rng}, got {x!r}")
    return v


def choice(x, name: str, choices) -> str:
    """Return ``x`` if it is one of ``choices``; raise ConfigError naming ``name`` otherwise."""
    from opspace.errors import ConfigError

    if x not in tuple(choices):
        raise ConfigError(f"{name} must be one of {', '.join(map(str, choices))}; got {x!r}")
    return x


def index(i, n: int, name: str) -> int:
    """Return ``i`` as an index in [0, n); raise ConfigError naming ``name`` otherwise (an
    integer frame/joint id, a row of a task)."""
    from opspace.errors import ConfigError

    if isinstance(i, bool) or not isinstance(i, (int, np.integer)):
        raise ConfigError(f"{name} must be an integer in [0, {n}), got {i!r}")
    if not 0 <= int(i) < n:
        raise ConfigError(f"{name} must be in [0, {n}), got {int(i)}")
    return int(i)


class Num:
    """An option's schema: a number checked by :func:`number` (the same keyword arguments)."""

    def __init__(self, lo=None, hi=None, *, lo_open=False, hi_open=False, integer=False):
        self.kw = dict(lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, integer=integer)

    def __call__(self, x, name: str):
        return number(x, name, **self.kw)


class OneOf:
    """An option's schema: one of the given strings."""

    def __init__(self, *choices: str):
        self.choices = choices

    def __call__(self, x, name: str):
        return choice(x, name, self.choices)


def options(given: dict, schema: dict, where: str) -> dict:
    """Check the options ``given`` (``key → value``, strings from ``-o key=value`` or typed
    values) against ``schema`` (``key → Num(...) | OneOf(...) | str``): unknown keys and bad
    values raise ConfigError naming ``where``, the key and the valid range. Returns the given
    options parsed (numbers as numbers); keys not given are absent."""
    from opspace.errors import ConfigError

    unknown = sorted(set(given) - set(schema))
    if unknown:
        known = ", ".join(sorted(schema)) or "none"
        raise ConfigError(f"{where}: unknown option(s) {', '.join(unknown)}; known: {known}")
    return {k: (str(v) if schema[k] is str else schema[k](v, f"{where}: option {k}"))
            for k, v in given.items()}
