"""Clearance of K configurations' control points with a broad phase (vectorised, no Python loop
over points, configurations or obstacles).

All n·P control spheres against N obstacles is an (N, n·P) problem; most pairs are far apart. The
points riding on one joint form a *group* with a bounding sphere (:class:`BatchKinematics`); a
(configuration, group, obstacle) triple is kept only if the group's bounding sphere comes closer
than ``d_cap`` to the obstacle (exact distance of its centre to the obstacle solid), and only
the points of kept triples are evaluated (pairwise kernels of :mod:`opspace.strips.geometry`).
A point with no obstacle within ``d_cap`` gets clearance ``d_cap`` exactly (a lower bound of
its true clearance: the tunnel check stays conservative) and no force when ``d_cap ≥ d0``.

Repulsion as :func:`opspace.strips.geometry.repulsion`: for each point the active obstacle is the
one that intrudes deepest into its influence zone (``argmin_j d_j − d0_j``, ``d0_j = d0_human``
for obstacles tagged human); ``V = ½ k_r (d0_j − d_j)²``, ``F = k_r (d0_j − d_j) ∂d_j/∂x``.

Moving obstacles (``t`` given, ``Obstacles.velocity`` non-zero): configuration j meets obstacle k
where it will be when the robot gets there, translated by ``v_k t_j`` (``t_j`` the arrival time
of the robot at configuration j, s) — evaluated as the distance of the query point
``x − v_k t_j`` to the obstacle as sensed (same distance and gradient, translation invariance).
So a strip bends behind a crossing obstacle instead of being pushed along ahead of it. Where an
obstacle was seen to turn back (``Obstacles.turn_lo/turn_hi``, learned by
:class:`~opspace.strips.perception.Perception`), its predicted motion reflects there
(:func:`predicted_shift`): an obstacle going back and forth between two turning points is
predicted as the triangle wave it is.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from opspace.strips.geometry import (
    Obstacles,
    coordinate_rows,
    distance_matrix,
    kind_distances,
    kind_ranges,
)

__all__ = ["StripClearance", "obstacle_bounds", "predicted_shift", "strip_clearance"]


class StripClearance(NamedTuple):
    """distance (n, P) nearest surface distance, capped at ``d_cap`` (m); force (n, P, 3) −∇V_ext
    (N); potential (n, P) V_ext (J); human (n, P) bool, nearest obstacle is a person; pairs: the
    number of point–obstacle pairs evaluated."""

    distance: np.ndarray
    force: np.ndarray
    potential: np.ndarray
    human: np.ndarray
    human_distance: np.ndarray
    pairs: int


def obstacle_bounds(o: Obstacles) -> tuple[np.ndarray, np.ndarray]:
    """Bounding spheres (centres (N, 3), radii (N,)) of the obstacles, in obstacle-index order."""
    c = np.concatenate([o.sphere_centres, 0.5 * (o.capsule_a + o.capsule_b), o.box_centres])
    r = np.concatenate([o.sphere_radii,
                        o.capsule_radii + 0.5 * np.linalg.norm(o.capsule_b - o.capsule_a, axis=1),
                        np.linalg.norm(o.box_half_sizes, axis=1)])
    return c, r


def _reflect(x, c, lo, hi):
    """Position x of a point that started at c, reflected at the turning points lo ≤ c ≤ hi
    (per axis; ±inf: none): between two it is the triangle wave ``lo + min(y, 2L − y)``,
    ``y = (x − lo) mod 2L``, ``L = hi − lo``; with one, the mirror image beyond it. A turning
    point on the wrong side of c (the obstacle has left its learned range) is ignored."""
    both = np.isfinite(lo) & np.isfinite(hi) & (hi - lo > 1e-9) & (c >= lo) & (c <= hi)
    L2 = np.where(both, 2.0 * (hi - lo), 1.0)
    y = np.mod(x - np.where(both, lo, 0.0), L2)
    out = np.where(both, np.where(both, lo, 0.0) + np.minimum(y, L2 - y), x)
    out = np.where(~both & (x > hi) & (c <= hi), 2.0 * hi - x, out)
    return np.where(~both & (x < lo) & (c >= lo), 2.0 * lo - x, out)


def predicted_shift(o: Obstacles, k, t) -> np.ndarray:
    """Displacement (…, 3) (m) of obstacle(s) k after t (s), broadcast together: ``v_k t``, or
    with learned turning points the reflected motion of the obstacle's reference point c_k
    (:func:`obstacle_bounds` centre), ``reflect(c_k + v_k t) − c_k``."""
    k = np.asarray(k)
    t = np.asarray(t, dtype=float)[..., None]
    v = o.velocity[k]
    if not o.turns:
        return v * t
    c = obstacle_bounds(o)[0][k]
    lo = o.turn_lo[k] if o.turn_lo is not None else np.full_like(c, -np.inf)
    hi = o.turn_hi[k] if o.turn_hi is not None else np.full_like(c, np.inf)
    return _reflect(c + v * t, c, lo, hi) - c


def strip_clearance(points, group_centres, group_lo, group_hi, group_radius, radii,
                    obstacles: Obstacles, *, d_cap: float, d0: float, k_r: float,
                    d0_human: float | None = None, t=None) -> StripClearance:
    """Clearance and repulsion of control points (n, P, 3) of radii (P,) (see the module doc).

    group_centres (n, G, 3), group_lo/hi (G,) point index ranges, group_radius (G,) (m).
    ``d_cap ≥ max(d0, d0_human)`` is required for the forces to be exact. t: None or (n,)
    arrival times (s) at which configuration j meets the moving obstacles.
    """
    n, P, _ = points.shape
    dist = np.full((n, P), float(d_cap))
    hdist = np.full((n, P), float(d_cap))
    force = np.zeros((n, P, 3))
    pot = np.zeros((n, P))
    human = np.zeros((n, P), dtype=bool)
    N = obstacles.n
    if N == 0 or n == 0:
        return StripClearance(dist, force, pot, human, hdist, 0)
    d0v = np.full(N, float(d0))
    if d0_human is not None:
        d0v[obstacles.human] = float(d0_human)
    # broad phase: (config, group, obstacle) triples whose group bounding sphere comes within
    # d_cap of the obstacle (exact distance of the group centre to the obstacle solid)
    G = group_centres.shape[1]
    shift = t is not None and obstacles.moving
    if shift:  # (N, n·G): group centre of configuration j against obstacle k at v_k t_j
        tq = np.repeat(np.asarray(t, dtype=float), G)
        Dg = _moving_distance_matrix(group_centres.reshape(-1, 3), tq, obstacles)
    else:
        Dg = distance_matrix(group_centres.reshape(-1, 3), obstacles)  # (N, n·G)
    gap = Dg.T.reshape(n, G, N) - group_radius[None, :, None]
    jj, gg, oo = np.nonzero(gap < d_cap)
    if jj.size == 0:
        return StripClearance(dist, force, pot, human, hdist, 0)
    counts = group_hi[gg] - group_lo[gg]
    total = int(counts.sum())
    starts = jj * P + group_lo[gg]
    first = np.cumsum(counts) - counts
    flat = np.repeat(starts, counts) + (np.arange(total) - np.repeat(first, counts))
    obs = np.repeat(oo, counts)
    pf = points.reshape(-1, 3)
    if shift:
        pf = pf[flat] - predicted_shift(obstacles, obs, np.asarray(t, dtype=float)[flat // P])
        X = (pf[:, 0], pf[:, 1], pf[:, 2])
    else:
        X = (pf[flat, 0], pf[flat, 1], pf[flat, 2])
    rho = radii[flat % P]
    kinds = [(kind, lo, hi) for kind, lo, hi in kind_ranges(obstacles) if hi > lo]

    def evaluate(sel, grad):
        """distances (and gradients) of the pairs ``sel`` (None: all), kind by kind"""
        o = obs if sel is None else obs[sel]
        Xs = X if sel is None else tuple(x[sel] for x in X)
        if len(kinds) == 1:
            kind, lo, _ = kinds[0]
            dk, gk = kind_distances(kind, obstacles, Xs, o - lo, grad)
            return dk, (np.stack(gk, axis=-1) if grad else None)
        dd = np.empty(o.shape[0])
        gg_ = np.empty((o.shape[0], 3)) if grad else None
        for kind, lo, hi in kinds:
            m = np.flatnonzero((o >= lo) & (o < hi))
            if m.size == 0:
                continue
            dk, gk = kind_distances(kind, obstacles, tuple(x[m] for x in Xs), o[m] - lo, grad)
            dd[m] = dk
            if grad:
                gg_[m] = np.stack(gk, axis=-1)
        return dd, gg_

    d = evaluate(None, False)[0]
    d -= rho
    # nearest obstacle per point (clearance)
    dflat = dist.reshape(-1)
    np.minimum.at(dflat, flat, d)
    ishum = obstacles.human[obs]
    if ishum.any():
        hflat = hdist.reshape(-1)
        np.minimum.at(hflat, flat[ishum], d[ishum])
        near = d <= dflat[flat]
        human.reshape(-1)[flat[near & ishum]] = True
    # the active obstacle of each point (deepest into its influence zone): repulsion
    key = d - d0v[obs]
    cand = np.flatnonzero(key < 0.0)
    if cand.size:
        kmin = np.zeros(n * P)
        fc = flat[cand]
        np.minimum.at(kmin, fc, key[cand])
        act = cand[key[cand] <= kmin[fc]]
        act = act[np.unique(flat[act], return_index=True)[1]]  # one per point (ties)
        fa = flat[act]
        pen = -key[act]
        _, g = evaluate(act, True)
        pot.reshape(-1)[fa] = 0.5 * k_r * pen * pen
        force.reshape(-1, 3)[fa] = (k_r * pen)[:, None] * g
    return StripClearance(dist, force, pot, human, hdist, total)


def _moving_distance_matrix(x: np.ndarray, t: np.ndarray, o: Obstacles) -> np.ndarray:
    """(N, M) distances of the points x (M, 3) at times t (M,) to the obstacles where they will
    be: of ``x − s_k(t)`` to obstacle k as sensed (s_k: :func:`predicted_shift`)."""
    D = np.empty((o.n, x.shape[0]))
    X = coordinate_rows(x)
    for kind, lo, hi in kind_ranges(o):
        if hi > lo:
            s = predicted_shift(o, np.arange(lo, hi)[:, None], t[None, :])  # (n_kind, M, 3)
            Xk = tuple(X[c] - s[..., c] for c in range(3))
            D[lo:hi] = kind_distances(kind, o, Xk, None, False)[0]
    return D
