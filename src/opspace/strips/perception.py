"""What the robot senses of its surroundings, and what the run measures afterwards.

:class:`Perception` is the robot's obstacle sensing: it reads the poses of the scene's obstacle
and person bodies (MuJoCo mocap geoms: spheres, capsules, boxes, cylinders as capsules-with-flat-
ends approximated by their bounding capsule) and the protective hulls of *other* robots from their
link poses, and returns :class:`Obstacles` (people tagged ``human``). It never reads the state of
the robot it serves — that comes only through the robot's port. Obstacle velocities are estimated
as a tracker would, by differencing each obstacle's reference point (sphere centre, capsule
midpoint, box centre) over at least ``window`` s of simulated time. Its behaviour is learned
online: where the velocity along a world axis reverses (beyond ``v_turn`` m/s either way), the
extreme position reached is recorded as a turning point on that axis (``Obstacles.turn_lo`` /
``turn_hi``; the latest one counts), so that the strip's prediction reflects the obstacle's
motion where it was seen to turn back (at a wall, at the end of its beat).

:class:`ClearanceMonitor` measures, for the metrics, the true distance between the robot's MuJoCo
collision geoms and the obstacles' geoms (``mj_geomDistance``, with a bounding-sphere broad phase),
and counts contacts — independent of the hulls the strip uses.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from opspace._validate import all_finite
from opspace.errors import ConfigError, StateError
from opspace.strips.geometry import Obstacles
from opspace.strips.hull import ProtectiveHull, protective_hull_from_mujoco

__all__ = ["Perception", "ClearanceMonitor", "geoms_with_prefix"]

_T = mujoco.mjtGeom


def _body_name(m, b):
    return mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(b)) or ""


def geoms_with_prefix(m, prefixes: Sequence[str], collision_only: bool = True) -> np.ndarray:
    """Ids of the geoms whose body name starts with one of ``prefixes``."""
    out = []
    for g in range(m.ngeom):
        name = _body_name(m, m.geom_bodyid[g])
        if any(name.startswith(p) for p in prefixes):
            if collision_only and (m.geom_contype[g] | m.geom_conaffinity[g]) == 0:
                continue
            out.append(g)
    return np.array(out, dtype=np.intp)


class Perception:
    """Obstacles as sensed now, from the scene's obstacle/person bodies and other robots.

    Args:
        mj_model: the scene's ``MjModel``.
        other_robots: prefixes of the other robots (their hulls are built from the scene).
        obstacle_prefixes: body-name prefixes of obstacles ("obstacle", "person").
        max_overshoot: hull resolution of the other robots (m).
        window: velocity estimation baseline (s of simulated time); 0: no velocities.
        v_turn: a velocity component beyond ±v_turn (m/s) has a direction; a reversal between
            two such directions is a turn (None: no learning, no turning points).
    """

    def __init__(self, mj_model, *, other_robots: Sequence[str] = (),
                 obstacle_prefixes: Sequence[str] = ("obstacle", "person"),
                 max_overshoot: float = 0.05, window: float = 0.05,
                 v_turn: float | None = 0.05):
        m = mj_model
        self.m = m
        self.window = float(window)
        self.v_turn = None if v_turn is None else float(v_turn)
        self._turns: tuple | None = None  # (direction, extreme, turn_lo, turn_hi), each (N, 3)
        self._ref: tuple[float, np.ndarray] | None = None  # (time, reference points) last sample
        self._vel: np.ndarray | None = None
        self._last: Obstacles | None = None  # the last sensing (its capsules' derived geometry)
        self.hulls: list[ProtectiveHull] = [
            protective_hull_from_mujoco(m, prefix=p, max_overshoot=max_overshoot)
            for p in other_robots]
        gs = geoms_with_prefix(m, obstacle_prefixes)
        self.sph, self.cap, self.box = [], [], []
        self.names = []
        for g in gs:
            t = int(m.geom_type[g])
            hum = _body_name(m, m.geom_bodyid[g]).startswith("person")
            if t == _T.mjGEOM_SPHERE:
                self.sph.append((g, hum))
            elif t in (_T.mjGEOM_CAPSULE, _T.mjGEOM_CYLINDER):
                self.cap.append((g, hum))
            else:
                self.box.append((g, hum))
            self.names.append(_body_name(m, m.geom_bodyid[g]))
        self._sg = np.array([g for g, _ in self.sph], dtype=np.intp)
        self._cg = np.array([g for g, _ in self.cap], dtype=np.intp)
        self._bg = np.array([g for g, _ in self.box], dtype=np.intp)
        n_hull = sum(h.n_spheres for h in self.hulls)
        self.human = np.concatenate([
            np.zeros(n_hull, bool),
            np.array([h for _, h in self.sph], bool),
            np.array([h for _, h in self.cap], bool),
            np.array([h for _, h in self.box], bool)])
        # the obstacles' sizes (m), constant: sphere radii (other robots' hulls first), capsule
        # radii, box half sizes
        self._sr = np.concatenate([h.radii for h in self.hulls] + [m.geom_size[self._sg, 0]])
        self._cr = m.geom_size[self._cg, 0].copy()
        self._bh = m.geom_size[self._bg].copy()
        for a in (self._sr, self._cr, self._bh):
            if not (all_finite(a) and np.all(a >= 0.0)):
                raise ConfigError("Perception: obstacle sizes must be finite and >= 0")

    def __call__(self, d) -> Obstacles:
        """Obstacles at the current MuJoCo data ``d`` (after ``mj_forward``/``mj_step``)."""
        m = self.m
        cs = [h.world_centres_mujoco(d) for h in self.hulls]
        sc = np.concatenate(cs + [d.geom_xpos[self._sg]])
        kw = {}
        if self._cg.size:  # a cylinder as the capsule of its radius on its axis: conservative
            c = d.geom_xpos[self._cg]  # by the caps (≤ r)
            ax = d.geom_xmat[self._cg].reshape(-1, 3, 3)[:, :, 2]
            h = m.geom_size[self._cg, 1][:, None]
            kw.update(capsule_a=c - h * ax, capsule_b=c + h * ax)
        else:
            kw.update(capsule_a=np.zeros((0, 3)), capsule_b=np.zeros((0, 3)))
        bc = d.geom_xpos[self._bg]
        if not (all_finite(sc) and all_finite(kw["capsule_a"]) and all_finite(kw["capsule_b"])
                and all_finite(bc)):
            raise StateError("Perception: the sensed obstacle poses are not finite")
        vel = self._velocity(d.time, sc, kw["capsule_a"], kw["capsule_b"], bc)
        if vel is None:
            vel = np.zeros((self.human.size, 3))
        turns = self._turns is not None and self.window > 0
        self._last = Obstacles.trusted(
            sc, self._sr, kw["capsule_a"], kw["capsule_b"], self._cr, bc,
            d.geom_xmat[self._bg].reshape(-1, 3, 3), self._bh, self.human, vel,
            self._turns[2] if turns else None, self._turns[3] if turns else None,
            like=self._last)  # (people walk upright: their capsules' geometry is the last one's)
        return self._last

    def _velocity(self, t: float, sc, ca, cb, bc) -> np.ndarray | None:
        """Finite-difference velocity (N, 3) of the obstacles' reference points (m/s): sphere
        centres ``sc``, capsule midpoints of ``ca``–``cb``, box centres ``bc``."""
        if self.window <= 0:
            return None
        x = np.concatenate([sc, 0.5 * (ca + cb), bc]) if ca.shape[0] else \
            np.concatenate([sc, bc])
        if self._ref is None or self._ref[1].shape != x.shape or t < self._ref[0]:
            self._ref, self._vel = (t, x.copy()), np.zeros_like(x)
            self._turns = None
        elif t - self._ref[0] >= self.window:
            self._vel = (x - self._ref[1]) / (t - self._ref[0])
            self._ref = (t, x.copy())
            if self.v_turn is not None:
                self._learn_turns(x, self._vel)
        return self._vel

    def _learn_turns(self, x: np.ndarray, v: np.ndarray) -> None:
        """Per obstacle and axis: the direction of motion (±1, 0 before any), the extreme
        position reached along it since it began; a reversal records that extreme as a turning
        point (a new one that would cross the other is kept, the other forgotten)."""
        if self._turns is None:
            z = np.zeros_like(x)
            self._turns = (z, x.copy(), np.full_like(x, -np.inf), np.full_like(x, np.inf))
        dirn, ext, lo, hi = (a.copy() for a in self._turns)
        ext = np.where(dirn > 0, np.maximum(ext, x), np.where(dirn < 0, np.minimum(ext, x), x))
        sgn = np.where(v > self.v_turn, 1.0, np.where(v < -self.v_turn, -1.0, 0.0))
        down = (dirn > 0) & (sgn < 0)
        up = (dirn < 0) & (sgn > 0)
        hi = np.where(down, ext, hi)
        lo = np.where(down & (lo > hi), -np.inf, lo)
        lo = np.where(up, ext, lo)
        hi = np.where(up & (hi < lo), np.inf, hi)
        new = (sgn != 0.0) & (sgn != dirn)
        self._turns = (np.where(new, sgn, dirn), np.where(new, x, ext), lo, hi)


class ClearanceMonitor:
    """True robot–obstacle distance from MuJoCo geometry, and robot–obstacle contacts.

    Args:
        mj_model: scene model. robot: body-name prefix of the robot ("platform1/").
        obstacles: body-name prefixes of what counts as an obstacle (other robots' prefixes,
            "obstacle", "person").
        distmax: distances beyond this are reported as ``distmax`` (m).
    """

    def __init__(self, mj_model, robot: str, obstacles: Sequence[str], distmax: float = 2.0):
        self.m = mj_model
        self.rg = geoms_with_prefix(mj_model, [robot])
        self.og = geoms_with_prefix(mj_model, list(obstacles))
        self.distmax = float(distmax)
        self._rset = set(self.rg.tolist())
        self._oset = set(self.og.tolist())
        self._rmask = np.zeros(mj_model.ngeom, bool)
        self._rmask[self.rg] = True
        self._omask = np.zeros(mj_model.ngeom, bool)
        self._omask[self.og] = True
        self.rb = mj_model.geom_rbound[self.rg]
        self.ob = mj_model.geom_rbound[self.og]

    def distance(self, d) -> float:
        """Smallest signed distance (m) between robot and obstacle geoms, ≤ ``distmax``."""
        pr, po = d.geom_xpos[self.rg], d.geom_xpos[self.og]
        lb = np.linalg.norm(pr[:, None] - po[None], axis=2) - self.rb[:, None] - self.ob[None]
        best = self.distmax
        ii, jj = np.nonzero(lb < best)
        order = np.argsort(lb[ii, jj])
        for k in order:
            i, j = ii[k], jj[k]
            if lb[i, j] >= best:
                break
            dist = mujoco.mj_geomDistance(self.m, d, int(self.rg[i]), int(self.og[j]), best, None)
            best = min(best, dist)
        return float(best)

    def contacts(self, d) -> int:
        """Number of active contacts between the robot and an obstacle."""
        n = d.ncon
        if n == 0:
            return 0
        g = d.contact.geom[:n]
        a, b = g[:, 0], g[:, 1]
        hit = (self._rmask[a] & self._omask[b]) | (self._rmask[b] & self._omask[a])
        return int(np.count_nonzero(hit & (d.contact.dist[:n] < 0.0)))
