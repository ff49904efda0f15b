"""Workspace geometry of the elastic strip (Brock & Khatib, IJRR 2002): distances and repulsion.

Everything here is plain arrays and whole-array numpy: P query spheres against N obstacles is one
broadcast of shape (P, N, 3), never a Python loop over points or obstacles.

Units: lengths in metres (m), the virtual spring stiffness ``k_r`` in newtons per metre (N/m), the
potential in joules (J), forces in newtons (N).

Sign conventions (used throughout):

- *signed distance* ``d`` is from the SURFACE of a query sphere (centre ``x``, radius ``ρ``) to the
  SURFACE of an obstacle: ``d = dist(x, obstacle) − ρ``, where ``dist`` is the exact signed
  distance of the point ``x`` to the obstacle solid (negative inside). ``d > 0``: free space between
  them; ``d < 0``: they overlap (penetration depth ``−d`` for spheres/capsules; for a centre inside a
  box, ``−d`` is the depth to the nearest face plus ``ρ``).
- *gradient* ``n = ∂d/∂x`` is a unit vector pointing from the obstacle towards the query centre
  (the direction in which the query must move to gain clearance). Where ``d`` is not
  differentiable (centre exactly on a sphere centre or capsule axis, or on a box's medial surface)
  a valid unit sub-gradient is returned; it is never NaN.
- obstacle *index*: obstacles are numbered spheres first, then capsules, then boxes:
  ``[0, S)`` spheres, ``[S, S+C)`` capsules, ``[S+C, S+C+B)`` boxes. With no obstacles the
  distance is ``+inf``, the index ``-1`` and the gradient zero.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from opspace._validate import all_finite, any_true
from opspace.errors import ConfigError, StateError

__all__ = [
    "Obstacles",
    "Clearance",
    "Repulsion",
    "point_sphere_distances",
    "point_capsule_distances",
    "point_box_distances",
    "surface_distances",
    "nearest_obstacle",
    "sphere_distances",
    "nearest_sphere",
    "repulsive_potential",
    "repulsive_force",
    "repulsion",
]

_TINY = 1e-12  # below this a length is treated as zero (m)


# --------------------------------------------------------------------------------------------
# input checks (loud at the boundary; nothing silently becomes NaN)
# --------------------------------------------------------------------------------------------


def _points(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.size == 0:
        return np.zeros((0, 3))
    if a.ndim == 1 and a.shape == (3,):
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 3:
        raise StateError(f"{name} must have shape (P, 3), got {np.shape(x)}")
    if not all_finite(a):
        raise StateError(f"{name} has non-finite entries")
    return a


def _lengths(r, n: int, name: str) -> np.ndarray:
    a = np.asarray(r, dtype=np.float64)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise StateError(f"{name} must be a scalar or have shape ({n},), got {a.shape}")
    if not all_finite(a):
        raise StateError(f"{name} has non-finite entries")
    if any_true(a < 0.0):
        raise ConfigError(f"{name} must be >= 0 (m), got min {a.min():.6g}")
    return a


def _positive(x, name: str) -> float:
    v = float(x)
    if not np.isfinite(v) or v <= 0.0:
        raise ConfigError(f"{name} must be finite and > 0, got {x!r}")
    return v


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float64) if a.dtype != bool else np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


def _derive_capsule_geometry(o: Obstacles, like: Obstacles | None = None) -> None:
    """The capsules' axes b − a (m), 1/|b − a|² (0 for a degenerate one) and a unit normal to
    each axis, from ``capsule_a`` and ``capsule_b``: what the distance queries use. When the
    obstacles ``like`` have the very same axes (capsules that only translated), their derived
    arrays (read-only) are shared instead."""
    ab = o.capsule_b - o.capsule_a
    if like is not None and like.capsule_axis.shape == ab.shape and (like.capsule_axis == ab).all():
        for name in ("capsule_axis", "capsule_inv_l2", "capsule_perp"):
            object.__setattr__(o, name, getattr(like, name))
        return
    l2 = np.einsum("cj,cj->c", ab, ab)
    inv = np.divide(1.0, l2, out=np.zeros_like(l2), where=l2 > _TINY**2)
    object.__setattr__(o, "capsule_axis", _frozen(ab))
    object.__setattr__(o, "capsule_inv_l2", _frozen(inv))
    object.__setattr__(o, "capsule_perp", _frozen(_perpendicular(ab)))


def _perpendicular(axis: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to each row of ``axis`` (K,3); +z for zero rows."""
    k = axis.shape[0]
    out = np.zeros((k, 3))
    if k == 0:
        return out
    norm = np.linalg.norm(axis, axis=1)
    good = norm > _TINY
    if np.any(good):
        u = axis[good] / norm[good, None]
        # cross with the world axis least aligned with u
        e = np.zeros_like(u)
        e[np.arange(u.shape[0]), np.argmin(np.abs(u), axis=1)] = 1.0
        p = np.cross(u, e)
        out[good] = p / np.linalg.norm(p, axis=1, keepdims=True)
    out[~good] = (0.0, 0.0, 1.0)
    return out


# --------------------------------------------------------------------------------------------
# obstacles
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Obstacles:
    """Obstacles in the world frame as plain arrays (m). Immutable: build a new one per tick
    (``dataclasses.replace`` re-validates).

    Attributes:
        sphere_centres: (S, 3) sphere centres.
        sphere_radii: (S,) sphere radii.
        capsule_a, capsule_b: (C, 3) end points of each capsule's axis segment.
        capsule_radii: (C,) capsule radii.
        box_centres: (B, 3) box centres.
        box_rotations: (B, 3, 3) rotation matrices, box frame → world (columns = box axes).
        box_half_sizes: (B, 3) half extents along the box's own axes.
        human: (S + C + B,) bool, True where the obstacle is (part of) a person; indexed like the
            obstacle index (spheres, then capsules, then boxes). Defaults to all False.
        velocity: (S + C + B, 3) translational velocity of each obstacle (m/s; as sensed, e.g.
            :class:`opspace.strips.perception.Perception`), indexed like ``human``. Defaults to
            zero. The elastic strip meets a moving obstacle where it will be (strip_clearance).
        turn_lo, turn_hi: (S + C + B, 3) positions of each obstacle's reference point (sphere
            centre, capsule midpoint, box centre) at which it was seen to turn back, per world
            axis (m; −inf / +inf where none was seen, the default): the prediction reflects its
            motion there (:func:`opspace.strips.clearance.predicted_shift`).

    Any group may be omitted (``None`` → empty).
    """

    sphere_centres: np.ndarray = field(default=None)
    sphere_radii: np.ndarray = field(default=None)
    capsule_a: np.ndarray = field(default=None)
    capsule_b: np.ndarray = field(default=None)
    capsule_radii: np.ndarray = field(default=None)
    box_centres: np.ndarray = field(default=None)
    box_rotations: np.ndarray = field(default=None)
    box_half_sizes: np.ndarray = field(default=None)
    human: np.ndarray = field(default=None)
    velocity: np.ndarray = field(default=None)
    turn_lo: np.ndarray = field(default=None)
    turn_hi: np.ndarray = field(default=None)
    # derived, for the kernels: capsule axis b − a, 1/|b − a|² (0 if degenerate), a unit normal
    capsule_axis: np.ndarray = field(init=False, repr=False)
    capsule_inv_l2: np.ndarray = field(init=False, repr=False)
    capsule_perp: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        def pts(v, name):
            return np.zeros((0, 3)) if v is None else _points(v, name)

        sc = pts(self.sphere_centres, "sphere_centres")
        sr = _lengths(np.zeros(0) if self.sphere_radii is None else self.sphere_radii,
                      sc.shape[0], "sphere_radii")
        ca = pts(self.capsule_a, "capsule_a")
        cb = pts(self.capsule_b, "capsule_b")
        if cb.shape != ca.shape:
            raise StateError(f"capsule_b must have shape {ca.shape} like capsule_a, got {cb.shape}")
        cr = _lengths(np.zeros(0) if self.capsule_radii is None else self.capsule_radii,
                      ca.shape[0], "capsule_radii")
        bc = pts(self.box_centres, "box_centres")
        nb = bc.shape[0]
        if self.box_rotations is None:
            br = np.broadcast_to(np.eye(3), (nb, 3, 3)).copy()
        else:
            br = np.asarray(self.box_rotations, dtype=np.float64)
            if br.shape == (3, 3) and nb == 1:
                br = br[None]
            if br.shape != (nb, 3, 3):
                raise StateError(f"box_rotations must have shape ({nb}, 3, 3), got {br.shape}")
            if not all_finite(br):
                raise StateError("box_rotations has non-finite entries")
            err = np.abs(np.einsum("bki,bkj->bij", br, br) - np.eye(3)).max(initial=0.0)
            if err > 1e-6 or any_true(np.linalg.det(br) <= 0.0):
                raise ConfigError("box_rotations must be proper rotation matrices (RᵀR = I, det = +1)")
        bh = np.zeros((0, 3)) if self.box_half_sizes is None else np.asarray(
            self.box_half_sizes, dtype=np.float64)
        if bh.shape == (3,) and nb == 1:
            bh = bh[None]
        if bh.shape != (nb, 3):
            raise StateError(f"box_half_sizes must have shape ({nb}, 3), got {bh.shape}")
        if not all_finite(bh):
            raise StateError("box_half_sizes has non-finite entries")
        if any_true(bh < 0.0):
            raise ConfigError("box_half_sizes must be >= 0 (m)")
        n = sc.shape[0] + ca.shape[0] + nb
        hu = np.zeros(n, dtype=bool) if self.human is None else np.asarray(self.human)
        if hu.shape != (n,):
            raise StateError(f"human must have shape ({n},) (spheres, capsules, boxes), got {hu.shape}")
        hu = hu.astype(bool)
        ve = np.zeros((n, 3)) if self.velocity is None else np.asarray(self.velocity, np.float64)
        if ve.shape != (n, 3):
            raise StateError(f"velocity must have shape ({n}, 3), got {ve.shape}")
        if not all_finite(ve):
            raise StateError("velocity has non-finite entries")
        for name, v in (("sphere_centres", sc), ("sphere_radii", sr), ("capsule_a", ca),
                        ("capsule_b", cb), ("capsule_radii", cr), ("box_centres", bc),
                        ("box_rotations", br), ("box_half_sizes", bh), ("human", hu),
                        ("velocity", ve)):
            object.__setattr__(self, name, _frozen(v))
        for name, fill in (("turn_lo", -np.inf), ("turn_hi", np.inf)):
            v = getattr(self, name)
            if v is None:
                continue
            v = np.asarray(v, np.float64)
            if v.shape != (n, 3) or any_true(np.isnan(v)) or any_true(v == -fill):
                raise StateError(f"{name} must have shape ({n}, 3), no NaN and no {-fill}, "
                                 f"got shape {v.shape}")
            object.__setattr__(self, name, _frozen(v))
        if self.turn_lo is not None and self.turn_hi is not None and \
                any_true(self.turn_lo > self.turn_hi):
            raise ConfigError("turn_lo must be <= turn_hi")
        _derive_capsule_geometry(self)

    @classmethod
    def trusted(cls, sphere_centres, sphere_radii, capsule_a, capsule_b, capsule_radii,
                box_centres, box_rotations, box_half_sizes, human, velocity, turn_lo=None,
                turn_hi=None, like: Obstacles | None = None) -> Obstacles:
        """Obstacles from arrays their caller has checked — float64 (bool ``human``), the shapes
        of the attributes above (empty groups as (0, 3), (0,), (0, 3, 3) arrays), finite (the
        turning points: ±inf allowed), rotations proper — without the constructor's checks: a
        sensor's per-period path (:class:`~opspace.strips.perception.Perception` reads them from
        the simulator, checks their finiteness once). The arrays become read-only; the derived
        capsule arrays are computed as the constructor does (:func:`_derive_capsule_geometry`),
        or taken from the obstacles ``like`` (the sensor's previous ones) where their capsules
        have the same axes."""
        o = object.__new__(cls)
        set_ = object.__setattr__
        for name, v in (("sphere_centres", sphere_centres), ("sphere_radii", sphere_radii),
                        ("capsule_a", capsule_a), ("capsule_b", capsule_b),
                        ("capsule_radii", capsule_radii), ("box_centres", box_centres),
                        ("box_rotations", box_rotations), ("box_half_sizes", box_half_sizes),
                        ("human", human), ("velocity", velocity), ("turn_lo", turn_lo),
                        ("turn_hi", turn_hi)):
            if v is not None:
                v.setflags(write=False)
            set_(o, name, v)
        _derive_capsule_geometry(o, like)
        return o

    # sizes -------------------------------------------------------------------------------
    @property
    def moving(self) -> bool:
        """True when some obstacle has a non-zero velocity."""
        return bool(self.velocity.any())

    @property
    def turns(self) -> bool:
        """True when some turning point is known (the prediction reflects there)."""
        return (self.turn_lo is not None and bool(np.isfinite(self.turn_lo).any())) or \
            (self.turn_hi is not None and bool(np.isfinite(self.turn_hi).any()))

    @property
    def n_spheres(self) -> int:
        return self.sphere_centres.shape[0]

    @property
    def n_capsules(self) -> int:
        return self.capsule_a.shape[0]

    @property
    def n_boxes(self) -> int:
        return self.box_centres.shape[0]

    @property
    def n(self) -> int:
        """Total number of obstacles N = S + C + B."""
        return self.n_spheres + self.n_capsules + self.n_boxes

    def kind(self, index: int) -> tuple[str, int]:
        """``("sphere"|"capsule"|"box", index within that group)`` of a global obstacle index."""
        i = int(index)
        if not 0 <= i < self.n:
            raise ConfigError(f"obstacle index {index} out of range [0, {self.n})")
        if i < self.n_spheres:
            return "sphere", i
        i -= self.n_spheres
        if i < self.n_capsules:
            return "capsule", i
        return "box", i - self.n_capsules

    # constructors --------------------------------------------------------------------------
    @classmethod
    def from_spheres(cls, centres, radii, human: bool | np.ndarray = False) -> Obstacles:
        """Obstacles made of spheres only, e.g. another robot's protective hull (world frame)."""
        c = _points(centres, "centres")
        h = np.broadcast_to(np.asarray(human, dtype=bool), (c.shape[0],))
        return cls(sphere_centres=c, sphere_radii=radii, human=h)

    @classmethod
    def concatenate(cls, *groups: Obstacles) -> Obstacles:
        """All obstacles of ``groups`` in one set (per-group order kept, human flags kept)."""
        if not groups:
            return cls()

        def cat(attr, shape):
            parts = [getattr(g, attr) for g in groups]
            return np.concatenate(parts, axis=0) if parts else np.zeros(shape)

        def by_kind(attr):
            return np.concatenate(
                [np.concatenate([getattr(g, attr)[: g.n_spheres] for g in groups]),
                 np.concatenate([getattr(g, attr)[g.n_spheres: g.n_spheres + g.n_capsules]
                                 for g in groups]),
                 np.concatenate([getattr(g, attr)[g.n_spheres + g.n_capsules:] for g in groups])])

        return cls(
            sphere_centres=cat("sphere_centres", (0, 3)), sphere_radii=cat("sphere_radii", (0,)),
            capsule_a=cat("capsule_a", (0, 3)), capsule_b=cat("capsule_b", (0, 3)),
            capsule_radii=cat("capsule_radii", (0,)), box_centres=cat("box_centres", (0, 3)),
            box_rotations=cat("box_rotations", (0, 3, 3)),
            box_half_sizes=cat("box_half_sizes", (0, 3)), human=by_kind("human"),
            velocity=by_kind("velocity"))


class Clearance(NamedTuple):
    """Nearest-obstacle query result for P query spheres.

    distance: (P,) signed surface-to-surface distance (m), ``+inf`` if there are no obstacles.
    index: (P,) int, global obstacle index (see module doc), ``-1`` if none.
    gradient: (P, 3) unit ``∂distance/∂centre`` (points away from the obstacle); zero if none.
    """

    distance: np.ndarray
    index: np.ndarray
    gradient: np.ndarray


class Repulsion(NamedTuple):
    """potential: (P,) V_ext (J); force: (P, 3) −∇V_ext on each query centre (N);
    clearance: the active obstacle of each query (the one that sets V_ext)."""

    potential: np.ndarray
    force: np.ndarray
    clearance: Clearance


# --------------------------------------------------------------------------------------------
# kernels, component-planar: a point is a triple of arrays (x0, x1, x2), an obstacle parameter a
# triple too. Broadcasting (K, 1) obstacle columns against (1, P) point rows gives the (K, P)
# obstacle-major matrix with long contiguous inner loops; equal-shaped (M,) arrays give M pairs.
# --------------------------------------------------------------------------------------------


def _normalise(e, n, fallback):
    """Unit vector e / n, componentwise; ``fallback`` (triple, broadcastable) where n ≈ 0."""
    ok = n > _TINY
    inv = 1.0 / np.where(ok, n, 1.0)
    if ok.all():
        return tuple(ek * inv for ek in e)
    return tuple(np.where(ok, ek * inv, fk) for ek, fk in zip(e, fallback, strict=True))


def _sphere_eval(X, c, r, grad: bool):
    e = (X[0] - c[0], X[1] - c[1], X[2] - c[2])
    n = e[0] * e[0]
    n += e[1] * e[1]
    n += e[2] * e[2]
    np.sqrt(n, out=n)
    d = n - r
    return d, (_normalise(e, n, (0.0, 0.0, 1.0)) if grad else None)


def _capsule_eval(X, a, ab, inv_l2, r, perp, grad: bool):
    e = [X[0] - a[0], X[1] - a[1], X[2] - a[2]]  # x − a
    t = e[0] * ab[0]
    t += e[1] * ab[1]
    t += e[2] * ab[2]
    t *= inv_l2
    np.clip(t, 0.0, 1.0, out=t)
    for k in range(3):  # x − (a + t (b − a)), the offset from the closest axis point
        e[k] -= t * ab[k]
    n = e[0] * e[0]
    n += e[1] * e[1]
    n += e[2] * e[2]
    np.sqrt(n, out=n)
    d = n - r
    return d, (_normalise(e, n, perp) if grad else None)


def _box_eval(X, c, R, h, grad: bool):
    """R[j][i] is the (j, i) entry of the box → world rotation (column i = box axis i)."""
    dx = (X[0] - c[0], X[1] - c[1], X[2] - c[2])
    loc = [R[0][i] * dx[0] + R[1][i] * dx[1] + R[2][i] * dx[2] for i in range(3)]  # Rᵀ(x − c)
    q = [np.abs(loc[i]) - h[i] for i in range(3)]  # per-axis excess over the half size
    qmax = np.maximum(np.maximum(q[0], q[1]), q[2])
    outside = qmax > 0.0
    qp = [np.maximum(qi, 0.0) for qi in q]
    nout = qp[0] * qp[0]
    nout += qp[1] * qp[1]
    nout += qp[2] * qp[2]
    np.sqrt(nout, out=nout)
    d = np.where(outside, nout, qmax)
    if not grad:
        return d, None
    # outside: unit (l − clamp(l)) = sgn·q⁺/‖q⁺‖; inside/on the surface: nearest face normal
    inv = 1.0 / np.where(outside, nout, 1.0)
    k0 = (q[0] >= q[1]) & (q[0] >= q[2])
    k1 = ~k0 & (q[1] >= q[2])
    face = (k0, k1, ~(k0 | k1))
    gl = [np.where(loc[i] >= 0.0, 1.0, -1.0) * np.where(outside, qp[i] * inv, face[i])
          for i in range(3)]
    g = tuple(R[j][0] * gl[0] + R[j][1] * gl[1] + R[j][2] * gl[2] for j in range(3))
    return d, g


def _cols(a: np.ndarray, idx=None):
    """Triple of the last-axis columns of a (K,3) array: (K,1) each, or a[idx] (M,) each."""
    if idx is None:
        return tuple(a[:, k, None] for k in range(3))
    return tuple(a[idx, k] for k in range(3))


def _rot(R: np.ndarray, idx=None):
    if idx is None:
        return tuple(tuple(R[:, j, i, None] for i in range(3)) for j in range(3))
    return tuple(tuple(R[idx, j, i] for i in range(3)) for j in range(3))


def coordinate_rows(x: np.ndarray):
    """The x, y, z rows of points x (P, 3): (1, P) each, to broadcast against (K, 1) columns."""
    return tuple(x[None, :, k] for k in range(3))


def kind_distances(kind: str, o: Obstacles, X, idx, grad: bool):
    """Signed distances (m) of the points X (x, y, z) to the obstacles of one ``kind`` (and, with
    ``grad``, their gradients (x, y, z)): all of them (K, P) when ``idx`` is None, else point i
    to obstacle idx[i] of that kind (M,)."""
    if kind == "sphere":
        r = o.sphere_radii[:, None] if idx is None else o.sphere_radii[idx]
        return _sphere_eval(X, _cols(o.sphere_centres, idx), r, grad)
    if kind == "capsule":
        sl = (lambda v: v[:, None]) if idx is None else (lambda v: v[idx])
        return _capsule_eval(X, _cols(o.capsule_a, idx), _cols(o.capsule_axis, idx),
                             sl(o.capsule_inv_l2), sl(o.capsule_radii),
                             _cols(o.capsule_perp, idx), grad)
    h = _cols(o.box_half_sizes, idx)
    return _box_eval(X, _cols(o.box_centres, idx), _rot(o.box_rotations, idx), h, grad)


def kind_ranges(o: Obstacles):
    """``(kind, lo, hi)`` per obstacle kind: its slice of the obstacle index."""
    s1 = o.n_spheres
    c1 = s1 + o.n_capsules
    return (("sphere", 0, s1), ("capsule", s1, c1), ("box", c1, o.n))


def distance_matrix(x: np.ndarray, o: Obstacles, select: np.ndarray | None = None) -> np.ndarray:
    """(N, P) point-to-obstacle signed distances, obstacle-major (no gradients); with ``select``
    (N,) bool, only the rows of the obstacles it selects (M, P), in their order (the kinds with
    none selected are not evaluated)."""
    if select is not None:
        select = np.asarray(select)
        if select.dtype != bool or select.shape != (o.n,):
            raise StateError(f"distance_matrix select must be a bool array of shape ({o.n},), "
                             f"got {select.dtype} {select.shape}")
    D = np.empty((o.n, x.shape[0]))
    X = coordinate_rows(x)
    for kind, lo, hi in kind_ranges(o):
        if hi > lo and (select is None or select[lo:hi].any()):
            D[lo:hi] = kind_distances(kind, o, X, None, False)[0]
    return D if select is None else D[select]


def _gradient_at(x: np.ndarray, o: Obstacles, index: np.ndarray) -> np.ndarray:
    """(P, 3) gradient of the distance of point p to obstacle index[p] (zero where index < 0)."""
    G = np.zeros((x.shape[0], 3))
    for kind, lo, hi in kind_ranges(o):
        if hi == lo:
            continue
        sel = np.flatnonzero((index >= lo) & (index < hi))
        if sel.size == 0:
            continue
        X = tuple(x[sel, k] for k in range(3))
        _, g = kind_distances(kind, o, X, index[sel] - lo, True)
        for k in range(3):
            G[sel, k] = g[k]
    return G


def _full(x: np.ndarray, o: Obstacles, out):
    d, G = _out(out, x.shape[0], o.n)
    X = coordinate_rows(x)
    for kind, lo, hi in kind_ranges(o):
        if hi > lo:
            dk, gk = kind_distances(kind, o, X, None, True)
            d[:, lo:hi] = dk.T
            for k in range(3):
                G[:, lo:hi, k] = gk[k].T
    return d, G


def _out(out, p: int, k: int):
    if out is None:
        return np.empty((p, k)), np.empty((p, k, 3))
    d, g = out
    if d.shape != (p, k) or g.shape != (p, k, 3):
        raise StateError(f"out buffers must have shapes ({p}, {k}) and ({p}, {k}, 3), "
                         f"got {d.shape} and {g.shape}")
    return d, g


def _check_obstacles(obstacles) -> Obstacles:
    if not isinstance(obstacles, Obstacles):
        raise ConfigError(f"obstacles must be an Obstacles, got {type(obstacles).__name__}")
    return obstacles


# --------------------------------------------------------------------------------------------
# point-to-primitive distances (P points × K primitives of one kind)
# --------------------------------------------------------------------------------------------


def point_sphere_distances(points, centres, radii, *, out=None):
    """Signed distance of each point to each sphere solid: ``|x − c| − r`` (m).

    Args: points (P,3); centres (S,3); radii (S,). Returns (distance (P,S), gradient (P,S,3)),
    gradient the unit ``(x − c)/|x − c|`` (+z at the centre).
    """
    return _full(_points(points, "points"), Obstacles(sphere_centres=centres, sphere_radii=radii), out)


def point_capsule_distances(points, a, b, radii, *, out=None):
    """Signed distance of each point to each capsule solid: ``|x − proj_[a,b](x)| − r`` (m).

    The capsule is the set of points within ``r`` of the segment [a, b]; ``proj`` is the closest
    point of the segment, ``a + t (b − a)``, ``t = clip((x − a)·(b − a)/|b − a|², 0, 1)``.

    Args: points (P,3); a, b (C,3); radii (C,). Returns (distance (P,C), gradient (P,C,3)); on
    the axis the gradient is a unit normal of the axis.
    """
    o = Obstacles(capsule_a=a, capsule_b=b, capsule_radii=radii)
    return _full(_points(points, "points"), o, out)


def point_box_distances(points, centres, rotations, half_sizes, *, out=None):
    """Exact signed distance of each point to each (oriented) box solid (m); inside → negative.

    With ``l = Rᵀ(x − c)`` and ``q = |l| − h`` (per axis): outside (``max q > 0``)
    ``d = ‖max(q, 0)‖``; inside ``d = max_k q_k`` (minus the depth to the nearest face).

    Args: points (P,3); centres (B,3); rotations (B,3,3) box → world; half_sizes (B,3).
    Returns (distance (P,B), gradient (P,B,3)): outside, the unit vector from the closest box point
    to x; inside, the outward normal of the nearest face.
    """
    o = Obstacles(box_centres=np.reshape(centres, (-1, 3)),
                  box_rotations=np.reshape(rotations, (-1, 3, 3)),
                  box_half_sizes=np.reshape(half_sizes, (-1, 3)))
    return _full(_points(points, "points"), o, out)


# --------------------------------------------------------------------------------------------
# query spheres against obstacles
# --------------------------------------------------------------------------------------------


def surface_distances(centres, radii, obstacles: Obstacles, *, out=None):
    """Signed surface distance of every query sphere to every obstacle, and its gradient.

    ``D[p, j] = dist(x_p, obstacle_j) − ρ_p`` (m), ``G[p, j] = ∂D[p, j]/∂x_p`` (unit).
    (For the nearest obstacle only, :func:`nearest_obstacle` is cheaper: it forms no gradients
    but the P it returns.)

    Args:
        centres: (P, 3) query sphere centres (world, m).
        radii: (P,) or scalar query radii (m, ≥ 0).
        obstacles: the obstacle set (N obstacles).
        out: optional preallocated ``(D (P, N), G (P, N, 3))`` to fill.

    Returns: ``(D (P, N), G (P, N, 3))``.
    """
    x = _points(centres, "centres")
    rho = _lengths(radii, x.shape[0], "radii")
    d, g = _full(x, _check_obstacles(obstacles), out)
    d -= rho[:, None]
    return d, g


def _nearest(x, rho, o: Obstacles, key_offset=None, mask=None) -> Clearance:
    p = x.shape[0]
    if o.n == 0:
        return Clearance(np.full(p, np.inf), np.full(p, -1, dtype=np.intp), np.zeros((p, 3)))
    D = distance_matrix(x, o)  # (N, P)
    key = D if key_offset is None else D - key_offset[:, None]
    if mask is not None:
        key = np.where(mask[:, None], key, np.inf)
    idx = np.argmin(key, axis=0)
    cols = np.arange(p)
    dist = D[idx, cols] - rho
    if mask is not None:
        none = ~np.isfinite(key[idx, cols])
        idx[none] = -1
        dist[none] = np.inf
    return Clearance(dist, idx, _gradient_at(x, o, idx))


def nearest_obstacle(centres, radii, obstacles: Obstacles, *, mask=None) -> Clearance:
    """Nearest obstacle of each query sphere: the bubble radius of the elastic strip.

    ``distance_p = min_j (dist(x_p, obstacle_j) − ρ_p)`` (m), with its obstacle index and the unit
    gradient ``∂distance_p/∂x_p``.

    Args:
        centres: (P, 3); radii: (P,) or scalar; obstacles: N obstacles.
        mask: optional (N,) bool, only obstacles with True are considered (e.g. ``obstacles.human``).

    Returns: Clearance(distance (P,), index (P,), gradient (P, 3)).
    """
    x = _points(centres, "centres")
    rho = _lengths(radii, x.shape[0], "radii")
    o = _check_obstacles(obstacles)
    m = None
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        if m.shape != (o.n,):
            raise StateError(f"mask must have shape ({o.n},), got {m.shape}")
    return _nearest(x, rho, o, mask=m)


def sphere_distances(centres_a, radii_a, centres_b, radii_b, *, out=None):
    """Surface distances between two sets of spheres (e.g. two robots' protective hulls).

    ``D[i, j] = |a_i − b_j| − ρa_i − ρb_j`` (m), ``G[i, j] = ∂D/∂a_i = (a_i − b_j)/|a_i − b_j|``.

    Args: centres_a (Pa,3), radii_a (Pa,) or scalar, centres_b (Pb,3), radii_b (Pb,) or scalar.
    Returns: ``(D (Pa, Pb), G (Pa, Pb, 3))``.
    """
    b = Obstacles(sphere_centres=centres_b, sphere_radii=radii_b)
    return surface_distances(centres_a, radii_a, b, out=out)


def nearest_sphere(centres_a, radii_a, centres_b, radii_b) -> Clearance:
    """For each sphere of set a, the nearest sphere of set b (index into b) — see
    :func:`sphere_distances`. Returns Clearance(distance (Pa,), index (Pa,), gradient (Pa, 3))."""
    b = Obstacles(sphere_centres=centres_b, sphere_radii=radii_b)
    return nearest_obstacle(centres_a, radii_a, b)


# --------------------------------------------------------------------------------------------
# repulsion
# --------------------------------------------------------------------------------------------


def repulsive_potential(distance, d0, k_r) -> np.ndarray:
    """``V_ext = ½ k_r (d0 − d)²`` for ``d < d0``, else 0.

    Args: distance (P,) signed distance d (m; ``+inf`` allowed); d0 influence distance (m, > 0),
    scalar or (P,); k_r virtual spring stiffness (N/m, > 0). Returns V_ext (P,) in J.
    """
    d = np.asarray(distance, dtype=np.float64)
    if np.any(np.isnan(d)):
        raise StateError("distance has NaN entries")
    d0 = _d0(d0, d.shape)
    k = _positive(k_r, "k_r")
    pen = np.maximum(d0 - d, 0.0)
    return 0.5 * k * pen * pen


def repulsive_force(distance, gradient, d0, k_r) -> np.ndarray:
    """``F = −∇_x V_ext = k_r (d0 − d) ∂d/∂x`` for ``d < d0``, else 0 (N).

    Args: distance (P,) (m); gradient (P,3) unit ∂d/∂x; d0 (m, > 0), scalar or (P,);
    k_r (N/m, > 0). Returns (P, 3): pushes each centre away from its obstacle.
    """
    d = np.asarray(distance, dtype=np.float64)
    if np.any(np.isnan(d)):
        raise StateError("distance has NaN entries")
    gr = np.asarray(gradient, dtype=np.float64)
    if gr.shape != d.shape + (3,):
        raise StateError(f"gradient must have shape {d.shape + (3,)}, got {gr.shape}")
    if not np.all(np.isfinite(gr)):
        raise StateError("gradient has non-finite entries")
    d0 = _d0(d0, d.shape)
    k = _positive(k_r, "k_r")
    return (k * np.maximum(d0 - d, 0.0))[..., None] * gr


def _d0(d0, shape) -> np.ndarray:
    a = np.asarray(d0, dtype=np.float64)
    if a.ndim and a.shape != shape:
        raise StateError(f"d0 must be a scalar or have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)) or np.any(a <= 0.0):
        raise ConfigError(f"d0 (influence distance, m) must be finite and > 0, got {d0!r}")
    return a


def repulsion(centres, radii, obstacles: Obstacles, *, d0: float, k_r: float,
              d0_human: float | None = None) -> Repulsion:
    """External (repulsive) potential and force of the elastic strip on P query spheres.

    ``V_ext(x) = ½ k_r (d0_j − d_j(x))²`` for ``d_j < d0_j`` (0 otherwise), taken for the *active*
    obstacle j of each query: the one that intrudes deepest into its influence zone
    (``argmin_j d_j − d0_j``; with a single ``d0`` this is the nearest obstacle, as in Brock &
    Khatib). ``F = −∇_x V_ext = k_r (d0_j − d_j) ∂d_j/∂x``.

    Args:
        centres: (P, 3) query centres (m); radii: (P,) or scalar query radii (m).
        obstacles: N obstacles.
        d0: influence distance (m, > 0).
        k_r: virtual spring stiffness (N/m, > 0).
        d0_human: optional larger influence distance (m) for obstacles tagged ``human``.

    Returns: Repulsion(potential (P,) J, force (P, 3) N, clearance of the active obstacle).
    """
    d0 = _positive(d0, "d0")
    k = _positive(k_r, "k_r")
    x = _points(centres, "centres")
    rho = _lengths(radii, x.shape[0], "radii")
    o = _check_obstacles(obstacles)
    d0v = np.full(o.n, d0)
    if d0_human is not None:
        d0v[o.human] = _positive(d0_human, "d0_human")
    cl = _nearest(x, rho, o, key_offset=d0v if d0_human is not None else None)
    act_d0 = d0v[cl.index] if o.n else np.full(x.shape[0], d0)
    pen = np.maximum(act_d0 - cl.distance, 0.0)
    return Repulsion(0.5 * k * pen * pen, (k * pen)[:, None] * cl.gradient, cl)
