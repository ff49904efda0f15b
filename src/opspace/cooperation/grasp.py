"""One robot's part in carrying: the load's operational point as its task, and its grasp wrench.

:class:`ObjectTask` is the level-1 task of a robot that holds the load rigidly.  Its coordinates
are those of the load's operational point O (the load's centre of mass), reached through the
robot's own grasp: ``p_O = p_f + R_f p_fO``, ``R_O = R_f R_fO`` with ``(p_fO, R_fO)`` the load's
frame in the robot's flange frame, fixed at grasp time (:class:`GraspFrame`).  So the robot
estimates the load's pose and twist from its own kinematics only, and its task Jacobian is
``J_o = T(r) J_f`` (:func:`~opspace.cooperation.augmented.object_point_jacobian`).

In the whole-body controller, level 1 gives ``F = Λ_i F* + μ_i + p_i`` (the robot carries its own
dynamics at O); :meth:`ObjectTask.blend_force` adds the robot's grasp wrench on the load,
expressed at O.  With ``Σ_i`` of the grasp wrenches equal to ``Λ_L F* + μ_L + p_L`` the team's
net force is the augmented object's ``F_⊕ = Λ_⊕ F* + μ_⊕ + p_⊕``.

:class:`LoadShare` splits the load's own wrench and the desired internal forces into grasp
wrenches with the virtual linkage (built once, in the load's frame: the grasp points are fixed
on the load), and measures internal forces from grasp wrenches.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from opspace import backend
from opspace._math import cross3, skew
from opspace._validate import HeldArray, finite_array, finite_vector
from opspace.cooperation.augmented import RigidLoad, object_point_jacobian
from opspace.cooperation.virtual_linkage import VirtualLinkage
from opspace.errors import ConfigError
from opspace.model import RobotData
from opspace.tasks.base import Task, gain, gains


class GraspFrame:
    """The load's frame in the grasp (flange) frame: ``p_fO`` (3,) m, ``R_fO`` (3 × 3)."""

    def __init__(self, p_fo=(0.0, 0.0, 0.0), R_fo=None):
        self.p = finite_vector(p_fo, 3, "p_fO").copy()
        self.R = np.eye(3) if R_fo is None else finite_array(R_fo, (3, 3), "R_fO").copy()

    @classmethod
    def from_poses(cls, p_f, R_f, p_o, R_o) -> GraspFrame:
        """From the flange pose and the load's pose (world) at grasp time."""
        R_f = np.asarray(R_f, float)
        return cls(R_f.T @ (np.asarray(p_o, float) - np.asarray(p_f, float)), R_f.T @ R_o)

    def object_pose(self, p_f, R_f) -> tuple[np.ndarray, np.ndarray]:
        return p_f + R_f @ self.p, R_f @ self.R


class ObjectTask(Task):
    """Level-1 task of one robot holding the load: the load's pose at O through its own grasp.

    ``F* = ẍ_d − k_p e − k_v (ẋ − ẋ_d)`` with ``e = [p_O − p_d; log(R_O R_dᵀ)]`` from the robot's
    own estimate of the load (``error``), unless :attr:`command` gives ``F*`` (a central
    controller: ``error`` is then its error, from the team's estimate).
    ``wrench``: the grasp wrench (6,) at O added to ``F`` — fixed by :meth:`set_wrench`, or, with
    a ``split`` (:class:`SplitWrenches`, whose first six rows are this robot's grasp wrench at O),
    computed after ``F*`` from the load's dynamics: ``split.update(R, twist, F*)``.

    Its compiled form (``opspace.backend.spec.ObjectSpec``) views the arrays below (targets,
    gains, outputs and the split's): they are kept for good, assignments copy into them. Set
    ``split`` before the controller's first cycle (the kernel's plan is made then).
    """

    dim = 6
    x_d = HeldArray((3,))  # m
    R_d = HeldArray((3, 3))
    v_d = HeldArray((6,))  # [m/s; rad/s]
    a_d = HeldArray((6,))  # [m/s²; rad/s²]
    error = HeldArray((6,))  # m, rad
    F_star = HeldArray((6,))  # m/s², rad/s²
    wrench = HeldArray((6,))  # N, N·m at O
    F_command = HeldArray((6,))  # a commander's F* (when ``command`` is set)
    # the robot's estimate of the load at the last compute
    x = HeldArray((3,))
    R = HeldArray((3, 3))
    twist = HeldArray((6,))
    p_flange = HeldArray((3,))
    R_flange = HeldArray((3, 3))
    # the robot's operational space at O at the last compute (blend_force): Λ_i, F
    Lambda = HeldArray((6, 6))
    force = HeldArray((6,))
    grasp_p = HeldArray((3,))  # the grasp (GraspFrame) as the kernel views it
    grasp_R = HeldArray((3, 3))
    kp_pos = gain(0, "position stiffness (1/s²)")
    kv_pos = gain(1, "position damping (1/s)")
    kp_rot = gain(2, "orientation stiffness (1/s²)")
    kv_rot = gain(3, "orientation damping (1/s)")

    def __init__(self, frame: str = "flange", kp_pos: float = 64.0, kp_rot: float = 64.0,
                 kv_pos: float | None = None, kv_rot: float | None = None,
                 name: str = "object", split: SplitWrenches | None = None):
        self.frame, self.name = frame, name
        self.gains = np.array(gains(kp_pos, kv_pos, f"{name}.position")
                              + gains(kp_rot, kv_rot, f"{name}.orientation"))
        self.set_grasp(GraspFrame())
        self.x_d, self.R_d = np.zeros(3), np.eye(3)
        self.v_d, self.a_d = np.zeros(6), np.zeros(6)
        self.error = np.zeros(6)
        self.F_star = np.zeros(6)
        self.wrench = np.zeros(6)
        self.F_command = np.zeros(6)
        self._commanding = np.zeros(1)  # 1: F_command is F* (a commander's), 0: own servo
        self.split = split
        self._fid: int | None = None
        self.x, self.R, self.twist = np.zeros(3), np.eye(3), np.zeros(6)
        self.p_flange, self.R_flange = np.zeros(3), np.eye(3)
        self.Lambda, self.force = np.zeros((6, 6)), np.zeros(6)

    @property
    def command(self) -> np.ndarray | None:
        """A commander's ``F*`` (6,) (m/s², rad/s²), or None (the robot's own servo). Assigning
        is the trusted servo-loop path (finite check only); :meth:`set_command` validates."""
        return self.F_command if self._commanding[0] else None

    @command.setter
    def command(self, F_star) -> None:
        if F_star is None:
            self._commanding[0] = 0.0
        else:
            self.F_command = F_star
            self._commanding[0] = 1.0

    def set_grasp(self, grasp: GraspFrame) -> None:
        self.grasp = grasp
        self.grasp_p, self.grasp_R = grasp.p, grasp.R

    def set_target(self, x_d, R_d, v_d=None, a_d=None) -> None:
        """Desired load pose, twist [v; ω] and acceleration [a; α] (world, SI)."""
        self.x_d = finite_vector(x_d, 3, f"{self.name}.x_d")
        self.R_d = finite_array(R_d, (3, 3), f"{self.name}.R_d")
        self.v_d = np.zeros(6) if v_d is None else finite_vector(v_d, 6, f"{self.name}.v_d")
        self.a_d = np.zeros(6) if a_d is None else finite_vector(a_d, 6, f"{self.name}.a_d")
        self.command = None

    def set_command(self, F_star, error=None) -> None:
        """Use this ``F*`` (6,) (m/s², rad/s²) instead of the robot's own servo; ``error`` (6,):
        the commander's pose error of the load (m, rad; kept as :attr:`error`, default 0)."""
        self.command = finite_vector(F_star, 6, f"{self.name}.F_star")
        self.error = np.zeros(6) if error is None else finite_vector(error, 6,
                                                                      f"{self.name}.error")

    def set_wrench(self, w) -> None:
        self.wrench = finite_vector(w, 6, f"{self.name}.wrench")

    def _frame_id(self, data: RobotData) -> int:
        if self._fid is None:
            self._fid = data.model.frame_id(self.frame)
        return self._fid

    def estimate(self, data: RobotData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The load's pose and twist from this robot's kinematics (``data`` updated)."""
        fid = self._frame_id(data)
        p_f, R_f = data.frame_pose(fid)
        x, R = self.grasp.object_pose(p_f, R_f)
        tw = data.jacobian(fid) @ data.v
        v = tw[:3] + cross3(tw[3:], x - p_f)
        return x, R, np.concatenate([v, tw[3:]])

    def compute(self, data: RobotData):
        fid, v = self._frame_id(data), data.v
        J = data.jacobian(fid)
        p_f, R_f = data.frame_pose(fid)
        self.p_flange, self.R_flange = p_f, R_f
        r = R_f @ self.grasp_p  # flange → O, world axes (m)
        x, R = p_f + r, R_f @ self.grasp_R
        omega = J[3:] @ v
        Jo, a = object_point_jacobian(J, data.frame_Jdot_v(fid), r, omega)
        twist = Jo @ v
        self.x, self.R, self.twist = x, R, twist
        if self._commanding[0]:  # the commander's F* (and its error: set_command)
            F = self.F_command
        else:  # F* = a_d − k_p e − k_v (ẋ − ẋ_d), per block
            e = np.empty(6)
            e[:3] = x - self.x_d
            e[3:] = pin.log3(R @ self.R_d.T)
            self.error = e
            kp, kvp, kr, kvr = self.gains
            F = self.a_d - np.array([kp, kp, kp, kr, kr, kr]) * e \
                - np.array([kvp, kvp, kvp, kvr, kvr, kvr]) * (twist - self.v_d)
        self.F_star = F
        return Jo, a, F

    def blend_force(self, F, Lambda, sensors):  # noqa: ARG002 - controller hook
        """Level-1 force ``F = Λ_i F* + μ_i + p_i`` plus the grasp wrench.  Keeps ``Λ_i``
        (``Lambda``, at O) and ``F`` (``force``) of this cycle: the robot's share of the
        augmented object, ``μ_i + p_i = F − Λ_i F*`` (:meth:`AugmentedObject.from_tasks`)."""
        self.Lambda, self.force = Lambda, F
        if self.split is not None:
            self.wrench = self.split.update(self.R, self.twist, self.F_star)[:6]
        return F + self.wrench

    def compiled(self, data: RobotData):
        sp = self.split
        split = (None, 0.0, None, None, None, None, None, None, None) if sp is None else \
            (sp.rows, sp.share.load.mass, sp.share.load.inertia, sp.share.p_L, sp.gain,
             sp.tensions, sp.moments, sp.b, sp.W)
        return backend.spec.ObjectSpec(
            self.name, self._frame_id(data), self.grasp_p, self.grasp_R, self.x_d, self.R_d,
            self.v_d, self.a_d, self.gains, self._commanding, self.F_command, self.error,
            self.F_star, self.x, self.R, self.twist, self.p_flange, self.R_flange, self.Lambda,
            self.force, self.wrench, *split)


def wrench_to_point(w_grasp, p_grasp, p_to) -> np.ndarray:
    """A wrench ``[f; m]`` at ``p_grasp`` expressed at ``p_to``: ``[f; m + (p_grasp − p_to) × f]``."""
    out = np.array(w_grasp, float)
    out[3:] += cross3(np.asarray(p_grasp) - np.asarray(p_to), out[:3])
    return out


class LoadShare:
    """Grasp wrenches of a rigidly held load, by the virtual linkage (surface contacts).

    ``grasp_points``: (N, 3) grasp points (flange origins) in the load's frame, m, origin at its
    centre of mass.  All maps work in the load's frame (constant ``G``, ``G⁻¹``) and take and
    return world-axis quantities, rotating with the load's orientation ``R``.
    """

    def __init__(self, load: RigidLoad, grasp_points):
        self.load = load
        self.points = finite_array(grasp_points, (np.shape(grasp_points)[0], 3), "grasp_points")
        self.linkage = VirtualLinkage(self.points, contact="surface")
        self.n = self.linkage.n_grasps
        self.n_members = self.linkage.n_members
        self.n_moments = self.linkage.n_internal_moments
        self.centroid = self.linkage.centroid  # load frame
        # the linkage's maps, used directly in the servo loop (G, G⁻¹ are constant in the load
        # frame; VirtualLinkage.grasp_forces / internal_forces check their inputs each call):
        # G⁻¹ taking the resultant moment about the centre of mass (M_c = M_O − c × F), and the
        # internal rows of G taking the wrenches grasp by grasp ([f_1; m_1; f_2; …])
        n, nt, nm = self.n, self.n_members, self.n_moments
        shift = np.eye(6 + nt + nm)
        shift[3:6, 0:3] = -skew(self.centroid)
        self._G_inv = self.linkage.G_inv @ shift
        order = np.concatenate([np.r_[3 * i:3 * i + 3, 3 * n + 3 * i:3 * n + 3 * i + 3]
                                for i in range(n)])
        self._G_int = np.array(self.linkage.G[6:])[:, order]
        self.p_L = -load.mass * load.gravity  # p_L = −m g (N, world axes): holds up the load

    def rhs(self, R, twist, F_star, gain, tensions, internal_moments=None) -> np.ndarray:
        """The right-hand side ``b = [F; M; t; m_int]`` (load axes) of the split, for the load's
        own wrench ``W_L = gain (Λ_L F* + μ_L + p_L)`` at its centre of mass and the internal
        forces ``tensions`` (N), ``internal_moments`` (N·m, load axes; None = 0).

        With the load's orientation ``R``, twist ``[v; ω]`` (world axes) and ``F* = [a*; α*]``
        (m/s², rad/s²), in load axes (``α_b = Rᵀ α*``, ``ω_b = Rᵀ ω``):
        ``F = gain Rᵀ (m a* + p_L)`` (N, ``p_L = −m g``),
        ``M = gain (I_c α_b + ω_b × I_c ω_b)`` (N·m, ``I_c`` the inertia about the centre of
        mass, load axes)."""
        load = self.load
        alpha_b, omega_b = R.T @ F_star[3:], R.T @ twist[3:]
        b = np.empty(6 + self.n_members + self.n_moments)
        b[:3] = gain * (R.T @ (load.mass * F_star[:3] + self.p_L))
        b[3:6] = gain * (load.inertia @ alpha_b + cross3(omega_b, load.inertia @ omega_b))
        b[6:6 + self.n_members] = tensions
        b[6 + self.n_members:] = 0.0 if internal_moments is None else internal_moments
        return b

    def split_rhs(self, R, b) -> np.ndarray:
        """(N, 6) grasp wrenches ``[f_i; m_i]`` (world axes, moment about grasp i) of the
        load-frame right-hand side ``b`` (:meth:`rhs`): ``[f; m] = G⁻¹ b`` rotated by ``R``."""
        n = self.n
        x = (self._G_inv @ b).reshape(2 * n, 3) @ R.T  # rows f_1 … f_N, m_1 … m_N (world)
        out = np.empty((n, 6))
        out[:, :3], out[:, 3:] = x[:n], x[n:]
        return out

    def split(self, R, W, tensions, internal_moments=None) -> np.ndarray:
        """(N, 6) grasp wrenches ``[f_i; m_i]`` on the load (world axes, moment about grasp i)
        whose resultant at the centre of mass is ``W`` (6,) and whose internal forces are
        ``tensions`` (n_members,) N and ``internal_moments`` (N·m, load axes; None = 0):
        ``[f; m] = G⁻¹ [F; M_c; t; m_int]`` in the load frame (M_c about the grasps' centroid)."""
        nt = self.n_members
        b = np.empty(6 + nt + self.n_moments)
        b[:3] = W[:3] @ R  # = Rᵀ W: load axes
        b[3:6] = W[3:] @ R
        b[6:6 + nt] = tensions
        b[6 + nt:] = 0.0 if internal_moments is None else internal_moments
        return self.split_rhs(R, b)

    def own_map(self, i: int, s) -> np.ndarray:
        """(6 × len(b)) map from :meth:`rhs` to grasp i's wrench expressed at the centre of mass,
        load axes: ``[f_i; m_i + s × f_i]`` with ``s`` (3,) = grasp point − centre of mass in
        load axes (m): constant for a rigid grasp, so one product per servo cycle."""
        n = self.n
        rows = self._G_inv[np.r_[3 * i:3 * i + 3, 3 * n + 3 * i:3 * n + 3 * i + 3]]
        T = np.eye(6)
        T[3:, :3] = skew(np.asarray(s, float))
        return T @ rows

    def internal(self, R, wrenches) -> tuple[np.ndarray, np.ndarray]:
        """Internal forces (tensions N, internal moments N·m in load axes) of grasp wrenches
        (N, 6) [f; m about each grasp] in world axes: the internal rows of ``G [f; m]``."""
        w = np.asarray(wrenches, float)
        x = self._G_int @ (w.reshape(2 * self.n, 3) @ R).ravel()
        return x[:self.n_members], x[self.n_members:]

    def resultant(self, R, x, wrenches, grasp_world) -> np.ndarray:
        """Net wrench (6,) of grasp wrenches on the load, at its centre of mass ``x`` (world)."""
        w = np.asarray(wrenches, float)
        f = w[:, :3].sum(axis=0)
        m = w[:, 3:].sum(axis=0) + np.cross(np.asarray(grasp_world) - x, w[:, :3]).sum(axis=0)
        return np.concatenate([f, m])


class SplitWrenches:
    """Grasp wrenches of a split, per servo cycle: ``(b, W)`` with ``b`` the right-hand side
    :meth:`LoadShare.rhs` and ``W`` every 3-row block of ``rows @ b`` rotated by the load's
    ``R`` into world axes (N, N·m). ``rows`` (3 k × len(b)): e.g. one robot's
    :meth:`LoadShare.own_map` (its grasp wrench at O), or a centralized controller's maps of
    every robot stacked.

    Its inputs ``gain`` (1,), ``tensions`` (N), ``moments`` (N·m, load axes) and ``rows`` and
    its outputs ``b``, ``W`` are arrays kept for good (an :class:`ObjectTask`'s compiled form
    views them): set them by assignment (copied in), then :meth:`update`."""

    rows = HeldArray()
    gain = HeldArray((1,))
    tensions = HeldArray()
    moments = HeldArray()
    b = HeldArray()
    W = HeldArray()

    def __init__(self, share: LoadShare, rows):
        self.share = share
        self.rows = finite_array(rows, (np.shape(rows)[0], 6 + share.n_members + share.n_moments),
                                 "rows")
        self.gain = np.zeros(1)
        self.tensions, self.moments = np.zeros(share.n_members), np.zeros(share.n_moments)
        self.b = np.zeros(self.rows.shape[1])
        self.W = np.zeros(self.rows.shape[0])

    def update(self, R, twist, F_star) -> np.ndarray:
        """``W`` (3 k,) for the load's orientation ``R``, twist and ``F*`` with the inputs held
        (``b`` kept too)."""
        self.b = self.share.rhs(R, twist, F_star, self.gain[0], self.tensions, self.moments)
        self.W = ((self.rows @ self.b).reshape(-1, 3) @ R.T).ravel()
        return self.W

    def __call__(self, R, twist, F_star, gain: float, tensions, internal_moments):
        """``(b, W)`` with these inputs (held for the next :meth:`update` too)."""
        self.gain[0] = gain
        self.tensions = tensions
        if internal_moments is None:
            self.moments[:] = 0.0
        else:
            self.moments = internal_moments
        return self.b, self.update(R, twist, F_star)


def check_gain(x: float, name: str, lo: float = 0.0) -> float:
    x = float(x)
    if not (np.isfinite(x) and x >= lo):
        raise ConfigError(f"{name} must be finite and ≥ {lo}, got {x}")
    return x
