"""Compliant-task behaviours: what the effector does, decided each cycle from what the robot feels.

A behaviour turns the robot's own state (its task's contact state, its effector pose) into the
targets of a :class:`~opspace.tasks.force.ForceTask`; it is not a timed script: a path only
progresses while the tool is in contact, stops when contact is lost (the task then searches for
the surface), and resumes when contact is made again.

:class:`SurfacePath` is a planar path (way points, cruise speed, smooth speed ramps) followed at
the effector while pushing on a surface; :class:`SurfaceWork` is the behaviour (approach → work
along the path → lift off).
"""

from __future__ import annotations

import bisect
import math

import numpy as np

from opspace._validate import rotation_matrix
from opspace.errors import ConfigError
from opspace.tasks.force import ForceTask
from opspace.trajectory import min_jerk

_ZERO3 = (0.0, 0.0, 0.0)


def _ramp_profile(L: float, v: float, t_acc: float, t: float) -> tuple[float, float, float]:
    """Arc length, speed and acceleration at time ``t`` of a segment of length ``L`` (m) run at
    cruise speed ``v`` (m/s) with smooth speed ramps of ``t_acc`` s (speed ∝ 3τ² − 2τ³).

    The segment lasts ``T = L / v + t_acc`` (each ramp covers ``v t_acc / 2``); if it is too short
    for a cruise, ``v`` is lowered to ``L / t_acc``.
    """
    if L <= 0:
        return 0.0, 0.0, 0.0
    if L < v * t_acc:
        v = L / t_acc
    T = L / v + t_acc
    t = min(max(t, 0.0), T)
    accelerating = t <= t_acc
    if not accelerating and t < T - t_acc:  # cruise
        return 0.5 * v * t_acc + v * (t - t_acc), v, 0.0
    # (s, v, a) of the acceleration ramp at τ = tt / t_acc; the deceleration ramp mirrors it
    tau = (t if accelerating else T - t) / t_acc
    s, sv, sa = (v * t_acc * (tau ** 3 - 0.5 * tau ** 4), v * (3 * tau ** 2 - 2 * tau ** 3),
                 v * 6 * tau * (1 - tau) / t_acc)
    return (s, sv, sa) if accelerating else (L - s, sv, -sa)


class SurfacePath:
    """A planar polyline ``points`` (K, 2), run segment by segment (stopping at each corner) at
    ``speed`` m/s with speed ramps of ``t_acc`` s; ``sample(t)`` → (xy, xy velocity, xy accel)."""

    def __init__(self, points, speed: float = 0.25, t_acc: float = 0.6):
        self.points = np.asarray(points, float)
        if self.points.ndim != 2 or self.points.shape[1] != 2 or len(self.points) < 2:
            raise ConfigError(f"path needs ≥ 2 planar points, got shape {self.points.shape}")
        if not np.isfinite(self.points).all():
            raise ConfigError("path points must be finite")
        if not (speed > 0 and t_acc > 0 and math.isfinite(speed) and math.isfinite(t_acc)):
            raise ConfigError(f"path speed and ramp time must be > 0, got {speed}, {t_acc}")
        self.speed, self.t_acc = float(speed), float(t_acc)
        d = np.diff(self.points, axis=0)
        self.lengths = np.linalg.norm(d, axis=1)
        self.dirs = d / np.maximum(self.lengths, 1e-12)[:, None]
        self.durations = np.array([L / min(self.speed, L / self.t_acc) + self.t_acc
                                   if L > 0 else 0.0 for L in self.lengths])
        self.starts = np.concatenate([[0.0], np.cumsum(self.durations)])
        self.duration = float(self.starts[-1])
        self.length = float(self.lengths.sum())
        # per segment (start point, direction, length) as floats: sample() runs every cycle
        self._segs = [(tuple(p), tuple(u), float(L)) for p, u, L in
                      zip(self.points[:-1].tolist(), self.dirs.tolist(), self.lengths.tolist(),
                          strict=True)]
        self._starts = self.starts.tolist()

    def segment(self, t: float) -> int:
        return min(bisect.bisect_right(self._starts, t) - 1, len(self._segs) - 1)

    def sample(self, t: float):
        """``(xy, ẋy, ẍy)`` at time ``t`` (s): 2-tuples of floats (m, m/s, m/s²)."""
        k = self.segment(max(t, 0.0))
        (px, py), (ux, uy), L = self._segs[k]
        s, v, a = _ramp_profile(L, self.speed, self.t_acc, t - self._starts[k])
        return (px + s * ux, py + s * uy), (v * ux, v * uy), (a * ux, a * uy)


class SurfaceWork:
    """Approach the surface at the path's start, follow the path while in contact, then lift off.

    Each :meth:`update` (once per cycle, before the controller) reads ``task.state`` and sets the
    task's motion targets: planar (world x, y: a horizontal surface) position/velocity/acceleration
    from the path, the height ``n_hover`` (approach start; the task itself then moves the normal
    target into the surface, and ignores it in contact), orientation ``R``. The path clock
    runs only while ``task.state == "contact"``. ``phase`` ∈ approach, work, lift, done.
    """

    def __init__(self, task: ForceTask, path: SurfacePath, R, *, n_hover: float,
                 lift: float = 0.08, lift_time: float = 1.0, dt: float = 0.001):
        self.task, self.path = task, path
        self.R = rotation_matrix(R, "SurfaceWork: R").astype(float, copy=True)
        if not math.isfinite(n_hover):
            raise ConfigError(f"SurfaceWork: n_hover must be finite, got {n_hover}")
        self.n_hover, self.lift, self.lift_time, self.dt = float(n_hover), lift, lift_time, dt
        self.clock = 0.0
        self.phase = "approach"
        self.t_lift = 0.0
        self.x_lift = None
        self.work_time = 0.0  # s spent in the work phase (contact or searching)
        self.target = np.zeros(3)  # the motion target of the tip (world, m), updated in place
        self._R_unset = True

    def update(self) -> None:
        task = self.task
        if self.phase in ("approach", "work"):
            if task.state == "contact":
                self.phase = "work"
                self.clock = min(self.clock + self.dt, self.path.duration)
            if self.phase == "work":
                self.work_time += self.dt
            (x, y), (vx, vy), (ax, ay) = self.path.sample(self.clock)
            n = self.n_hover if self.phase == "approach" else float(task.x[2])
            self.target[:] = xyn = (x, y, n)
            # the orientation target is set once (R_d=None keeps it): it never changes here;
            # the targets are finite floats (a checked path, n_hover and the task's own x)
            task.assign_target(xyn, self.R if self._R_unset else None, (vx, vy, 0.0), _ZERO3,
                               (ax, ay, 0.0), _ZERO3)
            self._R_unset = False
            if self.phase == "work" and self.clock >= self.path.duration:
                task.release()
                self.phase, self.t_lift, self.x_lift = "lift", 0.0, task.x.copy()
        if self.phase == "lift":
            self.t_lift += self.dt
            x1 = self.x_lift + np.array([0.0, 0.0, self.lift])
            x, v, a = min_jerk(self.x_lift, x1, self.lift_time, self.t_lift)
            self.target[:] = x
            task.set_target(x, self.R, v, None, a)
            if self.t_lift >= self.lift_time + 0.3:
                self.phase = "done"
        elif self.phase == "done":
            task.set_target(self.target, self.R)

    @property
    def done(self) -> bool:
        return self.phase == "done"
