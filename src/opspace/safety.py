"""Torque and velocity reflexes, as a real torque-controlled arm has them, applied to the
controller's output each servo cycle (:meth:`Reflexes.apply`).

- **Torque-rate limit** (a discontinuity limit): each commanded torque changes by at most
  ``tau_rate · dt`` per cycle, ``|Γ_k − Γ_{k−1}| ≤ Γ̇_max dt`` (N·m/s, N/s per coordinate);
  the first cycle passes as commanded.
- **Velocity limits**, joint and base: ``|q̇_i| > q̇_max,i`` (rad/s, m/s) is a violation.
- **Tracking-error threshold**: a task error (m) above ``tracking_error`` is a violation.
- **Protective stop** on a violation: from then on the commanded torques are replaced by the
  stop law ``Γ = g(q) + A(q) (−k_p (q ⊖ q_stop) − k_v q̇)`` — gravity compensation and braking
  at ``k_v`` (1/s); with ``k_p`` > 0 (1/s²) it also pulls back to the configuration ``q_stop``
  where the stop began — off by default: a robot stopped while dodging a person must not spring
  back towards her, and a person pushing a stopped robot moves it (it only damps); within the
  torque limits and, still, the torque-rate limit. It stays stopped (a person resets
  it: :meth:`Reflexes.reset`) — or, where the scenario asks for it, resumes by itself once its
  cause has cleared and the robot has been at rest a while (:meth:`Reflexes.resume_when_clear`,
  a ``resumed`` event).

Each limiting episode and each stop is recorded as an :class:`Event` (time, kind, message) in
``events``. The numpy code here is the definition (:meth:`Reflexes.apply_reference`); with the
model's compiled backend the servo cycles in which nothing begins — no violation, no new
limiting episode — run in the kernel on the same arrays (``ReflexSpec``, kernel/kernel.cpp),
bit for bit the same torques (tests/test_safety.py). Every limit is off by default (``None``);
the scenarios switch them on with values for the Stanford platform (:data:`PLATFORM_LIMITS`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from opspace import backend
from opspace._validate import any_true, finite_vector, number
from opspace.model import RobotModel

__all__ = ["ReflexLimits", "Reflexes", "Event", "PLATFORM_LIMITS", "platform_limits",
           "arm_limits", "model_limits"]


@dataclass(frozen=True)
class ReflexLimits:
    """The reflexes' thresholds (None: that reflex is off; every one is off by default).

    tau_rate: largest torque change per second, scalar or (nv,) (N·m/s, N/s).
    v_max: velocity limits, scalar or (nv,) (rad/s, m/s). tracking_error: largest task error
    (m). stop_kv: braking gain of the stop law (1/s). stop_kp: its holding stiffness (1/s²; 0:
    none, the default).
    """

    tau_rate: float | tuple | None = None
    v_max: float | tuple | None = None
    tracking_error: float | None = None
    stop_kv: float = 20.0
    stop_kp: float = 0.0

    def __post_init__(self):
        for name in ("tau_rate", "v_max"):
            v = getattr(self, name)
            if v is not None:
                a = np.atleast_1d(np.asarray(v, dtype=float))
                if a.ndim != 1 or not (np.isfinite(a).all() and (a > 0).all()):
                    from opspace.errors import ConfigError

                    raise ConfigError(f"ReflexLimits.{name} must be finite and > 0, got {v!r}")
        if self.tracking_error is not None:
            number(self.tracking_error, "ReflexLimits.tracking_error (m)", 0.0, lo_open=True)
        number(self.stop_kv, "ReflexLimits.stop_kv (1/s)", 0.0, lo_open=True)
        number(self.stop_kp, "ReflexLimits.stop_kp (1/s²)", 0.0)


#: the Stanford platform's reflexes in the scenarios (base x, y, yaw; PUMA joints 1–6): each
#: torque may sweep its full range (``model.limits.tau``) in no less than 5 ms; the base at most
#: 2.5 m/s and 3 rad/s, the arm 8 rad/s per joint; a task error of 1 m stops. Above what the
#: controllers command in normal work: the elastic strip dodging a person walking at it at
#: 2.5 m/s (measured: 2.06 m/s, 2.06 rad/s, 0.87 m of base tracking error — with 1.5 m/s,
#: 1.5 rad/s and 0.5 m the stop froze the robot mid-dodge and the person walked into it, where
#: the dodge avoided her), the Reach-v0 environment's jumping targets (arm joints up to 5.8 rad/s)
PLATFORM_LIMITS = dict(tau_rate_time=0.005, v_max=(2.5, 2.5, 3.0) + (8.0,) * 6,
                       tracking_error=1.0)


def platform_limits(model: RobotModel) -> ReflexLimits:
    """:data:`PLATFORM_LIMITS` for ``model`` (its torque limits set the rates)."""
    p = PLATFORM_LIMITS
    return ReflexLimits(tau_rate=tuple(2.0 * model.limits.tau / p["tau_rate_time"]),
                        v_max=p["v_max"], tracking_error=p["tracking_error"])


def arm_limits(model: RobotModel) -> ReflexLimits:
    """A URDF arm's (or any other model's) reflexes: the torque rate of :data:`PLATFORM_LIMITS`
    (full range in 5 ms), its model's joint velocity limits (Pinocchio's ``velocityLimit``: a
    URDF's ``velocity`` attributes, the humanoid's :data:`~opspace.robots.humanoid.
    VELOCITY_LIMIT`; rad/s, m/s) and the 1 m tracking error."""
    p = PLATFORM_LIMITS
    v = np.asarray(model.pin_model.velocityLimit, float)
    ok = np.isfinite(v).all() and (v > 0).all()
    return ReflexLimits(tau_rate=tuple(2.0 * model.limits.tau / p["tau_rate_time"]),
                        v_max=tuple(v) if ok else None, tracking_error=p["tracking_error"])


def model_limits(model: RobotModel) -> ReflexLimits:
    """The reflexes a scenario gives ``model``: :func:`platform_limits` for the Stanford
    platform (its 9 coordinates), :func:`arm_limits` for any other robot."""
    if list(model.dof_names[:3]) == ["base_x", "base_y", "base_yaw"] and model.nv == 9:
        return platform_limits(model)
    return arm_limits(model)


MAX_REPORTED = 20  # events listed in metrics (all are counted)
MAX_KEPT_EPISODES = 256  # torque-rate-limiting episodes kept as events; later ones only counted
STOP_KINDS = ("velocity_limit", "tracking_error")  # the events that are protective stops
REST_SPEED = 0.02  # rad/s, m/s: a robot this slow in every coordinate is at rest (to resume)
REST_TIME = 0.2  # s: at rest that long before a protective stop resumes


@dataclass(frozen=True)
class Event:
    """A reflex at work: time (s), kind (``torque_rate_limited``, ``velocity_limit``,
    ``tracking_error``, ``resumed``), message."""

    time: float
    kind: str
    message: str


class Reflexes:
    """The reflexes of one robot (module docstring). ``apply`` once per servo cycle."""

    def __init__(self, model: RobotModel, limits: ReflexLimits | None = None, dt: float = 0.001):
        self.model, self.limits = model, limits or ReflexLimits()
        self.dt = number(dt, "Reflexes dt (s)", 0.0, lo_open=True)
        nv = model.nv
        lim = self.limits
        self.tau_step = None if lim.tau_rate is None else \
            np.broadcast_to(np.asarray(lim.tau_rate, float), (nv,)) * self.dt
        self.v_max = None if lim.v_max is None else \
            np.broadcast_to(np.asarray(lim.v_max, float), (nv,)).copy()
        self.tau_max = model.limits.tau
        self.events: list[Event] = []
        self.limiting_episodes = 0  # torque-rate-limiting episodes (the first MAX_KEPT_EPISODES
        # are events too: a long run's memory stays bounded, stops and resumes are all kept)
        # the servo cycle's work arrays, allocated once: the band [Γ_{k−1} − Γ̇_max dt,
        # Γ_{k−1} + Γ̇_max dt] the previous torque allows, |q̇| and the masks of the checks;
        # _state = [a previous torque exists (0/1), limiting now (0/1), cycles in which the
        # torque-rate limit acted]
        self._lo, self._hi, self._abs_v = np.zeros(nv), np.zeros(nv), np.zeros(nv)
        self._below, self._above = np.zeros(nv, bool), np.zeros(nv, bool)
        self._state = np.zeros(3)
        self._rest_since: float | None = None  # resume_when_clear: at rest since (s)
        # with the model's compiled backend the cycle without a violation or a new limiting
        # episode runs in the kernel (backend.reflex_spec; the same law on the same arrays)
        self._compiled = backend.reflex_spec(model, self.tau_step, self.v_max, self._lo,
                                             self._hi, self._state, lim.tracking_error)
        self.reset()

    @property
    def limited_steps(self) -> int:
        """Cycles in which the torque-rate limit acted."""
        return int(self._state[2])

    def reset(self) -> None:
        """Leave a protective stop (and forget the previous torque)."""
        self.stopped, self.stop_cause, self.stop_time, self.q_stop = False, None, None, None
        self._state[:2] = 0.0  # no previous torque, not limiting

    def resume_when_clear(self, t: float, v, tracking_error: float = 0.0, *,
                          rest_speed: float = REST_SPEED, rest_time: float = REST_TIME) -> bool:
        """Leave a protective stop once its cause has cleared — the task error ``tracking_error``
        (m) within its threshold, every velocity within its limit — and the robot has been at
        rest (every ``|q̇_i| ≤ rest_speed``, rad/s, m/s) for ``rest_time`` s; recorded as a
        ``resumed`` event. Unlike :meth:`reset` the torque-rate limit carries on from the stop
        law's last torques (no jump), and ``stop_cause`` / ``stop_time`` keep the last stop's.
        Call it before :meth:`apply`; True when it resumed."""
        if not self.stopped:
            return False
        v = np.asarray(v, float)
        lim = self.limits.tracking_error
        clear = bool(np.all(np.abs(v) <= rest_speed)) and (lim is None or tracking_error <= lim)
        if not clear:
            self._rest_since = None
            return False
        if self._rest_since is None:
            self._rest_since = float(t)
        if t - self._rest_since < rest_time:
            return False
        self.stopped, self.q_stop, self._rest_since = False, None, None
        self.events.append(Event(t, "resumed", f"protective stop ({self.stop_cause} at "
                                               f"{self.stop_time:.3f} s) cleared, at rest"))
        return True

    def apply(self, t: float, q, v, tau, tracking_error: float = 0.0) -> np.ndarray:
        """The torques to send at time ``t`` (s) for the controller's ``tau`` at state (q, v),
        with the task error ``tracking_error`` (m): ``tau`` itself when no reflex acts, else a
        new array.

        With the compiled backend the kernel takes the cycles in which no violation occurs and
        no torque-rate-limiting episode begins (:class:`backend.spec.ReflexSpec`); the others,
        and every cycle of a stopped robot, run :meth:`apply_reference`."""
        if self._compiled is not None and not self.stopped:
            try:
                out = self._compiled.step(q, v, tau, tracking_error)
            except TypeError:  # a tracking error that is not a number: the reference says so
                out = None
            if out is not None:
                return out
        return self.apply_reference(t, q, v, tau, tracking_error)

    def apply_reference(self, t: float, q, v, tau, tracking_error: float = 0.0) -> np.ndarray:
        """:meth:`apply` in numpy: the readable definition (module docstring)."""
        nv = self.model.nv
        q = finite_vector(q, self.model.nq, "q")
        v = finite_vector(v, nv, "v")
        tau = finite_vector(tau, nv, "tau")
        if not self.stopped:
            self._watch(t, q, v, float(tracking_error))
        if self.stopped:
            tau = self.stop_torque(q, v)
        state = self._state  # [has a previous torque, limiting, limited steps]
        if self.tau_step is not None and state[0]:
            lo, hi = self._lo, self._hi  # the band of the previous torque
            below, above = np.less(tau, lo, out=self._below), np.greater(tau, hi, out=self._above)
            acting = any_true(below) or any_true(above)
            if acting:  # Γ = clip(Γ, lo, hi)
                state[2] += 1
                if not state[1]:
                    self.limiting_episodes += 1
                    if self.limiting_episodes <= MAX_KEPT_EPISODES:
                        names = [self.model.dof_names[i] for i in np.flatnonzero(below | above)]
                        self.events.append(Event(t, "torque_rate_limited", ", ".join(names)))
                tau = np.minimum(np.maximum(tau, lo), hi)
            state[1] = acting
        if self.tau_step is not None:  # the band of the next cycle
            np.subtract(tau, self.tau_step, out=self._lo)
            np.add(tau, self.tau_step, out=self._hi)
        state[0] = 1.0
        return tau

    def _watch(self, t: float, q, v, err: float) -> None:
        if self.v_max is not None:
            over = np.greater(np.abs(v, out=self._abs_v), self.v_max, out=self._above)
            if any_true(over):  # |q̇_i| > q̇_max,i
                i = int(np.flatnonzero(over)[0])
                self._stop(t, q, "velocity_limit",
                           f"{self.model.dof_names[i]} at {abs(v[i]):.3g} > {self.v_max[i]:.3g}")
                return
        lim = self.limits.tracking_error
        if lim is not None and not err <= lim:  # (NaN error: a violation too)
            self._stop(t, q, "tracking_error", f"task error {err:.3g} m > {lim:.3g} m")

    def _stop(self, t: float, q, kind: str, message: str) -> None:
        self.stopped, self.stop_cause, self.stop_time, self.q_stop = True, kind, float(t), q.copy()
        self.events.append(Event(t, kind, f"protective stop: {message}"))

    def stop_torque(self, q, v) -> np.ndarray:
        """The stop law ``g(q) + A(q)(−k_p (q ⊖ q_stop) − k_v q̇)``, within the torque limits."""
        m, lim = self.model, self.limits
        e = pin.difference(m.pin_model, self.q_stop, q)  # q ⊖ q_stop (nv,)
        tau = m.gravity(q) + m.mass_matrix(q) @ (-lim.stop_kp * e - lim.stop_kv * v)
        return np.clip(tau, -self.tau_max, self.tau_max)

    def metrics(self) -> dict:
        """What the reflexes did, for a run's metrics.json."""
        return {"protective_stop": self.stopped, "stop_cause": self.stop_cause,
                "stop_time_s": self.stop_time, "torque_rate_limited_steps": self.limited_steps,
                "reflex_event_count": len(self.events) + max(
                    0, self.limiting_episodes - MAX_KEPT_EPISODES),
                "protective_stops": sum(e.kind in STOP_KINDS for e in self.events),
                "protective_stop_resumes": sum(e.kind == "resumed" for e in self.events),
                "reflex_events": [f"{e.time:.3f} s {e.kind}: {e.message}"
                                  for e in self.events[:MAX_REPORTED]]}
