"""Posture behaviours: potential functions on the configuration, acting in the null space.

Each behaviour is a potential energy ``V(q)`` (J) with its gradient ``∇V`` (N·m per rad, N per
m), so that ``Γ_posture = −∇(V_posture + V_joint-limits + V_obstacle + …) − D q̇``.
Projected through ``Nᵀ`` the posture then settles exactly at the constrained minimum of ``V``
on the self-motion manifold (``Nᵀ ∇V = 0 ⇔ ∇V ∈ range(Jᵀ)``).

Gains are given as bandwidths ``k`` (1/s²) and turned into stiffnesses ``k_i · m_i`` with
``m_i = A_ii(q_nominal)``, the joint's own inertia at the nominal posture (a constant, so ``V``
stays a true potential): a 150 kg base and a 0.2 kg·m² wrist respond on the same time scale.
"""

from opspace.behaviors.base import Behavior, joint_inertia
from opspace.behaviors.humanoid import Gaze, SelfCollisionAvoidance, UprightTorso
from opspace.behaviors.obstacles import ObstacleAvoidance
from opspace.behaviors.posture import BaseArmCoordination, JointLimitAvoidance, NominalPosture

__all__ = ["Behavior", "joint_inertia", "NominalPosture", "JointLimitAvoidance", "BaseArmCoordination",
           "ObstacleAvoidance", "UprightTorso", "SelfCollisionAvoidance", "Gaze"]
