"""Executing an elastic strip: the robot tracks the strip while the strip is being modified.

The strip runs at its own rate (``StripExecutor.update_every`` servo cycles, e.g. 200 Hz); the
controller at servo rate (1 kHz). The executor keeps the strip's first configuration ``q^0`` as the
robot's *reference*: each servo cycle ``q^0`` advances towards ``q^1`` so that the fastest control
point moves at the commanded speed ``v`` (m/s); passed configurations are dropped. The controller
tracks ``q_ref = q^0`` and ``q̇_ref = v (q^1 − q^0)/L`` (L the largest control-point displacement
of the segment).

Speed: ``v`` follows a target with bounded acceleration (``accel``) and deceleration (``decel``),
never faster than a stop at the goal allows (``v ≤ √(2 decel s_remaining)``). Near people the
target is scaled by speed and separation monitoring (:class:`SpeedSeparation`, ISO/TS 15066).

Failure is explicit: when an update reports a failure (initial path in collision, a tunnel closed
by an obstacle, a local minimum) the executor *stops safely*: the target speed becomes zero and
``v`` decreases at ``decel`` along the last valid strip; once stopped it asks the global planner
(:class:`opspace.strips.planner.GlobalPlanner`) for a new path from where it stands and restarts the
strip on it; if none is found it stays stopped and asks again every ``replan_period`` s. The
planner keeps ``plan_margin`` of clearance (falling back to the strip's ``d_min`` when no path
keeps it), so a new strip starts with room for its bubbles.

Space-time paths (``spacetime``, a :class:`~opspace.strips.spacetime.SpaceTimePlanner`; off by
default): after a failure, once stopped, the executor asks it instead of the global planner for
the earliest timed path to the goal through the obstacles as predicted (waits included) and
follows it: ``q_ref(t)``, ``q̇_ref(t)`` on the path, the strip not updated meanwhile (it is reset
on the path, for display). It plans again from the reference every ``spacetime_period`` s, and at
once when an obstacle's sensed velocity has changed by more than :data:`SURPRISE` since the last
plan (a turn not yet learned), but not within :data:`SURPRISE_GAP` s of that plan; a plan that
does not reach the goal within the horizon leads to the reachable pocket nearest it. A new plan
replaces the path followed only when that one is no longer free (on the new plan's grid) or the
new one arrives more than :data:`HYSTERESIS` s earlier (without this, plans flipped between
routes as the predictions changed). No new plan: the current one is kept.

Waiting for a gap (``timing``, :class:`Timing`; off by default): every ``Timing.period`` s while
driving, and before any replanning, the strip's path is timed against the obstacles' predicted
motion (:func:`opspace.strips.timing.time_path`): where the earliest schedule waits, the
executor stops at that point of the strip (``v ≤ √(2 decel (s_remaining − s_wait))``) and holds
there until the wait's release time, the strip unchanged meanwhile (it was checked free for that
wait; the strip's own prediction assumes a robot that drives on). Only when the strip's path has
no schedule within the horizon does the executor ask the planner for another path, which it
times the same way and drives only if it has a schedule (else it stays stopped and asks again
``replan_period`` s later).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from opspace import backend
from opspace._validate import HeldArray, number
from opspace.errors import ConfigError
from opspace.model import RobotData, RobotModel
from opspace.strips.geometry import Obstacles
from opspace.strips.strip import ElasticStrip, StripStatus
from opspace.strips.timing import Schedule, time_path
from opspace.tasks.base import Task, gain, gains

__all__ = ["SpeedSeparation", "StripExecutor", "ConfigurationTask", "JointPD", "STATES",
           "ExecutionEvent", "Timing", "ARRIVAL_TOLERANCE", "ARRIVAL_SPEED"]

#: m/s: a timed path is planned again at once when an obstacle's sensed velocity has changed by
#: more than this since it was planned (it turned back where it was not known to)
SURPRISE = 0.1
#: s: at least this long after a plan before a surprise plans again (several obstacles turning
#: back within it make one new plan)
SURPRISE_GAP = 0.1
#: s: a new timed path replaces the one followed (still free) only if it arrives this much earlier
HYSTERESIS = 2.0
#: executor states, with the integer code logged ("held": a reflex's protective stop holds the
#: robot, :meth:`StripExecutor.protective_stop`)
STATES = {"drive": 0, "stopping": 1, "stopped": 2, "done": 3, "held": 4}
#: m, m/s: the reference has arrived (state "done", an ``arrived`` event) once it is this close to
#: the strip's end, along the strip, and this slow (braking at ``decel`` ≥ 0.5 m/s² it reaches the
#: end at ≤ 2 decel dt, a few mm/s: from 1 cm/s a stop would take 0.1 mm)
ARRIVAL_TOLERANCE, ARRIVAL_SPEED = 1e-4, 1e-2
#: m: the reference stops this far before a wait's point (a hold; never before the goal)
HOLD_MARGIN = 0.002


@dataclass(frozen=True)
class SpeedSeparation:
    """Speed and separation monitoring (ISO/TS 15066 §5.5.4).

    Protective separation distance for robot speed ``v`` (m/s):
    ``S_p(v) = v_h (T_r + T_s) + v T_r + B + C + Z``, with the stopping time ``T_s = v / a`` and
    stopping distance ``B = v² / (2 a)``. The allowed speed at separation ``d`` is the largest v
    with ``S_p(v) ≤ d``:  ``v = a (−b + √(b² − 2 (v_h T_r + C + Z − d)/a))``, ``b = T_r + v_h/a``
    (0 when ``d ≤ v_h T_r + C + Z``).

    v_human: human speed (m/s, 1.6 per ISO 13855; a faster person sensed counts at her speed:
    the executor passes the fastest sensed person's). T_r: robot reaction time (s: perception,
    strip period, controller). a: robot braking deceleration (m/s²). C: intrusion distance (m).
    Z: position uncertainty (m).
    """

    v_human: float = 1.6
    T_r: float = 0.1
    a: float = 1.0
    C: float = 0.1
    Z: float = 0.05

    def __post_init__(self):
        for name in ("v_human", "T_r", "C", "Z"):
            number(getattr(self, name), f"SpeedSeparation.{name}", 0.0)
        number(self.a, "SpeedSeparation.a", 0.0, lo_open=True)

    def protective_distance(self, v, v_human: float | None = None) -> np.ndarray:
        """``S_p(v)`` (m) for the robot speed ``v`` (m/s), a person at ``v_human`` (m/s; the
        default: the class's, and never less)."""
        v = np.asarray(v, dtype=float)
        v_h = self._v_h(v_human)
        return (v_h * (self.T_r + v / self.a) + v * self.T_r + v * v / (2 * self.a)
                + self.C + self.Z)

    def allowed_speed(self, d, v_human: float | None = None) -> np.ndarray:
        """The largest robot speed (m/s) with ``S_p(v) ≤ d`` at separation ``d`` (m), for a
        person at ``v_human`` (m/s; the default: the class's, and never less — a person
        sensed walking faster than the ISO value counts at her speed)."""
        d = np.asarray(d, dtype=float)
        v_h = self._v_h(v_human)
        b = self.T_r + v_h / self.a
        c = v_h * self.T_r + self.C + self.Z - d
        disc = np.maximum(b * b - 2.0 * c / self.a, 0.0)
        return np.where(c >= 0.0, 0.0, self.a * (np.sqrt(disc) - b))

    def _v_h(self, v_human) -> float:
        if v_human is None:
            return self.v_human
        return max(self.v_human, number(v_human, "SpeedSeparation: the person's speed (m/s)",
                                        0.0))


@dataclass(frozen=True)
class Timing:
    """How the executor times its path against the obstacles' predicted motion (see the module
    doc and :mod:`opspace.strips.timing`): every ``period`` s; layers of ``dt`` s up to
    ``horizon`` s; nodes free by ``margin`` m; an obstacle whose turning points are not learned
    believed ``trust`` s ahead."""

    period: float = 1.0
    dt: float = 0.25
    horizon: float = 24.0
    margin: float = 0.15
    trust: float = 4.0

    def __post_init__(self):
        for name in ("period", "dt", "horizon", "margin", "trust"):
            number(getattr(self, name), f"Timing.{name}", 0.0, lo_open=True)


@dataclass
class ExecutionEvent:
    """A failure or a replanning, for the run log: time (s), kind, message."""

    time: float
    kind: str
    message: str


class ConfigurationTask(Task):
    """Joint-space motion task on some coordinates: ``J = S`` (selection), ``J̇ q̇ = 0``,
    ``F* = q̈_d − k_p (q − q_d) − k_v (q̇ − q̇_d)`` (rad/s², m/s²). Used to track the strip's
    base coordinates (transport) inside the whole-body controller. Its compiled form
    (``ConfigurationSpec``, kernel/kernel.cpp) evaluates this law from the task's own arrays
    (targets, ``gains``, ``error``) inside the controller's cycle."""

    q_d = HeldArray()  # rad, m
    qd_d = HeldArray()  # rad/s, m/s
    qdd_d = HeldArray()  # rad/s², m/s²
    kp = gain(0, "stiffness (1/s²)")
    kv = gain(1, "damping (1/s)")

    def __init__(self, model: RobotModel, joints: list[str], kp: float = 100.0,
                 kv: float | None = None, name: str = "configuration"):
        self.index = np.array([model.dof_index(j) for j in joints], dtype=np.intp)
        self.dim = len(self.index)
        self.name = name
        self.gains = np.array(gains(kp, kv, name))  # [k_p, k_v], viewed by the compiled form
        self.J = np.zeros((self.dim, model.nv))
        self.J[np.arange(self.dim), self.index] = 1.0
        self.q_d = self.qd_d = self.qdd_d = np.zeros(self.dim)
        self.error = np.zeros(self.dim)  # q − q_d, filled by compute
        self._zero = np.zeros(self.dim)
        self.target_set = False  # set_target called (else hold() takes the current coordinates)

    def set_target(self, q_d, qd_d=None, qdd_d=None) -> None:
        """The target (copied into the task's arrays; a StateError names a bad one)."""
        self.q_d = q_d
        self.qd_d = self._zero if qd_d is None else qd_d
        self.qdd_d = self._zero if qdd_d is None else qdd_d
        self.target_set = True

    def assign_target(self, q_d, qd_d) -> None:
        """Servo-loop setter: the target (rad, m; rad/s, m/s) copied in as it is, ``q̈_d = 0``,
        without :meth:`set_target`'s checks (for a reference checked finite where it is made)."""
        self.q_d[...], self.qd_d[...], self.qdd_d[...] = q_d, qd_d, 0.0
        self.target_set = True

    def hold(self, data: RobotData) -> None:
        if not self.target_set:
            self.set_target(data.q[self.index])

    def compute(self, data: RobotData):
        np.subtract(data.q[self.index], self.q_d, out=self.error)
        F = self.qdd_d - self.kp * self.error - self.kv * (data.v[self.index] - self.qd_d)
        return self.J, self._zero, F

    def compiled(self, data: RobotData):
        return backend.spec.ConfigurationSpec(self.name, self.index.astype(np.int64), self.q_d,
                                              self.qd_d, self.qdd_d, self.gains, self.error)


class JointPD:
    """A simple joint-space servo with gravity compensation, for robots that only need to follow a
    trajectory (the crossing platform): ``Γ = g(q) + A_ii (k_p (q_d − q) + k_v (q̇_d − q̇))``."""

    def __init__(self, model: RobotModel, q_home, kp: float = 64.0, kv: float | None = None):
        self.model = model
        self.data = model.create_data()
        self.kp, self.kv = gains(kp, kv, "JointPD")
        self.m = np.diag(model.mass_matrix(q_home)).copy()
        self.tau_limit = model.limits.tau
        self._lo = -self.tau_limit
        self._e, self._ev = np.zeros(model.nv), np.zeros(model.nv)  # the servo's work arrays

    def compute(self, q, v, q_d, qd_d=None) -> np.ndarray:
        """``Γ`` (nv,) within the torque limits (a new array)."""
        g = pin.computeGeneralizedGravity(self.model.pin_model, self.data.pin_data, q)
        e, ev = self._e, self._ev
        np.multiply(self.kp, np.subtract(q_d, q, out=e), out=e)  # k_p (q_d − q)
        if qd_d is None:
            np.multiply(self.kv, np.negative(v, out=ev), out=ev)
        else:
            np.multiply(self.kv, np.subtract(qd_d, v, out=ev), out=ev)  # k_v (q̇_d − q̇)
        e += ev
        e *= self.m
        e += g
        return np.minimum(np.maximum(e, self._lo, out=e), self.tau_limit)


@dataclass
class _Log:
    events: list = field(default_factory=list)
    update_s: list = field(default_factory=list)
    update_cpu_s: list = field(default_factory=list)


class StripExecutor:
    """Runs a strip and turns it into a reference for the controller (see the module doc).

    Args:
        strip: the :class:`ElasticStrip` (its first configuration = the robot's start).
        perceive: ``() → Obstacles`` — the robot's sensing of the obstacles now.
        planner: a :class:`GlobalPlanner` (``plan(q_start, q_goal, is_free) → (m, nq) | None``)
            asked for a new path after a failure; None → stay stopped.
        speed: nominal speed of the fastest control point (m/s).
        accel, decel: speed change limits (m/s²); ``decel`` is also the safe-stop deceleration.
        update_every: servo cycles per strip update.
        dt: servo period (s).
        ssm: :class:`SpeedSeparation` used near obstacles tagged human (None: off).
        replan_period: seconds between planner requests while stopped.
        plan_margin: clearance the planner's paths keep (m; None: the strip's d_min).
        timing: :class:`Timing` (wait for gaps) or None (off).
        spacetime: a :class:`~opspace.strips.spacetime.SpaceTimePlanner` (timed paths after a
            failure, instead of ``planner``) or None (off). spacetime_period: s between them.
    """

    def __init__(self, strip: ElasticStrip, perceive: Callable[[], Obstacles], *, planner=None,
                 speed: float = 0.5, accel: float = 0.5, decel: float = 1.0,
                 update_every: int = 5, dt: float = 0.001, ssm: SpeedSeparation | None = None,
                 replan_period: float = 1.0, start_delay: float = 0.0,
                 plan_margin: float | None = None, timing: Timing | None = None,
                 spacetime=None, spacetime_period: float = 1.0):
        for name, v in (("speed", speed), ("accel", accel), ("decel", decel), ("dt", dt)):
            number(v, f"StripExecutor {name}", 0.0, lo_open=True)
        number(update_every, "StripExecutor update_every", 1, integer=True)
        number(replan_period, "StripExecutor replan_period", 0.0, lo_open=True)
        number(start_delay, "StripExecutor start_delay", 0.0)
        if plan_margin is not None and not plan_margin >= strip.params.d_min:
            raise ConfigError(f"plan_margin must be >= the strip's d_min "
                              f"({strip.params.d_min} m), got {plan_margin!r}")
        self.strip, self.perceive, self.planner = strip, perceive, planner
        self.v_nom, self.accel, self.decel = float(speed), float(accel), float(decel)
        strip.speed = self.v_nom  # the strip meets moving obstacles where they will be
        self.update_every, self.dt = int(update_every), float(dt)
        self.ssm = ssm
        self.replan_period = float(replan_period)
        self.start_delay = float(start_delay)
        self.plan_margin = plan_margin
        self.state = "drive"
        self.v = 0.0
        self.scale = 1.0
        self.tick = 0
        self.time = 0.0
        self.seg = strip.segment_lengths()
        self.status = StripStatus(n=strip.n)
        self.failures = 0
        self.replans = 0
        self.log = _Log()
        self._next_plan = 0.0
        self.human_distance = np.inf
        self.human_speed = 0.0  # fastest sensed person (m/s): SSM counts her at that speed
        self.q_ref = strip.Q[0].copy()
        self.qd_ref = np.zeros(strip.kin.nv)
        self.timing = timing
        self.holds: list[tuple[float, float]] = []  # (remaining length (m), release time (s))
        self.waits = 0  # schedules that wait
        self._next_timing = 0.0
        self._state_before_hold = "drive"  # the state a protective stop interrupted
        self.spacetime = spacetime  # SpaceTimePlanner: after a failure, timed paths
        self.spacetime_period = number(spacetime_period, "StripExecutor spacetime_period", 0.0,
                                       lo_open=True)
        self.timed = None  # the TimedPath followed (started at _timed_t0 s), None: the strip
        self.goal = strip.Q[-1].copy()
        self._timed_t0 = self._next_timed = 0.0

    # ------------------------------------------------------------------
    def remaining(self) -> float:
        """Length left to the goal along the strip, of the fastest control point (m)."""
        return float(self.seg.sum())

    def step(self, q_measured=None) -> tuple[np.ndarray, np.ndarray]:
        """One servo cycle: maybe update the strip, advance the reference. Returns
        (q_ref (nq,), q̇_ref (nv,)) for the controller: :attr:`q_ref` and :attr:`qd_ref`, the
        executor's own arrays, overwritten by the next cycle."""
        if self.timed is not None:
            return self._step_timed()
        strip = self.strip
        if self.state == "held" and q_measured is not None:  # the reference is the robot
            self._hold_at(q_measured)
        holds = self.holds
        while holds and self.time >= holds[0][1]:
            holds.pop(0)
        if self.tick % self.update_every == 0 and self.state != "done" \
                and not (holds and self.remaining() <= holds[0][0] + 0.02) \
                and (self.timing is None or self.time >= self.start_delay - 1e-9):
            # (not while holding; timing: the robot watches the obstacles' motion before its
            # first decision)
            self._update(q_measured)
        if self.timing is not None and self.state == "drive" and self.time >= self._next_timing \
                and self.time >= self.start_delay - 1e-9 and self.seg.size:
            self._time_strip()  # (not once the reference is at the strip's end)
        self.tick += 1
        self.time += self.dt
        # speed target: v ≤ √(2 decel (s_remaining − s_hold − HOLD_MARGIN)), or to the goal
        target = 0.0 if self.state in ("stopping", "stopped", "held") \
            or self.time < self.start_delay else self.v_nom * self.scale
        brake = float(self.seg.sum())
        if self.holds:
            brake = brake - self.holds[0][0] - HOLD_MARGIN
        target = min(target, math.sqrt(2.0 * self.decel * brake) if brake > 0.0 else 0.0)
        if target > self.v:
            self.v = min(target, self.v + self.accel * self.dt)
        else:
            self.v = max(target, self.v - self.decel * self.dt)
        if self.state == "stopping" and self.v <= 0.0:
            self.state = "stopped"
            self._next_plan = self.time
        if self.state == "stopped" and self.time >= self._next_plan:
            self._replan()
        # advance q^0 along the strip by v dt
        step = self.v * self.dt
        seg = self.seg
        while step > 0.0 and strip.n >= 2 and seg.size:
            L = seg[0]
            if step < L:
                strip.advance_start(step / L)
                seg[0] = L - step
                step = 0.0
            else:
                step -= L
                if strip.n <= 2:
                    strip.advance_start(1.0)
                    seg = self.seg = np.zeros(0)
                    break
                strip.drop_first()
                seg = self.seg = seg[1:]
        Q, qd = strip.Q, self.qd_ref
        if strip.n >= 2 and seg.size and seg[0] > 1e-9:  # q̇_ref = v (q^1 − q^0)/(L + v dt)
            np.subtract(Q[1], Q[0], out=qd)
            qd *= self.v
            qd /= seg[0] + self.v * self.dt
        else:
            qd[:] = 0.0
        if self.v < ARRIVAL_SPEED and self.state == "drive" \
                and self.remaining() < ARRIVAL_TOLERANCE:
            self.state = "done"
            self.v = 0.0
            qd[:] = 0.0
            self.log.events.append(ExecutionEvent(
                self.time, "arrived", f"the reference is at the strip's end (within "
                f"{ARRIVAL_TOLERANCE * 1e3:g} mm), at rest"))
        self.q_ref[:] = Q[0]
        return self.q_ref, qd

    def protective_stop(self) -> None:
        """A reflex (:class:`opspace.safety.Reflexes`) stopped the robot: the executor holds —
        state ``"held"``, speed zero, its reference following the measured robot (the strip's
        first configuration, its modified coordinates, at each :meth:`step`'s ``q_measured``),
        so that the stop's tracking error clears — until :meth:`resume`. The strip keeps
        updating. Recorded as a ``protective_stop`` event."""
        if self.state == "held":
            return
        # a timed path is dropped: held on the strip (reset on that path when it was planned),
        # the robot resumes along it, and a failure there plans timed paths again
        self.timed = None
        self._state_before_hold, self.state, self.v = self.state, "held", 0.0
        self.qd_ref[:] = 0.0
        self.log.events.append(ExecutionEvent(
            self.time, "protective_stop", f"a reflex stopped the robot ({self._state_before_hold}"
            f"): the reference holds at the robot"))

    def resume(self) -> None:
        """The protective stop has cleared: back to the state before it (``"drive"`` after an
        arrival: the robot may have been moved off the goal), from where the robot stands,
        accelerating from rest (a ``resumed`` event)."""
        if self.state != "held":
            return
        self.state = "drive" if self._state_before_hold == "done" else self._state_before_hold
        self.seg = self.strip.segment_lengths()
        self.log.events.append(ExecutionEvent(self.time, "resumed",
                                              f"the protective stop cleared ({self.state})"))

    def _hold_at(self, q) -> None:
        """The strip's first configuration at the robot ``q`` (its modified coordinates), the
        configurations the robot is past dropped (it is nearer the next one than they are)."""
        strip = self.strip
        q0 = strip.Q[0].copy()
        act = strip.active if strip.active.shape == q0.shape else slice(None)
        q0[act] = np.asarray(q, float)[act]
        while strip.n > 2:
            p = strip.kin.points(np.stack([q0, strip.Q[1], strip.Q[2]]))  # (3, P, 3)
            if np.linalg.norm(p[0] - p[2], axis=1).max() >= \
                    np.linalg.norm(p[1] - p[2], axis=1).max():
                break
            strip.drop_first()
        strip.set_start(q0)
        self.seg = strip.segment_lengths()

    def _step_timed(self) -> tuple[np.ndarray, np.ndarray]:
        """One servo cycle on the timed path (see the module doc), planned again every
        ``spacetime_period`` s from the reference then (kept when no new plan is found)."""
        if self.state == "drive" and (self.time >= self._next_timed or (
                self.tick % self.update_every == 0
                and self.time >= self._next_timed - self.spacetime_period + SURPRISE_GAP
                and self._surprised())):
            self._plan_timed(self.timed.at(self.time - self._timed_t0)[0], self.perceive())
        q, qd = self.timed.at(self.time - self._timed_t0)
        self.tick += 1
        self.time += self.dt
        self.v = float(np.linalg.norm(qd[:2]))
        self.q_ref[:] = q
        self.qd_ref[:] = qd
        if self.state == "drive" and self.timed.reached \
                and self.time - self._timed_t0 >= self.timed.times[-1]:
            self.state, self.v = "done", 0.0
            self.qd_ref[:] = 0.0
            self.log.events.append(ExecutionEvent(
                self.time, "arrived", "the reference is at the timed path's end, at rest"))
        return self.q_ref, self.qd_ref

    def restart(self, plan) -> None:
        """Drive a new plan (m, nq) from rest: the strip reset on it, its end the goal, a timed
        path dropped."""
        self.strip.reset(plan)
        self.seg = self.strip.segment_lengths()
        self.goal = self.strip.Q[-1].copy()
        self.state, self.v, self.timed = "drive", 0.0, None

    def _surprised(self) -> bool:
        """An obstacle's sensed velocity differs by more than :data:`SURPRISE` (m/s) from the
        one the timed path was planned with (it turned back, started, stopped)."""
        v = self.perceive().velocity
        return v.shape != self._planned_v.shape or bool(
            np.any(np.linalg.norm(v - self._planned_v, axis=1) > SURPRISE))

    def _plan_timed(self, q, obs) -> bool:
        """A space-time plan from ``q`` to the goal; followed if found. Returns whether."""
        self._next_timed = self.time + self.spacetime_period
        self._planned_v = obs.velocity.copy()
        path = self.spacetime.plan(q, self.goal, obs)
        if path is None:
            return False
        old = self.timed
        if old is not None and old.reached:  # keep the path followed unless clearly better
            t_on = self.time - self._timed_t0
            if old.times[-1] - t_on <= path.times[-1] + HYSTERESIS and \
                    self.spacetime.still_free(old, t_on):
                return True
        self.timed, self._timed_t0 = path, self.time
        moving = np.r_[True, np.any(np.abs(np.diff(path.Q, axis=0)) > 1e-12, axis=1)]
        Q = path.Q[moving] if path.reached else np.r_[path.Q[moving], self.goal[None]]
        if Q.shape[0] >= 2:  # the strip shows where it goes (not updated meanwhile)
            self.strip.reset(Q)
        return True

    def holding(self) -> bool:
        """At a wait's point (within 2 cm), its release time not yet come."""
        return bool(self.holds) and self.remaining() <= self.holds[0][0] + 0.02

    # ------------------------------------------------------------------
    def _schedule(self, Q, obs) -> Schedule | None:
        tm = self.timing
        return time_path(self.strip, Q, obs, speed=self.v_nom, dt=tm.dt, horizon=tm.horizon,
                         margin=tm.margin, trust=tm.trust)

    def _hold(self, sched: Schedule) -> None:
        """Wait where and until when ``sched`` says (positions as remaining lengths)."""
        rem = self.remaining()
        self.holds = [(rem - s, self.time + t) for s, t in sched.waits]
        if self.holds:
            self.waits += 1

    def _time_strip(self) -> None:
        """Time the strip's path (see the module doc); no schedule: drive on as the strip says."""
        self._next_timing = self.time + self.timing.period
        sched = self._schedule(self.strip.Q, self.perceive())
        if sched is None:
            self.holds = []
            return
        waited = bool(self.holds)
        self._hold(sched)
        if self.holds and not waited:
            s, t = sched.waits[0]
            self.log.events.append(ExecutionEvent(
                self.time, "wait", f"waiting {t:.2f} s, {s:.2f} m ahead, for a gap"))

    # ------------------------------------------------------------------
    def _update(self, q_measured) -> None:
        strip = self.strip
        obs = self.perceive()
        c0 = time.thread_time()
        st = strip.update(obs)
        st.update_cpu_s = time.thread_time() - c0
        self.status = st
        self.log.update_s.append(st.update_s)
        self.log.update_cpu_s.append(st.update_cpu_s)
        self.seg = strip.segment_lengths()
        if self.ssm is not None and obs.n and np.any(obs.human):
            q = strip.Q[0] if q_measured is None else q_measured
            # min over the hull's spheres p and the people j of |x_p − person_j| − ρ_p
            self.human_distance = strip.human_distance(q, obs)
            self.human_speed = float(np.linalg.norm(obs.velocity[obs.human], axis=1).max())
            v = self.ssm.allowed_speed(self.human_distance, v_human=self.human_speed)
            self.scale = float(np.clip(v / self.v_nom, 0.0, 1.0))
        else:
            self.human_distance = np.inf
            self.scale = 1.0
        if st.failure is not None and self.state == "drive":
            self.state = "stopping"
            self.failures += 1
            self.log.events.append(ExecutionEvent(self.time, st.failure, st.message))

    def _replan(self) -> None:
        strip = self.strip
        self._next_plan = self.time + self.replan_period
        obs = self.perceive()
        if self.timing is not None:  # first: a gap on the strip's own path
            sched = self._schedule(strip.Q, obs)
            if sched is not None:
                self._hold(sched)
                self.state = "drive"
                self._next_timing = self.time + self.timing.period
                self.log.events.append(ExecutionEvent(
                    self.time, "wait", f"the strip's path is free in {sched.arrival:.2f} s "
                    f"({len(sched.waits)} waits)"))
                return
        if self.spacetime is not None:
            self.replans += 1
            if self._plan_timed(strip.Q[0].copy(), obs):
                self.state = "drive"
                p = self.timed
                self.log.events.append(ExecutionEvent(
                    self.time, "timed", f"space-time path, {'at the goal' if p.reached else 'on the way'} "
                    f"in {p.times[-1]:.2f} s, {p.waits:.2f} s waiting"))
            else:
                self.log.events.append(ExecutionEvent(self.time, "replan_failed",
                                                      "no space-time path"))
            return
        if self.planner is None:
            return
        start, goal = strip.Q[0].copy(), strip.Q[-1].copy()
        path = self._plan(start, goal, obs)
        self.replans += 1
        if path is None:
            self.log.events.append(ExecutionEvent(self.time, "replan_failed",
                                                  "the global planner found no path"))
            return
        sched = None if self.timing is None else self._schedule(path, obs)
        if self.timing is not None and sched is None:  # not through in time either: stay
            self.log.events.append(ExecutionEvent(self.time, "replan_untimed",
                                                  "the planner's path has no gap in time"))
            return
        strip.reset(path)
        st = strip.update(obs)
        if st.failure is not None:
            self.log.events.append(ExecutionEvent(self.time, "replan_rejected", st.message))
            return
        self.seg = strip.segment_lengths()
        self.state = "drive"
        self.holds = []
        if sched is not None:
            self._hold(sched)
            self._next_timing = self.time + self.timing.period
        self.log.events.append(ExecutionEvent(self.time, "replanned",
                                              f"new path of {strip.n} configurations"))

    def _plan(self, start, goal, obs) -> np.ndarray | None:
        """The planner's path from ``start`` to ``goal`` keeping ``plan_margin`` (else d_min)."""
        strip = self.strip
        margins = [None] if self.plan_margin is None else [self.plan_margin, None]
        for m in margins:
            path = self.planner.plan(start, goal,
                                     lambda Q, m=m: strip.is_free(Q, obs, margin=m, start=start))
            if path is not None:
                return path
        return None
