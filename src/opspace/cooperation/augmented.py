"""Augmented object: N effectors rigidly holding a load, seen at the load's operational point.

Khatib, "Object manipulation in a multi-effector robot system" (ISRR 1988); Khatib et al.,
"Robots in human environments" (IJRR 1999) eqs. 10–12.  Each robot i, with its effector frame
rigidly attached to the load, moves the load's operational point O through the Jacobian

    J_o,i = T(r_i) J_i,     T(r) = [[I, −[r]×], [0, I]],     r_i = p_O − p_i   (world, m)

(``J_i``: the 6 × nv frame Jacobian of robot i's grasp frame, [linear; angular], world axes), and
its operational-space quantities at O are those of that Jacobian (:func:`opspace.dynamics.
task_space`): ``Λ_i = (J_o,i A_i⁻¹ J_o,iᵀ)⁻¹``, ``μ_i = J̄_o,iᵀ b_i − Λ_i J̇_o,i q̇_i``,
``p_i = J̄_o,iᵀ g_i``, with ``J̇_o,i q̇_i = T(r_i) J̇_i q̇_i + [ω × (ω × r_i); 0]`` (the classical
acceleration of a point fixed on the effector).  The load is a rigid body with O at its centre of
mass: ``Λ_L = diag(m I, R I_c Rᵀ)``, ``μ_L = [0; ω × (R I_c Rᵀ) ω]``, ``p_L = [−m g; 0]``.

The closed chain then obeys, at O, the additive model

    Λ_⊕ ẍ + μ_⊕ + p_⊕ = F_⊕,    Λ_⊕ = Λ_L + Σ Λ_i,  μ_⊕ = μ_L + Σ μ_i,  p_⊕ = p_L + Σ p_i,
    F_⊕ = Σ F_i,               Γ_i = J_o,iᵀ F_i  (+ null-space torques of robot i),

exactly, also for redundant robots (each robot's null-space motion does not reach O: dynamic
consistency).  ``ẍ`` = [classical linear acceleration of O; angular acceleration] (m/s², rad/s²).
``tests/test_augmented.py`` checks this against the constrained (KKT) dynamics of the closed chain.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from opspace._math import cross3, skew
from opspace._validate import finite_array, finite_vector
from opspace.dynamics import DEFAULT_RCOND, OperationalSpace, task_space
from opspace.errors import ConfigError, StateError
from opspace.model import RobotData

GRAVITY = np.array([0.0, 0.0, -9.81])
"""World gravity (m/s²) — that of the shipped scenes."""


def transport(r) -> np.ndarray:
    """``T(r)`` (6 × 6): twist at a frame origin → twist at the point ``origin + r`` (world axes).

    ``[v_O; ω] = T(r) [v; ω]`` with ``v_O = v + ω × r``.  Its transpose maps a wrench at O to
    the same wrench at the origin: ``[f; n + r × f] = T(r)ᵀ [f; n]``.
    """
    T = np.eye(6)
    T[:3, 3:] = -skew(r)
    return T


def wrench_at(f, m, frm, to) -> np.ndarray:
    """The wrench ``(f, m)`` (N, N·m) acting at point ``frm``, expressed at point ``to``:
    ``[f; m + (frm − to) × f]`` (6,)."""
    f = np.asarray(f, float)
    return np.concatenate([f, np.asarray(m, float) + cross3(np.asarray(frm) - np.asarray(to), f)])


@dataclass(frozen=True)
class LoadDynamics:
    """The load's own terms at its operational point (its centre of mass)."""

    Lambda: np.ndarray  # (6, 6) kg, kg·m²
    mu: np.ndarray  # (6,) N, N·m
    p: np.ndarray  # (6,) N, N·m


class RigidLoad:
    """A rigid load: ``mass`` (kg) and ``inertia`` (3 × 3, kg·m²) about its centre of mass in the
    load's own axes; its operational point is the centre of mass."""

    def __init__(self, mass: float, inertia, gravity=GRAVITY):
        mass = float(mass)
        if not (np.isfinite(mass) and mass > 0):
            raise ConfigError(f"load mass must be finite and > 0, got {mass}")
        I = finite_array(inertia, (3, 3), "load inertia")
        if not np.allclose(I, I.T, atol=1e-12) or np.linalg.eigvalsh(I).min() <= 0:
            raise ConfigError(f"load inertia must be symmetric positive definite, got {I}")
        self.mass = mass
        self.inertia = I.copy()
        self.gravity = finite_vector(gravity, 3, "gravity").copy()
        #: p_L = [−m g; 0] (6,): constant, made once
        self._p = np.concatenate([-self.mass * self.gravity, np.zeros(3)])
        for a in (self.inertia, self.gravity, self._p):
            a.flags.writeable = False

    @classmethod
    def box(cls, mass: float, half_sizes) -> RigidLoad:
        """A uniform box of ``mass`` kg and half-sizes (a, b, c) m."""
        a, b, c = (float(x) for x in half_sizes)
        return cls(mass, np.diag([b * b + c * c, a * a + c * c, a * a + b * b]) * mass / 3.0)

    def dynamics(self, R, omega) -> LoadDynamics:
        """``Λ_L``, ``μ_L``, ``p_L`` at orientation ``R`` (3 × 3) and angular velocity ``omega``
        (3,) rad/s, world axes (Newton–Euler about the centre of mass)."""
        I_w = R @ self.inertia @ R.T
        Lam = np.zeros((6, 6))
        Lam[:3, :3] = self.mass * np.eye(3)
        Lam[3:, 3:] = I_w
        w = np.asarray(omega, float)
        mu = np.concatenate([np.zeros(3), cross3(w, I_w @ w)])
        return LoadDynamics(Lam, mu, self._p)

    def to_dict(self) -> dict:
        return {"mass": self.mass, "inertia": self.inertia.tolist(), "gravity": self.gravity.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> RigidLoad:
        return cls(d["mass"], d["inertia"], d.get("gravity", GRAVITY))

    def __repr__(self) -> str:
        return f"RigidLoad(mass={self.mass}, inertia=diag{np.diag(self.inertia).round(4).tolist()})"


def object_point_jacobian(J, Jdot_v, r, omega) -> tuple[np.ndarray, np.ndarray]:
    """``J_o = T(r) J`` and ``J̇_o q̇ = T(r) J̇ q̇ + [ω × (ω × r); 0]`` for the point ``p + r``
    fixed on the frame (``J`` 6 × nv, ``J̇ q̇`` (6,), ``r`` (3,) m, ``omega`` (3,) rad/s, world)."""
    Jo = J.copy()
    Jo[:3] -= skew(r) @ J[3:]
    a = Jdot_v.copy()
    r0, r1, r2 = float(r[0]), float(r[1]), float(r[2])
    w0, w1, w2 = float(omega[0]), float(omega[1]), float(omega[2])
    c0, c1, c2 = w1 * r2 - w2 * r1, w2 * r0 - w0 * r2, w0 * r1 - w1 * r0  # ω × r
    d0, d1, d2 = float(Jdot_v[3]), float(Jdot_v[4]), float(Jdot_v[5])
    a[0] += d1 * r2 - d2 * r1 + w1 * c2 - w2 * c1
    a[1] += d2 * r0 - d0 * r2 + w2 * c0 - w0 * c2
    a[2] += d0 * r1 - d1 * r0 + w0 * c1 - w1 * c0
    return Jo, a


@dataclass(frozen=True)
class AugmentedDynamics:
    """``Λ_⊕``, ``μ_⊕``, ``p_⊕`` of the augmented object and the terms they add up from."""

    Lambda: np.ndarray  # (6, 6)
    mu: np.ndarray  # (6,)
    p: np.ndarray  # (6,)
    load: LoadDynamics
    effectors: tuple[OperationalSpace, ...]

    def force(self, F_star) -> np.ndarray:
        """``F_⊕ = Λ_⊕ F* + μ_⊕ + p_⊕`` (N, N·m) for the desired acceleration ``F*`` at O."""
        return self.Lambda @ np.asarray(F_star, float) + self.mu + self.p

    def acceleration(self, F_total) -> np.ndarray:
        """``ẍ = Λ_⊕⁻¹ (F_⊕ − μ_⊕ − p_⊕)`` for a net operational force ``F_⊕`` (6,)."""
        return np.linalg.solve(self.Lambda, np.asarray(F_total, float) - self.mu - self.p)


class AugmentedObject:
    """Augmented-object model of a load held rigidly by ``n_effectors`` effectors.

    Each robot's part is computed from its own model and state (:meth:`effector`); the team's
    model is their sum with the load's (:meth:`combine`).  ``Λ_⊕`` is never inverted in control:
    a robot's share of ``F_⊕ = Λ_⊕ F* + μ_⊕ + p_⊕`` is ``Λ_i F* + μ_i + p_i`` (it carries its
    own dynamics) plus its grasp wrench on the load (:class:`~opspace.cooperation.VirtualLinkage`
    split of ``Λ_L F* + μ_L + p_L`` and of the internal forces).
    """

    def __init__(self, load: RigidLoad, n_effectors: int):
        if not isinstance(load, RigidLoad):
            raise ConfigError(f"load must be a RigidLoad, got {type(load).__name__}")
        if int(n_effectors) < 1:
            raise ConfigError(f"n_effectors must be ≥ 1, got {n_effectors}")
        self.load = load
        self.n_effectors = int(n_effectors)

    @staticmethod
    def effector(data: RobotData, frame: str | int, r, rcond: float = DEFAULT_RCOND
                 ) -> OperationalSpace:
        """Robot ``data`` (already updated) seen at the object point ``p_frame + r`` (r in world
        axes, m): ``Λ_i, μ_i, p_i, J_o,i`` (an :class:`~opspace.dynamics.OperationalSpace`)."""
        fid = data.model.frame_id(frame)
        J = data.jacobian(fid)
        omega = J[3:] @ data.v
        Jo, a = object_point_jacobian(J, data.frame_Jdot_v(fid), finite_vector(r, 3, "r"), omega)
        return task_space(data, Jo, a, rcond)

    def from_tasks(self, R, omega, tasks) -> tuple[np.ndarray, np.ndarray]:
        """``Λ_⊕`` (6 × 6) and ``μ_⊕ + p_⊕`` (6,) from the robots' own servo cycles, nothing
        recomputed: each robot's :class:`~opspace.cooperation.grasp.ObjectTask` keeps the
        ``Λ_i`` its whole-body controller computed at O and its level-1 force
        ``F_i = Λ_i F*_i + μ_i + p_i`` (before its grasp wrench), so ``μ_i + p_i = F_i − Λ_i F*_i``;
        the load's terms at ``R``, ``omega`` are added.  Equal to :meth:`combine` of
        :meth:`effector` at the same states (``tests/test_augmented.py``)."""
        tasks = tuple(tasks)
        if len(tasks) != self.n_effectors:
            raise StateError(f"expected {self.n_effectors} robots' tasks, got {len(tasks)}")
        w = np.asarray(omega, float)
        I_w = R @ self.load.inertia @ R.T
        Lam = np.zeros((6, 6))
        Lam[:3, :3] = self.load.mass * np.eye(3)
        Lam[3:, 3:] = I_w
        h = np.zeros(6)
        h[:3] = -self.load.mass * self.load.gravity
        h[3:] = cross3(w, I_w @ w)
        for t in tasks:
            Lam += t.Lambda
            h += t.force - t.Lambda @ t.F_star
        return Lam, h

    def combine(self, R, omega, effectors) -> AugmentedDynamics:
        """Sum the load's terms (orientation ``R``, angular velocity ``omega``) and the effectors'.

        ``effectors``: one :class:`OperationalSpace` per effector, all at the same object point
        (the load's centre of mass), e.g. from :meth:`effector`.
        """
        effectors = tuple(effectors)
        if len(effectors) != self.n_effectors:
            raise StateError(f"expected {self.n_effectors} effectors, got {len(effectors)}")
        load = self.load.dynamics(finite_array(R, (3, 3), "R"), finite_vector(omega, 3, "omega"))
        Lam, mu, p = load.Lambda.copy(), load.mu.copy(), load.p.copy()
        for e in effectors:
            if e.Lambda.shape != (6, 6):
                raise StateError(f"effector Λ must be 6 × 6 at the object point, got {e.Lambda.shape}")
            Lam += e.Lambda
            mu += e.mu
            p += e.p
        return AugmentedDynamics(Lam, mu, p, load, effectors)
