"""Planning in space-time: a holonomic base's way through moving obstacles as predicted, with
waits — a path *and* its schedule.

The base moves on a grid of its floor coordinates (x, y) (cell ``h`` m; its yaw and the arm held
at the start's), in layers of time ``t_k = k Δt`` (s from now): in one layer it moves to any cell
within ``v Δt`` (its speed v, m/s) or stays. Cell c is *free* at layer k when every control sphere
of the robot's protective hull, the base on c, is at least ``margin + h/√2`` (m) from every
obstacle where the obstacle will be at ``t_k`` (``h/√2``: the rounding of an obstacle's predicted
position to the grid) — still obstacles (walls) checked once; a moving one's predicted position
from :func:`~opspace.strips.clearance.predicted_shift` (its motion reflected at its learned
turning points; an obstacle whose turning points are not learned on an axis it moves along is
believed only ``trust`` s ahead and held where it will be then). The hull moves with the base by
a translation, so the set of base positions too close to one obstacle is one window of cells,
computed once per plan and placed where the obstacle will be at each layer; a cell counts free at
layer k only if it is free at layers k − 1 … k + 1 (the robot's tracking lag, the layer's width).

The reachable cells are propagated layer by layer (breadth first in time); the first layer that
holds the goal's cell is the earliest arrival. Backwards from there each step goes to the
reachable predecessor nearest the start: the robot waits early (in the pocket it is in, not among
the obstacles) and then drives. When the goal is not reached within the horizon, the path leads
to the reachable cell of the last layer nearest the goal (a safe pocket on the way), and the
executor plans again as it goes.

Clearance between layers: the distance of a control sphere to a (convex) obstacle changes at most
at the relative speed ``v + v_o`` (m/s), so along the timed path it is at least
``margin − (v + v_o) Δt / 2`` at every time after the first layer (``margin`` at the layers).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from opspace._validate import number
from opspace.errors import ConfigError
from opspace.strips.clearance import obstacle_bounds, predicted_shift
from opspace.strips.geometry import Obstacles, distance_matrix, kind_ranges
from opspace.strips.timing import believed, subset

__all__ = ["TimedPath", "SpaceTimePlanner"]


@dataclass(frozen=True)
class TimedPath:
    """Configurations ``Q`` (m, nq) at ``times`` (m,) (s from the plan's start, increasing; equal
    consecutive configurations are waits); ``reached``: it ends at the goal."""

    times: np.ndarray
    Q: np.ndarray
    reached: bool

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(q (nq,), q̇ (nq,))`` at ``t`` (s from the plan's start): linear between the
        configurations, held before the first and after the last (q̇ = 0)."""
        T = self.times
        if t <= T[0] or t >= T[-1]:
            return (self.Q[0] if t <= T[0] else self.Q[-1]).copy(), np.zeros(self.Q.shape[1])
        k = int(np.searchsorted(T, t, side="right")) - 1
        qd = (self.Q[k + 1] - self.Q[k]) / (T[k + 1] - T[k])
        return self.Q[k] + (t - T[k]) * qd, qd

    @property
    def waits(self) -> float:
        """Total time (s) spent standing."""
        same = np.all(np.abs(np.diff(self.Q, axis=0)) < 1e-12, axis=1)
        return float(np.diff(self.times)[same].sum())


class SpaceTimePlanner:
    """Earliest arrival in (x, y, t) (see the module doc).

    Args:
        kin: the robot's batched kinematics (its protective hull).
        lower, upper: (2,) corners of the floor area the base may use (m).
        speed: the base's speed v (m/s).
        cell: grid cell h (m). dt: layer Δt (s). horizon: layers up to this (s).
        margin: clearance kept at the layers (m; ``d_min_human`` from people, if larger).
        trust: an obstacle whose turning points are not learned is believed this far ahead (s).
    """

    def __init__(self, kin, lower, upper, *, speed: float, cell: float = 0.05, dt: float = 0.25,
                 horizon: float = 30.0, margin: float = 0.15, trust: float = 4.0,
                 d_min_human: float = 0.25):
        self.kin = kin
        self.lower = np.asarray(lower, float).reshape(2)
        self.upper = np.asarray(upper, float).reshape(2)
        if not np.all(np.isfinite(self.lower)) or not np.all(self.upper > self.lower):
            raise ConfigError(f"SpaceTimePlanner needs finite bounds lower < upper, got "
                              f"{lower!r}, {upper!r}")
        self.speed = number(speed, "SpaceTimePlanner speed", 0.0, lo_open=True)
        self.cell = number(cell, "SpaceTimePlanner cell", 0.0, lo_open=True)
        self.dt = number(dt, "SpaceTimePlanner dt", 0.0, lo_open=True)
        self.horizon = number(horizon, "SpaceTimePlanner horizon", 0.0, lo_open=True)
        self.margin = number(margin, "SpaceTimePlanner margin", 0.0)
        self.trust = number(trust, "SpaceTimePlanner trust", 0.0)
        self.d_min_human = number(d_min_human, "SpaceTimePlanner d_min_human", 0.0)
        self.shape = tuple(int(n) for n in np.floor((self.upper - self.lower) / self.cell) + 1)
        r = self.speed * self.dt / self.cell + 1e-9  # moves of one layer, in cells
        w = int(np.floor(r))
        ij = np.array([(i, j) for i in range(-w, w + 1) for j in range(-w, w + 1)
                       if i * i + j * j <= r * r])
        self.moves = ij[np.argsort(np.abs(ij).sum(axis=1), kind="stable")]  # (0, 0) first
        self._rows = _disk_rows(self.moves)
        self._cache: dict = {}  # blocked cells of the still obstacles and windows, by geometry

    # ------------------------------------------------------------------ occupancy
    def _cells(self, xy) -> np.ndarray:
        c = np.rint((np.asarray(xy, float) - self.lower) / self.cell).astype(int)
        return np.clip(c, 0, np.array(self.shape) - 1)

    def _blocked(self, pts0, obstacles: Obstacles, base_xy, margin: float) -> np.ndarray:
        """(K,) bool: the base at ``base_xy`` (K, 2) puts a control sphere closer than
        ``margin`` (``d_min_human`` from people) + the rounding to one of ``obstacles``.

        Broad phase: every control sphere is within ``R = max_p (|p_p| + ρ_p)`` of the base
        point (the hull ``pts0`` about it), and a signed distance changes at most as fast as
        the point moves, so a base point farther than ``R + need`` (+ 1 µm) from an obstacle
        keeps every sphere clear of it: each obstacle is evaluated at the other base positions
        only."""
        need = np.where(obstacles.human, max(margin, self.d_min_human), margin)
        need = need + self.cell / np.sqrt(2.0)
        base = np.c_[base_xy, np.zeros(len(base_xy))]  # (K, 3)
        reach = float(np.max(np.linalg.norm(pts0, axis=1) + self.kin.radii))
        near = distance_matrix(base, obstacles) < need[:, None] + reach + 1e-6  # (N, K)
        out = np.zeros(len(base_xy), dtype=bool)
        for j in range(obstacles.n):
            cand = np.flatnonzero(near[j])
            if cand.size == 0:
                continue
            one = np.zeros(obstacles.n, dtype=bool)
            one[j] = True
            X = pts0[None] + base[cand][:, None, :]  # (k, P, 3)
            D = distance_matrix(X.reshape(-1, 3), subset(obstacles, one)).reshape(X.shape[:2])
            D -= self.kin.radii
            out[cand] |= D.min(axis=1) < need[j]
        return out

    def free(self, q_start, obstacles: Obstacles, margin: float | None = None) -> np.ndarray:
        """(T + 1, nx, ny) bool: cell free at layer k (see the module doc), the yaw and arm of
        ``q_start``, ``margin`` (m; default the planner's)."""
        margin = self.margin if margin is None else float(margin)
        q0 = np.asarray(q_start, float).copy()
        q0[:2] = 0.0
        pts0 = self.kin.points(q0[None])[0]  # (P, 3): the hull, the base at the origin
        nx, ny = self.shape
        T = int(np.ceil(self.horizon / self.dt))
        occ = np.zeros((nx, ny), dtype=bool)  # by the still obstacles, at every layer
        gx, gy = np.meshgrid(self.lower[0] + self.cell * np.arange(nx),
                             self.lower[1] + self.cell * np.arange(ny), indexing="ij")
        still = ~np.any(obstacles.velocity != 0.0, axis=1)
        if still.any():
            so = subset(obstacles, still)
            occ = self._cached(("still", margin, pts0.tobytes(), _geometry_key(so)),
                               lambda: self._blocked(pts0, so, np.c_[gx.ravel(), gy.ravel()],
                                                     margin).reshape(nx, ny))
        if still.all():
            return np.broadcast_to(~occ, (T + 1, nx, ny)).copy()
        moving = subset(obstacles, ~still)
        known = believed(moving)
        t = self.dt * np.arange(T + 1)
        c, r = obstacle_bounds(moving)
        reach = float(np.max(np.linalg.norm(pts0[:, :2], axis=1) + self.kin.radii))
        dyn = np.zeros((T + 1, nx, ny), dtype=bool)
        for n in range(moving.n):
            need = max(margin, self.d_min_human) if moving.human[n] else margin
            w = int(np.ceil((r[n] + reach + need) / self.cell)) + 1
            # the window depends on the obstacle's shape about its centre, not on where it is
            win = self._cached(("window", margin, pts0.tobytes(), w, _shape_about(moving, n, c[n])),
                               lambda n=n, w=w: self._window(pts0, moving, n, c[n], w, margin))
            te = t if known[n] else np.minimum(t, self.trust)
            centre = self._cells_unclipped(c[n, :2] + predicted_shift(moving, n, te)[:, :2])
            # once per run of layers with the obstacle on the same cell (held beyond ``trust``)
            starts = np.r_[0, 1 + np.flatnonzero(np.any(np.diff(centre, axis=0) != 0, axis=1))]
            for a, b in zip(starts, np.r_[starts[1:], T + 1], strict=True):
                _paste(dyn[a:b], win, centre[a] - w)
        # free at k only if free at k − 1 … k + 1
        dil = dyn.copy()
        dil[1:] |= dyn[:-1]
        dil[:-1] |= dyn[1:]
        dil |= occ
        return np.logical_not(dil, out=dil)

    def still_free(self, path: TimedPath, t0: float) -> bool:
        """The rest of ``path`` from ``t0`` (s on it), at every layer, on cells free in the
        grid of the last plan (which started now)."""
        free = getattr(self, "last_free", None)
        if free is None:
            return False
        ks = np.arange(free.shape[0])
        t = t0 + self.dt * ks
        keep = t <= path.times[-1] + self.dt
        c = self._cells(np.array([path.at(ti)[0][:2] for ti in t[keep]]))
        return bool(np.all(free[ks[keep][1:], c[1:, 0], c[1:, 1]]))

    def _window(self, pts0, moving: Obstacles, n: int, centre, w: int, margin: float):
        """(2w + 1, 2w + 1) bool: the base offsets (cells, −w … w each way) from the centre of
        the moving obstacle ``n`` that put the hull ``pts0`` too close to it."""
        one = np.zeros(moving.n, dtype=bool)
        one[n] = True
        o = self.cell * np.arange(-w, w + 1)
        ox, oy = np.meshgrid(o, o, indexing="ij")
        rel = _translated(subset(moving, one), -centre)
        return self._blocked(pts0, rel, np.c_[ox.ravel(), oy.ravel()], margin).reshape(
            2 * w + 1, 2 * w + 1)

    def _cached(self, key, compute):
        """``compute()`` once per ``key`` (kind, margin, hull, obstacle geometry: the still
        obstacles and each moving obstacle's shape about its centre rarely change between
        plans)."""
        if key not in self._cache:
            if len(self._cache) > 256:
                self._cache.clear()
            self._cache[key] = compute()
        return self._cache[key]

    def _cells_unclipped(self, xy) -> np.ndarray:
        return np.rint((np.asarray(xy, float) - self.lower) / self.cell).astype(int)

    # ------------------------------------------------------------------ the search
    def plan(self, q_start, q_goal, obstacles: Obstacles) -> TimedPath | None:
        """The earliest timed path from ``q_start`` to ``q_goal`` (nq,) through the obstacles
        as predicted (or towards the goal, ``reached`` False), keeping ``margin``; where the
        robot cannot keep it even for the first layer (an obstacle closer than predicted),
        half of it, then none (the way out); None when not even that."""
        for m in (self.margin, 0.5 * self.margin, 0.0):
            path = self._plan(q_start, q_goal, obstacles, m)
            if path is not None:
                return path
        return None

    def _plan(self, q_start, q_goal, obstacles: Obstacles, margin: float) -> TimedPath | None:
        qs, qg = np.asarray(q_start, float), np.asarray(q_goal, float)
        free = self.free(qs, obstacles, margin)
        self.last_free = free
        T = free.shape[0] - 1
        s, g = self._cells(qs[:2]), self._cells(qg[:2])
        R = np.zeros_like(free)
        R[0, s[0], s[1]] = True
        end, reached = 0, bool(np.all(s == g))
        w = int(np.abs(self.moves).max())  # cells one layer's move reaches
        for k in range(1, T + 1):
            if reached:
                break
            # within k moves of the start: only that box of layer k can be reached
            x0, y0 = np.maximum(s - k * w, 0)
            x1, y1 = np.minimum(s + k * w + 1, self.shape)
            R[k, x0:x1, y0:y1] = _dilate(R[k - 1, x0:x1, y0:y1], self._rows) \
                & free[k, x0:x1, y0:y1]
            if not R[k].any():
                break
            end = k
            reached = bool(R[k, g[0], g[1]])
        if end == 0 and not reached:
            return None
        if reached:
            cur = g
        else:  # the reachable cell of the last layer nearest the goal
            ii, jj = np.nonzero(R[end])
            d = (ii - g[0]) ** 2 + (jj - g[1]) ** 2
            k = int(np.argmin(d))
            cur = np.array([ii[k], jj[k]])
        cells = [cur]
        nx, ny = self.shape
        for k in range(end, 0, -1):  # to the reachable predecessor nearest the start
            nb = cur - self.moves
            ok = (nb[:, 0] >= 0) & (nb[:, 0] < nx) & (nb[:, 1] >= 0) & (nb[:, 1] < ny)
            nb = nb[ok]
            nb = nb[R[k - 1, nb[:, 0], nb[:, 1]]]
            d = ((nb - s) ** 2).sum(axis=1)
            cur = nb[int(np.argmin(d))]
            cells.append(cur)
        cells = np.array(cells[::-1])
        xy = self.lower + self.cell * cells
        xy[0] = qs[:2]
        Q = np.repeat(qs[None], len(cells), axis=0)
        Q[:, :2] = xy
        if reached:
            Q[-1] = qg
        return TimedPath(self.dt * np.arange(len(cells)), Q, reached)


def _geometry_key(o: Obstacles) -> tuple:
    """The obstacles' geometry (and people's tags), rounded to 1 µm, as bytes: a cache key."""
    return tuple(np.round(np.asarray(a, float), 6).tobytes() for a in (
        o.sphere_centres, o.sphere_radii, o.capsule_a, o.capsule_b, o.capsule_radii,
        o.box_centres, o.box_rotations, o.box_half_sizes, o.human))


def _shape_about(o: Obstacles, n: int, c) -> tuple:
    """Obstacle ``n``'s shape about the point ``c`` (3,) — its kind, offsets from c, sizes,
    rotation and people's tag, rounded to 1 µm — as bytes: what its blocked window depends on
    (a cache key read from its own rows, no obstacle built)."""
    (_, _, s1), (_, _, c1), _ = kind_ranges(o)
    if n < s1:
        rows = ("sphere", o.sphere_centres[n] - c, o.sphere_radii[n])
    elif n < c1:
        i = n - s1
        rows = ("capsule", o.capsule_a[i] - c, o.capsule_b[i] - c, o.capsule_radii[i])
    else:
        i = n - c1
        rows = ("box", o.box_centres[i] - c, o.box_rotations[i], o.box_half_sizes[i])
    return (rows[0], bool(o.human[n]),
            *(np.round(np.asarray(a, float), 6).tobytes() for a in rows[1:]))


def _translated(o: Obstacles, d) -> Obstacles:
    """The obstacles moved by ``d`` (3,) m (finite: checked obstacles stay checked)."""
    d = np.asarray(d, float)
    return Obstacles.trusted(
        o.sphere_centres + d, o.sphere_radii, o.capsule_a + d, o.capsule_b + d, o.capsule_radii,
        o.box_centres + d, o.box_rotations, o.box_half_sizes, o.human, o.velocity)


def _disk_rows(moves: np.ndarray) -> dict[int, int]:
    """The moves (m, 2) of a disk row by row: ``{i: h_i}``, the moves ``(i, j)`` of row i being
    ``|j| ≤ h_i``."""
    rows: dict[int, int] = {}
    for i, j in moves.tolist():
        rows[i] = max(rows.get(i, 0), abs(j))
    return rows


def _dilate(A: np.ndarray, rows: dict[int, int]) -> np.ndarray:
    """Cells within one move of a True cell of A (2-D bool), the moves a disk's given by its
    rows (:func:`_disk_rows`): over the rows i, A dilated by ``h_i`` along y, shifted by i along
    x (two passes of one shift each, not one per move)."""
    nx, ny = A.shape
    along_y = [A]  # along_y[h]: A dilated by h along y
    for h in range(1, max(rows.values()) + 1):
        d = along_y[-1].copy()
        if h < ny:
            d[:, h:] |= A[:, :ny - h]
            d[:, :ny - h] |= A[:, h:]
        along_y.append(d)
    out = along_y[rows[0]].copy()
    for i, h in rows.items():
        if 0 < i < nx:
            out[i:] |= along_y[h][:nx - i]
        elif -nx < i < 0:
            out[:nx + i] |= along_y[h][-i:]
    return out


def _paste(grid: np.ndarray, win: np.ndarray, corner) -> None:
    """``grid[..., corner + (i, j)] |= win[i, j]`` where inside the grid (2-D, or layers of it
    (L, nx, ny): each layer)."""
    nx, ny = grid.shape[-2:]
    x0, y0 = int(corner[0]), int(corner[1])
    a0, b0 = max(x0, 0), max(y0, 0)
    a1, b1 = min(x0 + win.shape[0], nx), min(y0 + win.shape[1], ny)
    if a1 <= a0 or b1 <= b0:
        return
    grid[..., a0:a1, b0:b1] |= win[a0 - x0:a1 - x0, b0 - y0:b1 - y0]
