"""Obstacle avoidance as a posture potential (Khatib 1986; the paper's eq. 14).

``V_obstacle(q) = Σ_i ½ k_r (d0_i − d_i(q))²`` over the control points ``p_i(q)`` of the robot's
protective hull whose clearance ``d_i`` (to the active obstacle, see
:func:`opspace.strips.geometry.repulsion`) is below the influence distance ``d0_i`` (J), and its
gradient ``∇V = −Σ_i J_i(q)ᵀ F_i``, ``F_i = k_r (d0_i − d_i) ∂d_i/∂p_i`` (N·m, N), so that
``Γ_posture = −∇(V_posture + V_obstacle)`` pushes the links away from obstacles in the null space
of the tasks. The obstacles are set from perception with :meth:`ObstacleAvoidance.set_obstacles`.
"""

from __future__ import annotations

import numpy as np

from opspace._validate import number
from opspace.behaviors.base import Behavior
from opspace.model import RobotData


class ObstacleAvoidance(Behavior):
    """Repulsive posture potential of the obstacles on the robot's control points.

    Args:
        kin: :class:`opspace.strips.kinematics.BatchKinematics` of the robot (hull inside).
        k_r: stiffness (N/m). d0: influence distance (m); d0_human for people (m).
        dofs: optional indices of the coordinates the behaviour acts on (others get no gradient,
            e.g. the arm only while the base follows the strip).
    """

    name = "obstacle_avoidance"

    def __init__(self, kin, *, k_r: float = 400.0, d0: float = 0.3, d0_human: float | None = None,
                 dofs=None):
        k_r = number(k_r, f"{self.name}: k_r (1/s²)", 0.0, 1e8, lo_open=True)
        d0 = number(d0, f"{self.name}: d0 (m)", 0.0, 1e3, lo_open=True)
        if d0_human is not None:
            d0_human = number(d0_human, f"{self.name}: d0_human (m)", 0.0, 1e3, lo_open=True)
        from opspace.strips.geometry import Obstacles

        self.kin, self.k_r, self.d0 = kin, float(k_r), float(d0)
        self.d0_human = None if d0_human is None else float(d0_human)
        self.obstacles = Obstacles()
        self.mask = None
        if dofs is not None:
            self.mask = np.zeros(kin.nv, bool)
            self.mask[np.asarray(dofs, dtype=np.intp)] = True
        self._q = None
        self._cache = (0.0, np.zeros(kin.nv), np.inf)
        self._kernel = self._strip_kernel()

    def _strip_kernel(self):
        """The compiled strip update (``opspace._strips``) set up so that, on the two-configuration
        strip ``[q, q]``, its Δq of the first configuration is exactly ``Σ_i J_iᵀ F_i = −∇V``: no
        internal forces (k_c = 0), unit step and metric, no step limit, no posture; the second
        configuration is the strip's fixed end. None when the kinematics' model has the
        reference backend (the numpy code)."""
        from opspace.strips.compiled import KernelParams, strip_kernel

        nv = self.kin.nv
        d0h = self.d0 if self.d0_human is None else self.d0_human
        p = KernelParams(k_c=0.0, k_r=self.k_r, d0=self.d0, d0_human=d0h, d_min=0.0,
                         d_min_human=0.0, spacing=0.0, step=1.0, move_start=True)
        return strip_kernel(self.kin, p, np.ones(nv), np.full(nv, np.inf), 0.0, None, None)

    def set_obstacles(self, obstacles) -> None:
        self.obstacles = obstacles
        self._q = None

    def _eval(self, q):
        if self._q is not None and np.array_equal(q, self._q):
            return self._cache
        if self._kernel is not None:
            return self._eval_kernel(q)
        from opspace.strips.clearance import strip_clearance

        kin = self.kin
        st = kin.forward(q)
        has_h = self.d0_human is not None and self.obstacles.n and bool(np.any(self.obstacles.human))
        d0h = self.d0_human if has_h else None
        cap = max(self.d0, d0h or 0.0)
        cl = strip_clearance(st.points, st.group_centres, kin.group_lo, kin.group_hi,
                             kin.group_radius, kin.radii, self.obstacles, d_cap=cap, d0=self.d0,
                             k_r=self.k_r, d0_human=d0h)
        g = -kin.generalized_force(st, cl.force)[0]
        if self.mask is not None:
            g[~self.mask] = 0.0
        self._q = np.array(q, copy=True)
        self._cache = (float(cl.potential.sum()), g, float(cl.distance.min()))
        return self._cache

    def _eval_kernel(self, q):
        from opspace.strips.compiled import evaluate

        q = np.asarray(q, float)
        Q = np.stack([q, q])
        rest = np.zeros((1, self.kin.radii.size))
        u = evaluate(self._kernel, Q, rest, self.obstacles)
        distance = u.distance
        if self.d0_human is not None and self.obstacles.n and bool(np.any(self.obstacles.human)):
            distance = np.minimum(distance, u.human_distance)
        g = -u.dq[0]
        if self.mask is not None:
            g[~self.mask] = 0.0
        self._q = q.copy()
        self._cache = (float(u.potential[0].sum()), g, float(distance[0].min()))
        return self._cache

    def potential(self, data: RobotData) -> float:
        return self._eval(data.q)[0]

    def gradient(self, data: RobotData) -> np.ndarray:
        return self._eval(data.q)[1].copy()

    def clearance(self, q) -> float:
        """Smallest control-sphere clearance (m) at q (capped at the influence distance)."""
        return self._eval(np.asarray(q, float))[2]
