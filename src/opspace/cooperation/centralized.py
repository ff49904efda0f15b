"""Centralized cooperative control (the fixed-base PUMA reference, Khatib 1988 / Williams &
Khatib 1993): one controller sees every robot's joints and wrist sensor and commands all of them.

Each servo cycle:

1. the load's pose and twist: the mean of the robots' estimates through their grasps;
2. one object-level servo ``F* = ẍ_d − k_p e − k_v ė`` at the load's operational point O;
3. the augmented object's force ``F_⊕ = Λ_⊕ F* + μ_⊕ + p_⊕`` is produced as
   ``Σ_i (Λ_i F* + μ_i + p_i) + Σ_i W_i``: every robot carries its own dynamics at O (its level-1
   operational-space force) and applies a grasp wrench ``W_i``; the grasp wrenches are
   ``[f; m] = G⁻¹ [Λ_L F* + μ_L + p_L; t_cmd; m_cmd]`` (virtual linkage, surface contacts);
4. the internal forces measured by the wrist sensors close the loop on the desired ones:
   ``t_cmd = t_d + k_f (t_d − t) + k_i ∫ (t_d − t) dt`` (internal moments to zero likewise);
5. each robot's torques ``Γ_i = J_o,iᵀ F_i + N_iᵀ Γ_posture`` from its whole-body controller,
   less its joint-space disturbance observer's estimate (the decentralized robots' own,
   :mod:`opspace.cooperation.observer`); the wrist sensors are tared before the grasp
   (``CarryGains.tare_time``).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from opspace._math import cross3
from opspace.cooperation.augmented import AugmentedObject
from opspace.cooperation.grasp import GraspFrame, LoadShare, SplitWrenches
from opspace.cooperation.mission import Mission, integrate_error
from opspace.cooperation.observer import WristTare, observer_for
from opspace.errors import StateError
from opspace.model import RobotModel
from opspace.recipes import carry_controller


class InternalForceLoop:
    """PI regulation of the internal forces (tensions N, internal moments N·m) on their desired
    values; ``integral`` (n_members + n_moments,) is the loop's integral term, clipped to
    ±``limit``."""

    def __init__(self, n_members: int, n_moments: int, kf: float, ki: float, dt: float,
                 limit: float = 200.0):
        self.kf, self.ki, self.dt, self.limit = float(kf), float(ki), float(dt), float(limit)
        self.n_members = int(n_members)
        self.integral = np.zeros(n_members + n_moments)  # [tensions (N); moments (N·m)]

    @property
    def int_t(self) -> np.ndarray:
        return self.integral[:self.n_members]

    @property
    def int_m(self) -> np.ndarray:
        return self.integral[self.n_members:]

    def reset(self) -> None:
        self.integral = np.zeros_like(self.integral)

    def command(self, t_d, t_meas, m_meas, gain: float = 1.0, dt: float | None = None):
        """(t_cmd, m_cmd).  ``gain`` ∈ [0, 1] scales the proportional term while the load is
        taken up (ramp); the integrator runs only once ``gain`` = 1 (no wind-up in the ramp).
        ``dt``: time since the last call (s; default the servo period).

        With the error ``e = [t_d − t; −m]``: the integral ``z ← clip(z + k_i dt e, ±limit)``,
        ``[t_cmd; m_cmd] = [t_d; 0] + gain k_f e + z``."""
        nt = self.n_members
        e = np.concatenate((t_d - t_meas, -m_meas))
        if gain >= 1.0:
            step = self.ki * (self.dt if dt is None else float(dt))
            self.integral = (self.integral + step * e).clip(-self.limit, self.limit)
        cmd = gain * self.kf * e + self.integral
        cmd[:nt] += t_d
        return cmd[:nt], cmd[nt:]


def mean_rotation(Rs) -> np.ndarray:
    """Mean of nearby rotations ``Rs`` (a sequence of 3 × 3):
    ``R_0 exp(mean_k log(R_0ᵀ R_k))`` (3 × 3)."""
    R0 = Rs[0]
    if len(Rs) == 1:
        return np.array(R0, float)
    w = pin.log3(R0.T @ Rs[1])
    for R in Rs[2:]:
        w += pin.log3(R0.T @ R)
    return R0 @ pin.exp3(w / len(Rs))


_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class CentralizedController:
    """One controller for the whole team (module docstring).

    ``models``: one :class:`RobotModel` per robot (the controller's own); ``mission``: the task.
    Call :meth:`grasp` when the grippers close, :meth:`set_target` each cycle, then
    :meth:`compute` with every robot's state and wrist-sensor reading.
    """

    def __init__(self, models: list[RobotModel], mission: Mission, dt: float = 0.001):
        if len(models) != mission.n_robots:
            raise StateError(f"{mission.n_robots} robots in the mission, {len(models)} models")
        self.mission, self.dt = mission, float(dt)
        self.n = mission.n_robots
        self.ctls, self.tasks = zip(*(carry_controller(m, mission.gains) for m in models), strict=False)
        self.share = LoadShare(mission.load, mission.grasp_points)
        self.augmented = AugmentedObject(mission.load, self.n)
        g = mission.gains
        self.loop = InternalForceLoop(self.share.n_members, self.share.n_moments, g.kf, g.ki, dt)
        self.kp = np.array([g.kp_pos] * 3 + [g.kp_rot] * 3)
        kvp = 2 * np.sqrt(g.kp_pos) if g.kv_pos is None else g.kv_pos
        kvr = 2 * np.sqrt(g.kp_rot) if g.kv_rot is None else g.kv_rot
        self.kv = np.array([kvp] * 3 + [kvr] * 3)
        self._kin = [(m.pin_model, m.pin_model.createData(), m.frame_id("flange")) for m in models]
        self.grasped = False
        self.load_gain = 0.0  # 0 → 1 during the ramp after the grasp
        self.tensions_d = mission.tensions.copy()
        self.x_d, self.R_d = np.zeros(3), np.eye(3)
        self.v_d, self.a_d = np.zeros(6), np.zeros(6)
        self.error_integral = np.zeros(3)  # ∫ (x − x_d) dt once ramped up (m·s)
        # last cycle, for logs
        self.x, self.R, self.twist = np.zeros(3), np.eye(3), np.zeros(6)
        self.F_star = np.zeros(6)
        self.tensions, self.internal_moments = np.zeros(self.share.n_members), np.zeros(0)
        self.measured = np.zeros((self.n, 6))
        self.hold = [None] * self.n
        self.tares = [WristTare(round(g.tare_time / dt)) for _ in models]
        self.observers = [observer_for(m, g, dt) for m in models]

    def _flange(self, k: int, q, v):
        """Robot k's flange: position (3,), rotation (3 × 3) and the pinocchio SE3 (a copy)."""
        pm, pd, fid = self._kin[k]
        pin.forwardKinematics(pm, pd, q, v)
        oMf = pin.updateFramePlacement(pm, pd, fid)
        return oMf.translation.copy(), oMf.rotation.copy(), oMf

    def grasp(self, qs) -> None:
        """The grippers closed: fix each robot's grasp frame from its own flange pose and the
        load's nominal pose (mission)."""
        maps, self._grasps = [], []
        for k, q in enumerate(qs):
            p_f, R_f, _ = self._flange(k, q, np.zeros(len(q)))
            g = GraspFrame.from_poses(p_f, R_f, self.mission.object_pos, self.mission.object_R)
            self.tasks[k].set_grasp(g)
            self._grasps.append(pin.SE3(g.R, g.p))  # the load's frame in the flange's
            maps.append(self.share.own_map(k, -g.R.T @ g.p))  # flange − O in load axes
        # split → every robot's grasp wrench expressed at O (load axes), one product per cycle
        self._split_at_O = np.vstack(maps)
        self._wrenches = SplitWrenches(self.share, self._split_at_O)
        self.grasped = True
        self.loop.reset()

    def set_target(self, x_d, R_d, v_d=None, a_d=None) -> None:
        self.x_d, self.R_d = np.asarray(x_d, float), np.asarray(R_d, float)
        self.v_d = np.zeros(6) if v_d is None else np.asarray(v_d, float)
        self.a_d = np.zeros(6) if a_d is None else np.asarray(a_d, float)

    def estimate(self, qs, vs):
        """The load's pose and twist from all robots' kinematics: (x (3,) m, R (3 × 3),
        twist (6,) [m/s; rad/s], flange rotations (N, 3, 3)).

        Each robot k sees the load through its grasp: ``x_k = p_f + R_f p_fO``, ``R_k = R_f R_fO``,
        ``v_k = v_f + ω_f × (x_k − p_f)``, ``ω_k = ω_f``; the estimate is their mean (positions
        and twists averaged, rotations by :func:`mean_rotation`)."""
        n = self.n
        xs, twists = np.empty((n, 3)), np.empty((n, 6))
        Rs, R_fs = np.empty((n, 3, 3)), np.empty((n, 3, 3))
        for k in range(n):
            pm, pd, fid = self._kin[k]
            pin.forwardKinematics(pm, pd, qs[k], vs[k])
            oMf = pin.updateFramePlacement(pm, pd, fid)
            oMo = oMf * self._grasps[k]  # the load's frame seen through robot k's grasp
            tw = pin.getFrameVelocity(pm, pd, fid, _LWA)  # the flange's [v_f; ω_f], world axes
            xs[k], Rs[k], R_fs[k] = oMo.translation, oMo.rotation, oMf.rotation
            twists[k, :3] = tw.linear + cross3(tw.angular, xs[k] - oMf.translation)
            twists[k, 3:] = tw.angular
        return xs.mean(axis=0), mean_rotation(Rs), twists.mean(axis=0), R_fs

    def compute(self, qs, vs, wrist) -> list[np.ndarray]:
        """Torques (one (nv,) per robot). ``wrist``: per robot (ft_force, ft_torque) readings
        (sensor axes = flange axes)."""
        wrist = [t.reading(f, m, self.grasped) for t, (f, m) in zip(self.tares, wrist,
                                                                      strict=True)]
        if not self.grasped:  # before the grasp: every robot holds its flange where it is
            out = []
            for k, (q, v) in enumerate(zip(qs, vs, strict=False)):
                if self.hold[k] is None:
                    self.hold[k] = self._flange(k, q, np.zeros(len(q)))[:2]
                task = self.tasks[k]
                task.set_target(*self.hold[k])
                task.set_wrench(np.zeros(6))
                f, m = wrist[k]  # (the flange's rotation of the last cycle)
                W = np.concatenate((task.R_flange @ f, task.R_flange @ m))
                out.append(self._observed(k, v, self.ctls[k].compute(q, v), W))
            return out
        x, R, tw, R_fs = self.estimate(qs, vs)
        # the object servo at O: F* = ẍ_d − k_p e − k_v (ẋ − ẋ_d), e = [x − x_d + k_i z;
        # log(R R_dᵀ)] with z = ∫ (x − x_d) dt once ramped up (CarryGains.ki_pos)
        ki = self.mission.gains.ki_pos if self.mission.path is not None else 0.0
        if ki > 0.0 and self.load_gain >= 1.0:
            integrate_error(self.error_integral, x - self.x_d, ki, self.dt)
        error = np.concatenate((x - self.x_d + ki * self.error_integral,
                                pin.log3(R @ self.R_d.T)))
        F_star = self.a_d - self.kp * error - self.kv * (tw - self.v_d)
        # wrist sensors (flange axes) → world axes: [R_f f; R_f m] per robot
        meas = self.measured = np.array([np.concatenate((R_f @ f, R_f @ m))
                                         for R_f, (f, m) in zip(R_fs, wrist, strict=True)])
        t_meas, m_meas = self.share.internal(R, meas)
        g = self.load_gain
        t_cmd, m_cmd = self.loop.command(g * self.tensions_d, t_meas, m_meas, gain=g)
        _, W_O = self._wrenches(R, tw, F_star, g, t_cmd, m_cmd)  # [f_k; m_k] at O (world)
        self.x, self.R, self.twist, self.F_star = x, R, tw, F_star
        self.tensions, self.internal_moments = t_meas, m_meas
        out = []
        for k in range(self.n):
            task = self.tasks[k]
            # trusted values made here (set_command / set_wrench validate: ~5 µs each)
            task.command, task.error = F_star, error
            task.wrench = W_O[6 * k:6 * k + 6]
            out.append(self._observed(k, vs[k], self.ctls[k].compute(qs[k], vs[k]), meas[k]))
        return out

    def _observed(self, k: int, v, tau, wrench) -> np.ndarray:
        """Robot k's torques ``tau`` less its disturbance observer's estimate (when on), within
        the torque limits; ``wrench`` (6,): its wrist sensor's, world axes."""
        obs = self.observers[k]
        if obs is None:
            return tau
        return obs.observe(self.ctls[k].data, v, tau, wrench, "flange", self.ctls[k].tau_limit)
