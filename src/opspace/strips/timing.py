"""When to go: a path timed against the obstacles' predicted motion (path–velocity
decomposition, Kant & Zucker, IJRR 1986) — the robot waits in a free pocket for a gap instead of
driving into the next crossing.

The path (the strip's configurations, or a planner's) is sampled every ``ds = v Δt`` (m) of its
fastest control point's arc length: node i at ``s_i = i ds``; layer k is the time ``t_k = k Δt``
(s) from now. Node i is *free* at layer k when every control sphere of its configuration is at
least ``margin`` (m) from every obstacle where the obstacle will be at ``t_k``
(:func:`~opspace.strips.clearance.predicted_shift`: reflected at its learned turning points); an
obstacle whose turning points are not both learned on an axis it moves along is believed only
``trust`` s ahead and held where it will be then. To absorb the robot's start-up lag after a wait
(``v / a`` s) and the layer's width, node i counts as free at layer k only if it is free at
layers k − 1 … k + ``lag_layers``.

The robot moves one node per layer (its nominal speed v) or waits where it is; the set of nodes
it can be at after k layers is propagated layer by layer (breadth first in time), so the first
layer that holds the last node is the earliest arrival. Its history, waiting as early as
possible (at the pocket the robot is in rather than among the obstacles), is the
:class:`Schedule`: where to wait and until when.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from opspace.strips.clearance import obstacle_bounds, predicted_shift
from opspace.strips.geometry import Obstacles, distance_matrix, kind_ranges

__all__ = ["Schedule", "sample_path", "free_grid", "earliest_schedule", "time_path", "believed", "subset"]


@dataclass(frozen=True)
class Schedule:
    """A timed path: ``arrival`` (s from now) at its end; ``waits``: (s (m) along the path where
    the robot waits, release time (s from now)), in path order; ``length``: the path's length
    (m, fastest control point)."""

    arrival: float
    waits: tuple
    length: float


def sample_path(kin, Q, ds: float) -> tuple[np.ndarray, np.ndarray]:
    """Configurations every ``ds`` (m) of the fastest control point's arc length along the
    piecewise-linear path Q (n, nq), and the path's end: ``(nodes (M, nq), s (M,))``."""
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    if Q.shape[0] < 2:
        return Q.copy(), np.zeros(1)
    seg = np.linalg.norm(np.diff(kin.points(Q), axis=0), axis=2).max(axis=1)
    S = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.arange(0.0, S[-1], ds)
    s = np.append(s, S[-1]) if S[-1] - s[-1] > 1e-9 else s
    nodes = np.stack([np.interp(s, S, Q[:, c]) for c in range(Q.shape[1])], axis=1)
    return nodes, s


def believed(o: Obstacles, v_moving: float = 0.02) -> np.ndarray:
    """(N,) bool: obstacles whose motion is known beyond a straight line: turning points on both
    sides of every axis it moves along (faster than ``v_moving`` m/s)."""
    moves = np.abs(o.velocity) > v_moving
    lo = o.turn_lo if o.turn_lo is not None else np.full_like(o.velocity, -np.inf)
    hi = o.turn_hi if o.turn_hi is not None else np.full_like(o.velocity, np.inf)
    return np.all(~moves | (np.isfinite(lo) & np.isfinite(hi)), axis=1)


def subset(o: Obstacles, mask: np.ndarray) -> Obstacles:
    """The obstacles ``mask`` (N,) selects, in the same order (rows of checked obstacles: not
    checked again)."""
    (_, s0, s1), (_, _, c1), (_, _, b1) = kind_ranges(o)
    ms, mc, mb = mask[s0:s1], mask[s1:c1], mask[c1:b1]
    return Obstacles.trusted(
        o.sphere_centres[ms], o.sphere_radii[ms], o.capsule_a[mc], o.capsule_b[mc],
        o.capsule_radii[mc], o.box_centres[mb], o.box_rotations[mb], o.box_half_sizes[mb],
        o.human[mask], o.velocity[mask], None if o.turn_lo is None else o.turn_lo[mask],
        None if o.turn_hi is None else o.turn_hi[mask])


def free_grid(strip, nodes, obstacles: Obstacles, times, margin: float,
              trust: float) -> np.ndarray:
    """(M, T) bool: node i free of the obstacles where they will be at ``times[k]`` (s), every
    control sphere at least ``margin`` (m) away (``strip.free_states``). Obstacles standing still
    are checked once per node; each moving one (at ``min(t, trust)`` if its turning points are
    not learned) only at the (node, time) pairs where a bounding sphere of the robot's point
    groups comes within ``margin`` of its bounding sphere there, by the distance of the control
    points moved back by its displacement to it as sensed (a translation: the same distance)."""
    times = np.asarray(times, dtype=float)
    st = strip.kin.forward(nodes)
    M, T = nodes.shape[0], times.size
    free = np.ones((M, T), dtype=bool)
    if obstacles.n == 0:
        return free
    still = ~np.any(obstacles.velocity != 0.0, axis=1)
    if still.any():
        free &= strip.free_states(st, subset(obstacles, still), margin)[:, None]
    if still.all():
        return free
    moving = subset(obstacles, ~still)
    known = believed(moving)
    te = np.where(known[:, None], times[None, :], np.minimum(times, trust)[None, :])  # (N, T)
    c0, r = obstacle_bounds(moving)
    c = c0[:, None, :] + predicted_shift(moving, np.arange(moving.n)[:, None], te)  # (N, T, 3)
    g, rg = st.group_centres, strip.kin.group_radius  # (M, G, 3), (G,)
    radii = strip.kin.radii
    for n in range(moving.n):
        # broad phase: (M, G, T) gaps of the group spheres to obstacle n's bounding sphere
        gap = np.linalg.norm(g[:, :, None, :] - c[n][None, None], axis=3) - rg[None, :, None]
        i, k = np.nonzero(np.any(gap < r[n] + margin, axis=1) & free)
        if i.size == 0:
            continue
        # exact: the control points moved back by the obstacle's displacement, against it as sensed
        one = np.zeros(moving.n, dtype=bool)
        one[n] = True
        on = subset(moving, one)
        shift = c[n, k] - c0[n]  # (C, 3) its displacement from now to t_k
        x = st.points[i] - shift[:, None, :]  # (C, P, 3)
        d = distance_matrix(x.reshape(-1, 3), on)[0].reshape(x.shape[:2]) - radii
        need = max(margin, strip.params.d_min_human) if on.human[0] else margin
        free[i, k] = d.min(axis=1) >= need
    return free


def earliest_schedule(free: np.ndarray, ds: float, dt: float, s=None,
                      lag_layers: int = 2) -> Schedule | None:
    """The earliest arrival through the free grid (M nodes, T layers; see the module doc), or
    None when the last node is not reached within the T layers. ``s`` (M,): the nodes' arc
    lengths (default ``i ds``)."""
    M, T = free.shape
    s = np.arange(M) * ds if s is None else np.asarray(s, float)
    F = free.copy()  # dilated in time: free from k − 1 to k + lag_layers
    for sh in range(1, lag_layers + 1):
        F[:, :-sh] &= free[:, sh:]
    F[:, 1:] &= free[:, :-1]
    if not F[0, 0]:
        return None
    R = np.zeros((T, M), dtype=bool)
    R[0, 0] = True
    end = None
    for k in range(T - 1):
        nxt = R[k] & F[:, k + 1]
        nxt[1:] |= R[k, :-1] & F[1:, k + 1]
        R[k + 1] = nxt
        if nxt[M - 1]:
            end = k + 1
            break
        if not nxt.any():
            return None
    if end is None:
        return None
    # back from the end: move whenever the previous node was reachable (waits come first)
    node = np.zeros(end + 1, dtype=int)
    i = M - 1
    node[end] = i
    for k in range(end, 0, -1):
        if i > 0 and R[k - 1, i - 1]:
            i -= 1
        node[k - 1] = i
    waits = []
    k = 0
    while k < end:
        if node[k + 1] == node[k]:
            j = k
            while j < end and node[j + 1] == node[j]:
                j += 1
            waits.append((float(s[node[k]]), j * dt))
            k = j
        else:
            k += 1
    return Schedule(end * dt, tuple(waits), float(s[-1]))


def time_path(strip, Q, obstacles: Obstacles, *, speed: float, dt: float = 0.25,
              horizon: float = 24.0, margin: float = 0.15, trust: float = 4.0,
              lag_layers: int = 2) -> Schedule | None:
    """The earliest :class:`Schedule` of the path Q (n, nq) at ``speed`` (m/s) through the
    obstacles as predicted, layers of ``dt`` (s) up to ``horizon`` (s); None: none found."""
    ds = speed * dt
    nodes, s = sample_path(strip.kin, Q, ds)
    times = np.arange(int(np.ceil(horizon / dt)) + 1) * dt
    free = free_grid(strip, nodes, obstacles, times, margin, trust)
    # the last sample may be shorter than ds: it is reached in one layer all the same
    return earliest_schedule(free, ds, dt, s=s, lag_layers=lag_layers)
