"""Decentralized cooperative control (Khatib, Yokoi, Chang, Ruspini, Holmberg, Casal & Baader,
"Coordination and decentralized cooperation of multiple mobile manipulators", J. Robotic Systems
1996): the object-level task becomes one task per robot, each robot closes its own loop at its
grasp at servo rate, and only object-level information passes between robots.

One :class:`RobotAgent` per robot.  What it uses:

- its own model (:func:`opspace.robots.stanford_platform`), joint positions and velocities, its
  own wrist force/torque sensor and its gripper's "closed" signal;
- the :class:`~opspace.cooperation.mission.Mission` (the load's model and nominal grasp pose, the
  grasp points, gains, desired internal forces; the path for the leader);
- the messages of the other robots (:class:`~opspace.cooperation.bus.ObjectMsg`) at the bus rate,
  late, possibly lost.

Each servo cycle robot i estimates the load's pose and twist from its own grasp, and servoes the
load's operational point with its own ``F* = ẍ_d − k_p e − k_v ė`` toward the object-level
command.  The leader makes the command from the path (or, when a person guides the load, from
the admittance) and sends, at the bus rate, samples stamped with an execution time one
*playout delay* ahead (a bus period + latency + jitter); every robot, the leader included,
interpolates the same two samples around "now" (quintic in position, velocity, acceleration)
— so all robots servo the same reference at the same instant, whatever the rate and latency
(extrapolating the last sample if the next one is lost).  Its operational force is
``F_i = Λ_i F* + μ_i + p_i + W_i``: its own dynamics at O plus its grasp wrench ``W_i``, its rows of
``G⁻¹ [Λ_L F* + μ_L + p_L; t_cmd; m_cmd]`` (the same virtual linkage on every robot, built from the
mission's grasp points).  The internal forces are measured from its own wrist sensor (fresh) and
the grasp wrenches the others report (at the bus rate) and regulated by a PI loop.  The team's
net force is then the augmented object's ``F_⊕ = Λ_⊕ F* + μ_⊕ + p_⊕`` up to the communication
delays.

Watchdog: a peer whose liveliness token disappears, or that stays silent for
``mission.timeout``, or that reports a stop, makes the robot bring the load to a controlled stop:
the reference decelerates to rest over ``mission.stop_time``, the squeeze is released, the load's
weight is still carried, the motion gains are softened (a braked or limp partner must not be
fought).  It reports MODE_STOPPING / MODE_STOPPED so that the others stop too.
"""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache

import numpy as np
import pinocchio as pin

from opspace._math import matrix_of, quat_of
from opspace.cooperation.bus import (
    COMMAND_AT,
    MODE_APPROACH,
    MODE_CARRY,
    MODE_STOPPED,
    MODE_STOPPING,
    Endpoint,
    ObjectMsg,
)
from opspace.cooperation.centralized import InternalForceLoop
from opspace.cooperation.grasp import GraspFrame, LoadShare, SplitWrenches, wrench_to_point
from opspace.cooperation.mission import Mission, integrate_error
from opspace.cooperation.observer import WristTare, observer_for
from opspace.errors import ConfigError
from opspace.model import RobotModel
from opspace.recipes import carry_controller
from opspace.safety import Reflexes, platform_limits

STOP_GAIN = 0.25  # motion gains are multiplied by this after a fault (compliant hold)


def smoothstep(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * (3 - 2 * s)


class AccelFilter:
    """Load acceleration (6,) from successive twist estimates: finite differences, first-order
    low-pass at ``cutoff_hz``."""

    def __init__(self, dt: float, cutoff_hz: float = 15.0):
        self.dt = float(dt)
        self.alpha = dt / (dt + 1.0 / (2 * np.pi * cutoff_hz))
        self.value = np.zeros(6)
        self._prev = None

    def update(self, twist) -> np.ndarray:
        if self._prev is not None:
            self.value = self.value + self.alpha * ((twist - self._prev) / self.dt - self.value)
        self._prev = np.array(twist, float)
        return self.value


def human_wrench(load, R, x, twist, accel, wrenches, grasp_world) -> np.ndarray:
    """The person's wrench on the load at its centre of mass, from the load's dynamics and the
    grasp wrenches: ``F_h = Λ_L ẍ + μ_L + p_L − Σ_k [f_k; m_k + (p_k − x) × f_k]`` (N, N·m)."""
    ld = load.dynamics(R, twist[3:])
    W = np.zeros(6)
    for w, p in zip(wrenches, grasp_world, strict=False):
        W += wrench_to_point(w, p, x)
    return ld.Lambda @ accel + ld.mu + ld.p - W


class Command:
    """One object-level command sample, to be executed at ``t`` (s): desired load pose ``x``,
    ``R``, twist ``v``, acceleration ``a``, jerk ``j`` (world, SI) and the internal-force loop's
    correction ``tensions`` (N), ``moments`` (N·m, load axes) to add to the desired internal
    forces (every robot ramps those itself from the mission; only the slow correction travels)."""

    __slots__ = ("t", "x", "R", "v", "a", "j", "tensions", "moments")

    def __init__(self, t, x, R, v, a, j, tensions, moments):
        self.t, self.x, self.R, self.v, self.a, self.j = t, x, R, v, a, j
        self.tensions, self.moments = tensions, moments

    def at(self, t: float):
        """Extrapolated to ``t``: ``x + v Δ + ½ a Δ² + ⅙ j Δ³`` (rotation by the same series of
        the rotation vector); returns (x, R, v, a)."""
        d = max(0.0, t - self.t)
        if d == 0.0:
            return self.x, self.R, self.v, self.a
        d2, d3 = d * d, d * d * d
        disp = self.v * d + 0.5 * self.a * d2 + self.j * (d3 / 6.0)
        return (self.x + disp[:3], pin.exp3(disp[3:]) @ self.R,
                self.v + self.a * d + 0.5 * self.j * d2, self.a + self.j * d)


def _quintic(p0, v0, a0, p1, v1, a1, h: float):
    """Coefficients (6, dim) of the quintic on [0, h] matching position, velocity and
    acceleration at both ends: ``c_0..2 = p_0, v_0, a_0/2`` and ``c_3..5 = H(h) [d_0; d_1; d_2]``
    with the end mismatches ``d_0 = p_1 − (p_0 + v_0 h + a_0 h²/2)``, ``d_1 = v_1 − (v_0 + a_0 h)``,
    ``d_2 = a_1 − a_0``."""
    c = np.empty((6,) + np.shape(p0))
    c[0], c[1], c[2] = p0, v0, 0.5 * a0
    d = np.empty((3,) + np.shape(p0))
    d[0] = p1 - p0 - v0 * h - c[2] * (h * h)
    d[1] = v1 - v0 - a0 * h
    d[2] = a1 - a0
    c[3:] = _quintic_matrix(h) @ d
    return c


@lru_cache(maxsize=16)
def _quintic_matrix(h: float) -> np.ndarray:
    """``H(h)`` of :func:`_quintic` (the bus period is usually one h: built once)."""
    h2, h3 = h * h, h * h * h
    H = np.array([[10.0, -4.0 * h, 0.5 * h2], [-15.0 / h, 7.0, -h], [6.0 / h2, -3.0 / h, 0.5]]) / h3
    H.flags.writeable = False
    return H


#: (1/s², 1/s): a protective stop holds the robot as a dead robot's brakes do (runner.Brakes)
STOP_HOLD = (400.0, 40.0)
AT_SAMPLE = 1e-9  # s: a time this close to a sample's is that sample's (rounding of sums of dt)
_D1 = np.arange(1.0, 6.0)[:, None]  # d/dτ of Σ c_k τ^k: coefficient k+1 times (k+1)
_POWERS = np.arange(6.0)  # τ⁰ … τ⁵
_D2 = (np.arange(2.0, 6.0) * np.arange(1.0, 5.0))[:, None]  # d²/dτ²: c_{k+2} (k+2)(k+1)


class CommandBuffer:
    """The object-level commands a robot holds, by execution time; the reference at time t is
    the quintic (position, velocity, acceleration at both samples) between the two samples that
    bracket t — the same samples, hence the same reference, on every robot — or, when the next
    sample is missing (lost, late), the last one extrapolated."""

    def __init__(self, keep: int = 8):
        self.samples: list[Command] = []
        self.keep = keep
        self._seg = None  # (c0, c1, K) of the last segment used (K: :meth:`at`)

    def push(self, c: Command) -> None:
        if self.samples and c.t <= self.samples[-1].t:
            return  # stale or duplicate
        self.samples.append(c)
        if len(self.samples) > self.keep:
            del self.samples[0]

    def latest(self) -> Command | None:
        return self.samples[-1] if self.samples else None

    def at(self, t: float):
        """(x (3,) m, R (3 × 3), v (6,), a (6,), sample in force) at ``t`` (s); None when empty.

        Between samples ``c_0``, ``c_1`` (τ = t − t_0 s): the quintic :func:`_quintic` of the
        position and of the rotation vector ``φ`` relative to ``R_0`` (``φ_1 = log(R_1 R_0ᵀ)``),
        its coefficients ``K`` (6 × 18: position | velocity | acceleration, rows the powers
        ``τ⁰ … τ⁵``) built once per segment: ``[x; φ | v | a] = [1 τ … τ⁵] K``,
        ``R = exp(φ) R_0``."""
        ss = self.samples
        if not ss:
            return None
        seg = self._seg
        if seg is not None and seg[0].t <= t < seg[1].t and ss[0].t <= seg[0].t:
            c0, c1 = seg[0], seg[1]  # still the newest pair around t (samples only append)
        else:
            if t <= ss[0].t:
                c = ss[0]
                return c.x, c.R, c.v, c.a, c
            for k in range(len(ss) - 1, 0, -1):  # newest pair first
                c0, c1 = ss[k - 1], ss[k]
                if c0.t <= t <= c1.t:
                    break
            else:
                c = ss[-1]
                return (*c.at(t), c)
        if t - c0.t <= AT_SAMPLE:  # "now" is a sample's time (e.g. a 1 kHz bus): no interpolation
            return c0.x, c0.R, c0.v, c0.a, c0
        if c1.t - t <= AT_SAMPLE:
            return c1.x, c1.R, c1.v, c1.a, c0
        if seg is None or seg[0] is not c0 or seg[1] is not c1:
            phi1 = pin.log3(c1.R @ c0.R.T)
            p0 = np.concatenate([c0.x, np.zeros(3)])
            p1 = np.concatenate([c1.x, phi1])
            k = _quintic(p0, c0.v, c0.a, p1, c1.v, c1.a, c1.t - c0.t)
            # [position | velocity | acceleration] coefficients side by side, in powers of τ
            K = np.zeros((6, 18))
            K[:, :6] = k
            K[:5, 6:12] = k[1:] * _D1
            K[:4, 12:] = k[2:] * _D2
            seg = self._seg = (c0, c1, K)
        tau = t - c0.t
        pva = tau ** _POWERS @ seg[2]  # [x; φ | v | a] = [1 τ … τ⁵] K
        return pva[:3], pin.exp3(pva[3:6]) @ c0.R, pva[6:12], pva[12:], c0


class RobotAgent:
    """The decentralized controller of robot ``index`` (module docstring).

    ``step(step, t, q, v, ft_force, ft_torque, grasped)`` → torques, once per servo cycle.
    The leader (``mission.leader``) also runs the object level: the path (or the admittance, for a
    guided mission, driven by its estimate of the person's wrench ``admittance_force``) and the
    internal-force loop; it sends the resulting :class:`Command` with its messages.
    """

    def __init__(self, index: int, mission: Mission, endpoint: Endpoint,
                 model: RobotModel | None = None, dt: float = 0.001):
        from opspace import robots

        if not 0 <= index < mission.n_robots:
            raise ConfigError(f"robot index {index} not in a team of {mission.n_robots}")
        self.index, self.mission, self.bus, self.dt = int(index), mission, endpoint, float(dt)
        self.n = mission.n_robots
        self.model = model or robots.stanford_platform()
        self.ctl, self.task = carry_controller(self.model, mission.gains)
        self.share = LoadShare(mission.load, mission.grasp_points)
        g = mission.gains
        self.loop = InternalForceLoop(self.share.n_members, self.share.n_moments, g.kf, g.ki, dt)
        self.kp0 = (self.task.kp_pos, self.task.kv_pos, self.task.kp_rot, self.task.kv_rot)
        self.leader = self.index == mission.leader
        self.reference = mission.reference() if self.leader else None
        self.admittance = mission.admittance() if self.leader else None
        self.mode = MODE_APPROACH
        self.seq = 0
        self.t_grasp: float | None = None
        self.hold = None
        ch = mission.channel
        #: playout delay (s): every robot executes a command sample this long after the leader
        #: made it — longer than a bus period + latency + jitter, so that each robot holds the
        #: two samples around "now" and all compute the same reference
        self.playout = (ch.period_steps * ch.dt + ch.latency + ch.jitter + 2 * ch.dt
                        if mission.sync == "playout" else 0.0)
        # the buffer spans the playout window (samples made up to `playout` s before their use)
        self.buffer = CommandBuffer(keep=int(np.ceil(self.playout / (ch.period_steps * ch.dt))) + 4)
        self.cmd: Command | None = None  # latest sample made (leader) or received
        self.cmd_t = -1.0  # when it was made (s)
        self.R_d = mission.object_R.copy()
        self.peers: dict[int, ObjectMsg] = {}
        self.heard = {k: 0.0 for k in range(self.n) if k != self.index}  # last receipt (s)
        self._timeout = mission.timeout  # (its channel is fixed, as the playout above)
        self.fault: str | None = None
        self.t_fault: float | None = None
        self.stop_ref = None
        # wrist reading (sensor axes) and the flange's rotation of the last cycle (a copy: the
        # task's R_flange is rewritten by this cycle's compute)
        self._wrist = (np.zeros(3), np.zeros(3), np.eye(3))
        self._R_flange = np.eye(3)
        #: the wrist sensor's tare (CarryGains.tare_time) before the gripper closes
        self.tare = WristTare(round(mission.gains.tare_time / dt))
        self._w = None  # its wrench in world axes (wrench_meas), this cycle
        # internal forces measured by the leader (own + reported wrenches) for its loop
        self.tensions = np.zeros(self.share.n_members)
        self.internal_moments = np.zeros(self.share.n_moments)
        self.admittance_force = np.zeros(6)
        # the load's acceleration: only the guided leader's estimate of the person needs it
        self.accel = AccelFilter(dt) if self.admittance is not None else None
        self.load_gain = 0.0
        self._t_cmd = np.zeros(self.share.n_members)
        self._m_cmd = np.zeros(self.share.n_moments)
        self._rhs = None  # (R, b) of the last split (LoadShare.rhs): every robot's grasp wrench
        self._own = None  # LoadShare.own_map at O (grasp time)
        # the task's split (ObjectTask.split): its own grasp wrench at O and about the grasp,
        # rows set at grasp time (zero before: no wrench), its rows of
        # G⁻¹ [Λ_L F* + μ_L + p_L; t_cmd; m_cmd] once F* is known, each cycle
        self._wrenches = SplitWrenches(self.share, np.zeros((12, 6 + self.share.n_members
                                                             + self.share.n_moments)))
        self.task.split = self._wrenches
        self._w_cmd = None  # own grasp wrench (world axes, about the grasp) of the last split
        self._msg = ObjectMsg(sender=self.index, seq=0, step=0, t=0.0, mode=self.mode,
                              x=np.zeros(3), quat=np.array([1.0, 0, 0, 0]), twist=np.zeros(6),
                              wrench=np.zeros(6), tensions=np.zeros(self.share.n_members),
                              moments=np.zeros(self.share.n_moments))
        self.t = 0.0  # time of the last step (s)
        self._x_d = mission.object_pos.copy()
        self.error_integral = np.zeros(3)  # leader: ∫ (x − x_d) dt once ramped up (m·s)
        #: this robot's reflexes (opspace.safety): the platform's limits; a protective stop
        #: holds the robot where it stopped (the stop law with the dead robot's brake gains, its
        #: share of the load on it) and stops the team (a fault); it resumes once at rest
        self.reflexes = Reflexes(self.model, replace(platform_limits(self.model),
                                                     stop_kp=STOP_HOLD[0], stop_kv=STOP_HOLD[1]),
                                 dt)
        #: the joint-space disturbance observer (CarryGains.k_observer; None: off)
        self.observer = observer_for(self.model, g, dt)

    # -- object-level information ---------------------------------------------------------------

    def _listen(self, step: int, t: float) -> None:
        for m in self.bus.receive(step):
            self.peers[m.sender] = m
            self.heard[m.sender] = t
            if m.command and m.sender == self.mission.leader and not self.leader:
                # (the decoded fields: read-only views of the message's payload, kept)
                t_exec, x_d, quat_d, v_d, a_d, j_d, tensions, moments = m.command_fields()
                c = Command(t_exec, x_d, matrix_of(quat_d), v_d, a_d, j_d, tensions, moments)
                self.buffer.push(c)
                t_m = m.t
                if t_m >= self.cmd_t:
                    self.cmd, self.cmd_t = c, t_m
            if m.mode in (MODE_STOPPING, MODE_STOPPED) and self.fault is None:
                self._fault(f"robot {m.sender} stopped", t)

    def _watchdog(self, t: float) -> None:
        if self.fault is not None:
            return
        alive, timeout = self.bus.alive, self._timeout
        for k, last in self.heard.items():
            if not alive(k):
                self._fault(f"robot {k} is gone (liveliness lost)", t)
                return
            if t - last > timeout:
                self._fault(f"robot {k} silent for {t - last:.3f} s", t)
                return
        if self.leader and self.mission.stop_at is not None and t >= self.mission.stop_at:
            self._fault("stop ordered", t)

    def _fault(self, why: str, t: float) -> None:
        self.fault, self.t_fault = why, t
        if self.mode == MODE_CARRY:
            self.mode = MODE_STOPPING
            self.stop_ref = (t, self.task.x.copy(), self.task.R.copy(), self.task.twist.copy(),
                             self._t_cmd.copy(), self._m_cmd.copy())
            tp, kvp, tr, kvr = self.kp0
            self.task.kp_pos, self.task.kp_rot = STOP_GAIN * tp, STOP_GAIN * tr
            self.task.kv_pos, self.task.kv_rot = np.sqrt(STOP_GAIN) * kvp, np.sqrt(STOP_GAIN) * kvr
        elif self.mode == MODE_APPROACH:
            self.mode = MODE_STOPPED

    def _publish(self, step: int, t: float) -> None:
        if not self.bus.channel.publishes(step):
            return
        msg, task = self._msg, self.task  # one message, refilled in place (encoded at once)
        msg.seq, msg.step = self.seq, step
        p = msg.payload  # [t, mode, t_exec, x, quat, twist, wrench, disturbance, command…]
        p[0], p[1] = t, self.mode
        w = self.wrench_meas
        np.concatenate((task.x, quat_of(task.R), task.twist, w, self._disturbance(w)),
                       out=p[3:COMMAND_AT])
        if self.leader and self.cmd is not None:
            c = self.cmd
            self.buffer.push(c)
            msg.command = True
            p[2] = c.t
            np.concatenate((c.x, quat_of(c.R), c.v, c.a, c.j, c.tensions, c.moments),
                           out=p[COMMAND_AT:])
        self.seq += 1
        self.bus.publish(msg)

    # -- references ------------------------------------------------------------------------------

    def _grasp_wrenches_now(self) -> np.ndarray:
        """(N, 6) best estimate of every grasp wrench now: own measured; the others' commanded
        (same split, computed here) plus their last reported disturbance."""
        w_all = self._commanded()
        w_all[self.index] = self.wrench_meas
        for k, m in self.peers.items():
            w_all[k] += m.disturbance
        return w_all

    def _disturbances(self) -> np.ndarray:
        """(N, 6) every grasp wrench's disturbance (world axes, about its grasp): own measured −
        commanded (all measured before the first split), the others' as last reported."""
        D = np.zeros((self.n, 6))
        w = self.wrench_meas
        D[self.index] = w if self._rhs is None else self._disturbance(w)
        for k, m in self.peers.items():
            D[k] = m.disturbance
        return D

    def _internal_correction(self, t_d, gain: float, dt: float | None):
        """(t_corr, m_corr): the internal-force loop's correction to the desired tensions
        ``t_d`` on the internal forces measured (:meth:`_measure_internal`), one loop step of
        ``dt`` s (:meth:`InternalForceLoop.command`); None until every peer reported."""
        if len(self.peers) != self.n - 1:
            return None
        self._measure_internal()
        t_cmd, m_corr = self.loop.command(t_d, self.tensions, self.internal_moments, gain=gain,
                                          dt=dt)
        return t_cmd - t_d, m_corr

    def _measure_internal(self) -> bool:
        """Internal forces of :meth:`_grasp_wrenches_now`; False until every peer reported.

        Those wrenches are the last split ``G⁻¹ b`` plus disturbances ``D`` (own: measured −
        commanded; the others' as reported), and the split's internal forces are its
        right-hand side's (``G G⁻¹ = I``): so ``[t; m] = b_int + G_int D`` (only ``D`` mapped;
        both at the split's orientation, this cycle's ``task.R`` before its compute)."""
        t, mi = self.share.internal(self.task.R, self._disturbances())
        if self._rhs is not None:
            b, nt = self._rhs[1], self.share.n_members
            t += b[6:6 + nt]
            mi += b[6 + nt:]
        self.tensions, self.internal_moments = t, mi
        return len(self.peers) == self.n - 1

    def _leader_command(self, t: float, loop: bool = True, loop_dt: float | None = None
                        ) -> Command:
        """The object level (leader): the command sample for execution at ``t + playout``;
        ``loop``: also run the internal-force loop (its step ``loop_dt``)."""
        m = self.mission
        s = self.load_gain
        T = t + self.playout
        if self.reference is not None:
            x_d, R_d, v_d, a_d, j_d = self.reference.sample_jerk(T - self.t_grasp - m.ramp_time)
        else:  # guided: the admittance, driven by the estimated human force once ramped up
            F_h = self._human_force() if s >= 1.0 else np.zeros(6)
            self.admittance_force = F_h
            x_d, R_d, v_d, a_d = self.admittance.step(F_h, self.dt)
            j_d = np.zeros(6)
        if m.gains.ki_pos > 0.0:  # integral action on the load's position error
            x_d = x_d - m.gains.ki_pos * self.error_integral
        t_d = s * m.tensions
        if not loop and self.cmd is not None:  # keep the last correction
            t_corr, m_corr = self.cmd.tensions, self.cmd.moments
        elif (corr := self._internal_correction(t_d, s, loop_dt)) is not None:
            t_corr, m_corr = corr
        else:
            t_corr, m_corr = np.zeros(self.share.n_members), np.zeros(self.share.n_moments)
        self.cmd = Command(T, x_d, R_d, v_d, a_d, j_d, t_corr, m_corr)
        self.cmd_t = t
        return self.cmd

    def _stop_command(self, t: float):
        t0, x0, R0, v0, t_c, m_c = self.stop_ref
        T = self.mission.stop_time
        tau = min(t - t0, T)
        # constant deceleration to rest in T: x = x0 + v0 τ − ½ (v0/T) τ²
        x = x0 + v0[:3] * (tau - 0.5 * tau * tau / T)
        R = pin.exp3(v0[3:] * (tau - 0.5 * tau * tau / T)) @ R0
        v = v0 * (1.0 - tau / T)
        a = -v0 / T if tau < T else np.zeros(6)
        if tau >= T:
            self.mode = MODE_STOPPED
        release = 1.0 - smoothstep(tau / T)  # the squeeze is let go; the weight is still carried
        return x, R, v, a, release * t_c, release * m_c

    def _human_force(self) -> np.ndarray:
        """Leader's estimate of the person's wrench at the load's centre (:func:`human_wrench`):
        its own grasp wrench fresh, the others' as last reported."""
        task = self.task
        R, x = task.R, task.x
        ps = x + self.share.points @ R.T
        ps[self.index] = task.p_flange
        return human_wrench(self.mission.load, R, x, task.twist, self.accel.value,
                            self._grasp_wrenches_now(), ps)

    # -- the servo cycle -------------------------------------------------------------------------

    @property
    def wrench_meas(self) -> np.ndarray:
        """(6,) the grasp wrench on the load this robot's wrist sensor measures (this cycle's
        reading), world axes: the sensor's axes are the flange's, rotated by ``R_f`` (N, N·m)."""
        w = self._w
        if w is None:  # once per cycle, on first use: [R_f f; R_f m]
            f, m, R_f = self._wrist
            w = self._w = np.concatenate((R_f @ f, R_f @ m))
        return w

    @property
    def disturbance(self) -> np.ndarray:
        """(6,) the grasp wrench this robot measures minus the one it commands (what it feels
        beyond its share; zero before the grasp)."""
        return self._disturbance(self.wrench_meas)

    def _disturbance(self, w) -> np.ndarray:
        """:attr:`disturbance` for the measured wrench ``w`` (6,)."""
        if self._rhs is None:
            return np.zeros(6)
        return w - self._w_cmd

    def _commanded(self) -> np.ndarray:
        """(N, 6) the grasp wrenches of the last cycle's split (world axes, about the grasps)."""
        if self._rhs is None:
            return np.zeros((self.n, 6))
        return self.share.split_rhs(*self._rhs)

    def step(self, step: int, t: float, q, v, ft_force, ft_torque, grasped: bool) -> np.ndarray:
        """Torques (nv,) for this servo cycle."""
        self.t = t
        self._listen(step, t)
        if grasped and self.t_grasp is None and self.mode == MODE_APPROACH:
            self._on_grasp(q, t)
        self._watchdog(t)
        task = self.task
        ft_force, ft_torque = self.tare.reading(ft_force, ft_torque, grasped)
        # the wrist sensor's reading with the flange's rotation known now (the last cycle's):
        # rotated into world axes only when needed (wrench_meas)
        np.copyto(self._R_flange, task.R_flange)
        self._wrist, self._w = (ft_force, ft_torque, self._R_flange), None
        if self.t_grasp is None:
            if self.hold is None:
                self.hold = self.model.frame_pose(q, "flange")
            task.set_target(*self.hold)
            tau = self._reflex(t, q, v, self._observed(q, v, self.ctl.compute(q, v)))
            self._publish(step, t)
            return tau
        self.load_gain = smoothstep((t - self.t_grasp) / self.mission.ramp_time)
        if self.mode == MODE_CARRY:
            if self.leader:
                ch = self.bus.channel
                if self.playout == 0.0:  # naive scheme: the leader uses its command at once
                    self.buffer.push(self._leader_command(t))
                elif (pub := ch.publishes(step)) or self.admittance is not None:
                    # only published samples are executed: the internal-force loop runs at the
                    # bus rate; the admittance integrates every cycle
                    self._leader_command(t, loop=pub, loop_dt=ch.period_steps * ch.dt)
            ref = self.buffer.at(t)
            if ref is None:  # no command yet: hold the load where it is
                m = self.mission
                x_d, R_d, v_d, a_d = m.object_pos, m.object_R, np.zeros(6), np.zeros(6)
                t_corr, m_corr = np.zeros(self.share.n_members), np.zeros(self.share.n_moments)
            else:
                x_d, R_d, v_d, a_d, c = ref
                t_corr, m_corr = c.tensions, c.moments
            s = self.load_gain  # (1 once ramped: the product would be a copy)
            self._t_cmd = (s * self.mission.tensions if s != 1.0 else self.mission.tensions) + t_corr
            self._m_cmd = m_corr
        else:
            x_d, R_d, v_d, a_d, self._t_cmd, self._m_cmd = self._stop_command(t)
        self._x_d, self.R_d = x_d, R_d
        # (trusted values: made here or decoded from validated messages, copied into the arrays
        # the task's compiled form views; set_target's checks cost ~10 µs a cycle)
        np.copyto(task.x_d, x_d)
        np.copyto(task.R_d, R_d)
        np.copyto(task.v_d, v_d)
        np.copyto(task.a_d, a_d)
        task.command = None
        sp = self._wrenches  # the split's inputs for this cycle
        sp.gain[0] = self.load_gain
        np.copyto(sp.tensions, self._t_cmd)
        np.copyto(sp.moments, self._m_cmd)
        tau = self._observed(q, v, self.ctl.compute(q, v))
        self._rhs = (task.R, sp.b)  # every robot's split, if needed (bus rate): _commanded()
        self._w_cmd = sp.W[6:]  # what it commands at its grasp: _disturbance
        if self.reference is not None and self.mode == MODE_CARRY and self.load_gain >= 1.0 \
                and self.mission.gains.ki_pos > 0.0:  # (the leader on a path)
            ki = self.mission.gains.ki_pos  # (the error to the uncorrected reference)
            integrate_error(self.error_integral, task.x - (x_d + ki * self.error_integral), ki,
                            self.dt)
        if self.accel is not None:
            self.accel.update(task.twist)
        tau = self._reflex(t, q, v, tau)
        self._publish(step, t)
        return tau

    def _reflex(self, t: float, q, v, tau) -> np.ndarray:
        """The torques through this robot's reflexes (the task error: its servo's position
        error, m); a protective stop is a fault (the team stops the load), and it resumes."""
        rf, task = self.reflexes, self.task
        err = float(np.linalg.norm(task.error[:3]))
        if rf.resume_when_clear(t, v, err) and self.stop_ref is not None and \
                self.mode != MODE_CARRY:  # hold the load where the stop left it (no jump)
            self.stop_ref = (t - self.mission.stop_time, task.x.copy(), task.R.copy(),
                             np.zeros(6), np.zeros(self.share.n_members),
                             np.zeros(self.share.n_moments))
            self.mode = MODE_STOPPED
        was = rf.stopped
        tau = rf.apply(t, q, v, tau, err)
        if rf.stopped and not was:
            self._fault(f"protective stop ({rf.stop_cause})", t)
        return tau

    def _observed(self, q, v, tau) -> np.ndarray:
        """The controller's torques ``tau`` less the disturbance observer's estimate (when on),
        within the torque limits."""
        obs = self.observer
        if obs is None:
            return tau
        return obs.observe(self.ctl.data, v, tau, self.wrench_meas, "flange",
                           self.model.limits.tau)

    def _on_grasp(self, q, t: float) -> None:
        p_f, R_f = self.model.frame_pose(q, "flange")
        m = self.mission
        grasp = GraspFrame.from_poses(p_f, R_f, m.object_pos, m.object_R)
        self.task.set_grasp(grasp)
        self._own = self.share.own_map(self.index, -grasp.R.T @ grasp.p)  # flange − O, load axes
        # rows at O (the task's wrench), then about the grasp (the disturbance's reference)
        self._wrenches.rows = np.vstack((self._own, self.share.own_map(self.index, np.zeros(3))))
        self.t_grasp = t
        self.mode = MODE_CARRY if self.fault is None else MODE_STOPPED
        self.stop_ref = (t, m.object_pos.copy(), m.object_R.copy(), np.zeros(6),
                         np.zeros(self.share.n_members), np.zeros(self.share.n_moments))
        self.heard = {k: t for k in self.heard}  # the watchdog starts at the grasp
        if self.admittance is not None:
            self.admittance.reset(m.object_pos, m.object_R)
        self.task.x, self.task.R = m.object_pos.copy(), m.object_R.copy()

    @property
    def x_d(self) -> np.ndarray:
        return self._x_d
