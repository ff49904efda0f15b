"""PUMA 560 on its pedestal (fixed base), from ``assets/puma560.xml``.

Kinematics: standard Denavit-Hartenberg parameters of Corke & Armstrong-Hélouvry (1994), i.e. the
Robotics Toolbox ``mdl_puma560`` (joint zeros and directions as there). Dynamics: Armstrong,
Khatib & Burdick (1986) as tabulated in ``mdl_puma560``, armature ``G² Jm``; the two departures
(link-3 inertia, link-1 mass) are the constants below and are documented in the MJCF header.

Frames: ``ee`` and ``ft_site`` are sites at the flange frame F_6 (the wrist centre, d6 = 0), on the
massless body ``flange``; ``ft_force`` / ``ft_torque`` are the wrist force/torque sensor (N, N·m,
in ``ft_site`` axes: the wrench link 6 exerts on ``flange`` and everything attached to it).
"""

from __future__ import annotations

import numpy as np

from opspace.model import RobotModel
from opspace.robots._assets import asset_path

MJCF_NAME = "puma560.xml"

JOINT_NAMES = ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")
"""Hinge joints (and their motor actuators, same names), in q order."""
EE_SITE = "ee"
FT_SITE = "ft_site"
FT_FORCE_SENSOR = "ft_force"
FT_TORQUE_SENSOR = "ft_torque"
FLANGE_BODY = "flange"
"""Massless body at F_6 carrying ``ee``/``ft_site``: attach tools and grasp welds here."""

#: Standard DH table (d [m], a [m], alpha [rad]) per joint, theta_i = q_i (no offsets).
DH = np.array([
    [0.0, 0.0, np.pi / 2],
    [0.0, 0.4318, 0.0],
    [0.15005, 0.0203, -np.pi / 2],
    [0.4318, 0.0, np.pi / 2],
    [0.0, 0.0, -np.pi / 2],
    [0.0, 0.0, 0.0],
])
DH.setflags(write=False)

SHOULDER_HEIGHT = 0.66
"""Height of the DH base frame F_0 (the shoulder) above the pedestal's mounting surface [m]."""

TORQUE_LIMITS = np.array([97.6, 186.4, 89.4, 24.2, 20.1, 21.3])
"""Actuator torque limits [N·m] at the joints (Corke's ``tau max``)."""
TORQUE_LIMITS.setflags(write=False)

LINK1_MASS = 13.0
"""Chosen link-1 mass [kg] (unpublished), centre of mass on the joint-1 axis: no effect on the
fixed-base dynamics, only on the mobile platform's."""

LINK3_INERTIA_PUBLISHED = (0.066, 0.086, 0.0125)
"""Published link-3 principal inertias (Ixx, Iyy, Izz) [kg·m²] about the centre of mass, F_3 axes."""
LINK3_INERTIA_CORRECTION = (0.0025, -0.0025, 0.0025)
"""Added to :data:`LINK3_INERTIA_PUBLISHED` in the MJCF: the nearest (Frobenius norm) tensor that
satisfies the triangle inequality Ixx + Izz >= Iyy, which the published one violates by 0.0075."""

POSTURES = {
    "qz": np.zeros(6),                                          # zero angles, L shape
    "qr": np.array([0.0, np.pi / 2, -np.pi / 2, 0.0, 0.0, 0.0]),  # ready, arm up
    "qs": np.array([0.0, 0.0, -np.pi / 2, 0.0, 0.0, 0.0]),        # stretched, horizontal
    "qn": np.array([0.0, np.pi / 4, -np.pi, 0.0, np.pi / 4, 0.0]),  # nominal (mdl_puma560 qn,
}                                                               # q3 = -pi to be inside qlim
"""Named arm postures of ``mdl_puma560`` [rad]."""
for _q in POSTURES.values():
    _q.setflags(write=False)


def puma560_path():
    """Path of the PUMA 560 MJCF (``opspace/assets/puma560.xml``)."""
    return asset_path(MJCF_NAME)


def puma560(*, backend: str | None = None) -> RobotModel:
    """The fixed-base PUMA 560 (6 DOF, joints ``joint1``…``joint6``, effector site ``ee``);
    ``backend`` as :meth:`RobotModel.from_mjcf`."""
    return RobotModel.from_mjcf(puma560_path(), backend=backend)
