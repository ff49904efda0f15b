"""Joint-space posture potentials: nominal posture, joint-limit avoidance, base/arm coordination."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from opspace import backend
from opspace._math import skew
from opspace._validate import HeldArray, finite_vector, held_entry, number
from opspace.behaviors.base import Behavior, joint_inertia
from opspace.errors import ConfigError
from opspace.model import RobotData, RobotModel


class NominalPosture(Behavior):
    """Attraction to a nominal configuration: ``V = ½ Σ_i k_i m_i (q ⊖ q_nom)_i²`` (J).

    ``k`` (1/s²) is a scalar or one bandwidth² per velocity coordinate (0 leaves a joint free),
    ``m_i = A_ii(q_nom)`` (kg·m², kg); ``⊖`` is Pinocchio's ``difference`` so free/ball joints are
    handled on their manifold. ``stiffness`` = ``k m`` (N·m/rad, N/m).
    """

    name = "nominal_posture"
    q_nominal = HeldArray()  # (nq,)
    stiffness = HeldArray()  # (nv,) N·m/rad, N/m

    def __init__(self, model: RobotModel, q_nominal, k: float | np.ndarray = 25.0):
        self.model = model
        self.q_nominal = finite_vector(q_nominal, model.nq, "q_nominal")
        k = np.broadcast_to(np.asarray(k, dtype=float), (model.nv,)).copy()
        if not np.all(np.isfinite(k)) or np.any(k < 0):
            raise ConfigError(f"{self.name}: k must be finite and ≥ 0, got {k}")
        self.k = k
        self.stiffness = k * joint_inertia(model, self.q_nominal)

    def _err(self, data: RobotData) -> np.ndarray:
        return pin.difference(self.model.pin_model, self.q_nominal, data.q)

    def potential(self, data: RobotData) -> float:
        e = self._err(data)
        return 0.5 * float(e @ (self.stiffness * e))

    def gradient(self, data: RobotData) -> np.ndarray:
        return self.stiffness * self._err(data)

    def compiled(self, data: RobotData):
        return backend.spec.NominalSpec(self.q_nominal, self.stiffness)


class BaseArmCoordination(Behavior):
    """Macro/mini coordination: the base keeps the effector at the arm's nominal reach.

    ``V = ½ K_b ‖r(q) − r_nom‖² + ½ K_h ‖h(q) − h_nom‖² + ½ Σ_arm k_a m_i (q_i − q_nom,i)²`` (J):

    - ``r = [R_bᵀ (p_e − p_b)]_xy``: the effector's horizontal position in the base frame (m),
    - ``h = [R_bᵀ R_e u]_xy``: the heading of an effector axis ``u`` (the most horizontal one at
      the nominal posture) in the base frame (unit-less, ≈ rad for small errors),

    with their values at the arm's nominal posture, ``K_b = k_b M`` (N/m, ``M`` the robot's mass)
    and ``K_h = k_b I_yaw`` (N·m, ``I_yaw`` the whole robot's inertia about the vertical axis).
    In the null space of an effector task the first two terms place the vehicle (macro) under the
    effector, the last brings the arm (mini) back to its nominal posture: the base carries the
    effector beyond the arm's reach while the fast arm does the task.

    Gradients: ``∂r/∂q = [R_bᵀ (J_e,lin − J_b,lin + [p_e − p_b]× J_b,ang)]_xy`` and
    ``∂h/∂q = [−R_bᵀ [R_e u]× (J_e,ang − J_b,ang)]_xy``.
    """

    name = "base_arm_coordination"
    K_base = held_entry("K", 0, "``K_b`` (N/m)")
    K_heading = held_entry("K", 1, "``K_h`` (N·m)")
    u = HeldArray((3,))  # the effector axis whose heading is kept
    r_nominal = HeldArray((2,))  # m
    h_nominal = HeldArray((2,))

    def __init__(self, model: RobotModel, arm_joints: list[str], q_arm_nominal, *,
                 k_base: float = 4.0, k_arm: float = 16.0, base_frame: str = "base",
                 effector_frame: str = "ee"):
        k_base = number(k_base, f"{self.name}: k_base (1/s²)", 0.0, 1e8)
        k_arm = number(k_arm, f"{self.name}: k_arm (1/s²)", 0.0, 1e8)
        idx = [model.dof_index(j) for j in arm_joints]
        q_nom = model.neutral()
        q_nom[idx] = finite_vector(q_arm_nominal, len(idx), "q_arm_nominal")
        k = np.zeros(model.nv)
        k[idx] = k_arm
        self.arm = NominalPosture(model, q_nom, k)
        self.arm_index = np.array(idx)
        self.base_frame = model.frame_id(base_frame)
        self.effector_frame = model.frame_id(effector_frame)
        data = model.create_data().update(q_nom)
        _, Rb = data.frame_pose(self.base_frame)
        _, Re = data.frame_pose(self.effector_frame)
        self.u = np.eye(3)[int(np.argmax(np.linalg.norm((Rb.T @ Re)[:2], axis=0)))]
        self.r_nominal, self.h_nominal = self._rh(data)
        A = model.mass_matrix(q_nom)
        base_dofs = [i for i in range(model.nv) if i not in set(idx)]
        self.K = np.array([k_base * (float(A[0, 0]) if base_dofs else 0.0),  # [K_b, K_h]
                           k_base * (float(A[base_dofs[-1], base_dofs[-1]]) if base_dofs else 0.0)])

    def _rh(self, data: RobotData) -> tuple[np.ndarray, np.ndarray]:
        pb, Rb = data.frame_pose(self.base_frame)
        pe, Re = data.frame_pose(self.effector_frame)
        return (Rb.T @ (pe - pb))[:2], (Rb.T @ (Re @ self.u))[:2]

    def potential(self, data: RobotData) -> float:
        r, h = self._rh(data)
        er, eh = r - self.r_nominal, h - self.h_nominal
        return 0.5 * (self.K_base * float(er @ er) + self.K_heading * float(eh @ eh)) + \
            self.arm.potential(data)

    def gradient(self, data: RobotData) -> np.ndarray:
        pb, Rb = data.frame_pose(self.base_frame)
        pe, Re = data.frame_pose(self.effector_frame)
        Jb, Je = data.jacobian(self.base_frame), data.jacobian(self.effector_frame)
        d, w = pe - pb, Re @ self.u
        dr = (Rb.T @ (Je[:3] - Jb[:3] + skew(d) @ Jb[3:]))[:2]
        dh = (-Rb.T @ (skew(w) @ (Je[3:] - Jb[3:])))[:2]
        er = (Rb.T @ d)[:2] - self.r_nominal
        eh = (Rb.T @ w)[:2] - self.h_nominal
        return self.K_base * (dr.T @ er) + self.K_heading * (dh.T @ eh) + self.arm.gradient(data)

    def compiled(self, data: RobotData):
        return backend.spec.CoordinationSpec(self.base_frame, self.effector_frame, self.u,
                                             self.r_nominal, self.h_nominal, self.K,
                                             self.arm.compiled(data))


class JointLimitAvoidance(Behavior):
    """Quadratic barrier inside each joint's range: with the activation band ``margin`` (rad/m),

    ``V = ½ k Σ_i m_i [max(0, q_i − (u_i − margin))² + max(0, (l_i + margin) − q_i)²]`` (J),

    ``k`` in 1/s², ``m_i = A_ii`` at the neutral configuration. Acts on one-dimensional joints
    with finite limits only.
    """

    name = "joint_limits"
    upper_on = HeldArray()  # (n,) rad or m: the barrier's activation points
    lower_on = HeldArray()
    stiffness = HeldArray()  # (n,) N·m/rad, N/m

    def __init__(self, model: RobotModel, margin: float = 0.15, k: float = 200.0):
        margin = number(margin, f"{self.name}: margin (rad, m)", 0.0, 1e3, lo_open=True)
        k = number(k, f"{self.name}: k (1/s²)", 0.0, 1e8)
        pm = model.pin_model
        iq, iv = [], []
        for j in range(1, pm.njoints):
            jm = pm.joints[j]
            if jm.nq == 1 and jm.nv == 1:
                if np.isfinite(model.limits.q_lower[jm.idx_q]) and \
                        np.isfinite(model.limits.q_upper[jm.idx_q]):
                    iq.append(jm.idx_q)
                    iv.append(jm.idx_v)
        self.iq, self.iv = np.array(iq, dtype=int), np.array(iv, dtype=int)
        lo, hi = model.limits.q_lower[self.iq], model.limits.q_upper[self.iq]
        m = np.minimum(margin, 0.5 * (hi - lo))
        self.upper_on, self.lower_on = hi - m, lo + m
        self.k, self.nv = float(k), model.nv
        self.stiffness = self.k * joint_inertia(model)[self.iv]

    def _excess(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        qi = q[self.iq]
        return np.maximum(0.0, qi - self.upper_on), np.maximum(0.0, self.lower_on - qi)

    def potential(self, data: RobotData) -> float:
        up, lo = self._excess(data.q)
        return 0.5 * float(self.stiffness @ (up * up + lo * lo))

    def gradient(self, data: RobotData) -> np.ndarray:
        up, lo = self._excess(data.q)
        g = np.zeros(self.nv)
        g[self.iv] = self.stiffness * (up - lo)
        return g

    def compiled(self, data: RobotData):
        return backend.spec.LimitsSpec(self.iq, self.iv, self.upper_on, self.lower_on,
                                       self.stiffness)
