"""Global planning interface of the elastic strip, with one simple planner (RRT-Connect).

The strip asks for a path when it cannot keep a connected tunnel. A planner is any object with

``plan(q_start, q_goal, is_free) → (m, nq) array | None``

where ``is_free(Q (K, nq)) → (K,) bool`` tells which configurations are collision-free (the strip
provides it from its protective hull and the perceived obstacles, vectorised over K).

:class:`RRTConnect` (Kuffner & LaValle, ICRA 2000) grows two trees in the configuration space of the
*active* coordinates (e.g. the base x, y, yaw of a mobile manipulator, the arm held), connecting
them greedily; edges are checked at ``resolution`` by one batched ``is_free`` call; the path is
then shortened greedily (each kept node jumps to the farthest node in direct sight) and by random
shortcuts. Deterministic for a given ``seed``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from opspace._validate import number
from opspace.errors import ConfigError

__all__ = ["GlobalPlanner", "RRTConnect", "straight_line", "waypoint_path"]


class GlobalPlanner(Protocol):
    def plan(self, q_start: np.ndarray, q_goal: np.ndarray,
             is_free: Callable[[np.ndarray], np.ndarray]) -> np.ndarray | None: ...


def straight_line(q_start, q_goal) -> np.ndarray:
    """The straight-line plan (2, nq)."""
    return np.array([np.asarray(q_start, float), np.asarray(q_goal, float)])


def waypoint_path(waypoints) -> np.ndarray:
    """A waypoint list as a plan (m, nq)."""
    W = np.asarray(waypoints, float)
    if W.ndim != 2 or W.shape[0] < 2:
        raise ConfigError(f"a waypoint path needs at least 2 configurations, got {W.shape}")
    return W


class RRTConnect:
    """RRT-Connect in the active coordinates.

    Args:
        lower, upper: (nq,) sampling bounds of the configuration (inactive coordinates ignored).
        active: (nq,) bool, the coordinates planned (others kept at the start's values).
        step: tree extension step (in the scaled active coordinates, see ``scale``).
        resolution: edge-check spacing (same units).
        scale: (nq,) weights of the coordinates in distances (e.g. 0.3 m/rad for a yaw).
        max_iterations: tree extensions before giving up.
        shortcut_iterations: random shortcut attempts on the found path.
        seed: random seed.
    """

    def __init__(self, lower, upper, active=None, *, step: float = 0.3, resolution: float = 0.05,
                 scale=None, max_iterations: int = 3000, shortcut_iterations: int = 100,
                 seed: int = 0):
        self.lower = np.asarray(lower, float)
        self.upper = np.asarray(upper, float)
        nq = self.lower.shape[0]
        self.active = np.ones(nq, bool) if active is None else np.asarray(active, bool)
        self.scale = np.ones(nq) if scale is None else np.asarray(scale, float)
        if not np.all(np.isfinite(self.lower[self.active])) or \
                not np.all(np.isfinite(self.upper[self.active])):
            raise ConfigError("RRTConnect needs finite bounds on the active coordinates")
        self.step = number(step, "RRTConnect step", 0.0, lo_open=True)
        self.resolution = number(resolution, "RRTConnect resolution", 0.0, lo_open=True)
        self.max_iterations = number(max_iterations, "RRTConnect max_iterations", 1, integer=True)
        self.shortcut_iterations = number(shortcut_iterations, "RRTConnect shortcut_iterations",
                                          0, integer=True)
        number(seed, "RRTConnect seed", 0, 2**64 - 1, integer=True)
        self.rng = np.random.default_rng(seed)
        self.last_iterations = 0

    def _dist(self, a, b):
        return np.linalg.norm((a - b)[..., self.active] * self.scale[self.active], axis=-1)

    def _edge_free(self, a, b, is_free) -> bool:
        n = max(2, int(np.ceil(self._dist(a, b) / self.resolution)) + 1)
        t = np.linspace(0.0, 1.0, n)[:, None]
        return bool(np.all(is_free(a + t * (b - a))))

    def _steer(self, a, b):
        d = self._dist(a, b)
        return b.copy() if d <= self.step else a + (b - a) * (self.step / d)

    def plan(self, q_start, q_goal, is_free) -> np.ndarray | None:
        qs, qg = np.asarray(q_start, float), np.asarray(q_goal, float)
        ok = is_free(np.array([qs, qg]))
        if not (ok[0] and ok[1]):
            return None
        if self._edge_free(qs, qg, is_free):
            return np.array([qs, qg])
        trees = [([qs], [-1]), ([qg], [-1])]
        for it in range(self.max_iterations):
            self.last_iterations = it + 1
            x = qs.copy()
            x[self.active] = self.rng.uniform(self.lower[self.active], self.upper[self.active])
            a, b = trees[it % 2], trees[(it + 1) % 2]
            new = self._extend(a, x, is_free)
            if new is None:
                continue
            # connect the other tree greedily towards the new node
            reached = self._connect(b, a[0][new], is_free)
            if reached is not None and self._dist(b[0][reached], a[0][new]) < 1e-9:
                pa = self._branch(a, new)
                pb = self._branch(b, reached)
                path = pa[::-1] + pb[1:]
                if it % 2 == 1:
                    path = path[::-1]
                return self._shortcut(np.array(path), is_free)
        return None

    def _connect(self, tree, x, is_free):
        """CONNECT: extend ``tree`` from its node nearest ``x`` straight towards ``x``, ``step``
        by ``step``, until ``x`` is reached or the way is blocked — the whole line checked at
        ``resolution`` in one batched ``is_free`` call; each step whose samples are all free
        (up to the first blocked one) becomes a node. Returns the last node added (None: not
        one step)."""
        nodes, parents = tree
        i = int(np.argmin(self._dist(np.array(nodes), x)))
        a = nodes[i]
        d = float(self._dist(a, x))
        if d < 1e-12:
            return None
        m = max(2, int(np.ceil(d / self.resolution)) + 1)
        s = np.linspace(0.0, d, m)  # arc length of each sample from a
        free = is_free(a + (s / d)[:, None] * (x - a))
        blocked = np.flatnonzero(~free)
        # free up to the last sample before the first blocked one
        reach = d if blocked.size == 0 else (s[blocked[0] - 1] if blocked[0] > 0 else -1.0)
        ends = np.r_[np.arange(self.step, d, self.step), d]
        last = None
        for e in ends[ends <= reach]:
            nodes.append(a + (e / d) * (x - a))
            parents.append(i if last is None else last)
            last = len(nodes) - 1
        return last

    def _extend(self, tree, x, is_free):
        nodes, parents = tree
        N = np.array(nodes)
        i = int(np.argmin(self._dist(N, x)))
        y = self._steer(nodes[i], x)
        if self._dist(y, nodes[i]) < 1e-12 or not self._edge_free(nodes[i], y, is_free):
            return None
        nodes.append(y)
        parents.append(i)
        return len(nodes) - 1

    @staticmethod
    def _branch(tree, i):
        nodes, parents = tree
        out = []
        while i >= 0:
            out.append(nodes[i])
            i = parents[i]
        return out

    def _shortcut(self, path: np.ndarray, is_free) -> np.ndarray:
        """Greedy shortcut (from each kept node, jump to the farthest node it sees directly), then
        random shortcuts."""
        P = list(path)
        out, i = [P[0]], 0
        while i < len(P) - 1:
            j = len(P) - 1
            while j > i + 1 and not self._edge_free(P[i], P[j], is_free):
                j -= 1
            out.append(P[j])
            i = j
        P = out
        for _ in range(self.shortcut_iterations):
            if len(P) < 3:
                break
            i, j = sorted(self.rng.choice(len(P), 2, replace=False))
            if j - i < 2:
                continue
            if self._edge_free(P[i], P[j], is_free):
                P = P[:i + 1] + P[j:]
        return np.array(P)
