"""The Stanford mobile platform: holonomic base + PUMA 560, 9 DOF.

Composed, not copied: :func:`stanford_platform_spec` loads ``assets/holonomic_base.xml`` and
``assets/puma560.xml`` and attaches the arm's pedestal at the base's ``arm_mount`` site with
:meth:`mujoco.MjSpec.attach` (names unchanged). The composed MJCF is written to the cache (see
:mod:`opspace.robots._assets`) and loaded from there by both MuJoCo and Pinocchio.

Coordinates, in order: ``base_x``, ``base_y`` [m] (slides along world x, y), ``base_yaw`` [rad]
(about world z), then ``joint1``…``joint6`` [rad]. Actuators have the same names (N, N·m).
Sites ``ee``, ``ft_site``; sensors ``ft_force``, ``ft_torque`` (see :mod:`opspace.robots.puma`).

Note: MuJoCo's XML writer prints 6 significant digits, so numbers in the generated file (armature,
joint ranges) are rounded at ~5e-7 relative to ``puma560.xml``; MuJoCo and Pinocchio read the
same generated file, so plant and controller model still agree exactly.
"""

from __future__ import annotations

import functools
from pathlib import Path

import mujoco
import numpy as np

from opspace.model import RobotModel
from opspace.robots import puma
from opspace.robots._assets import asset_path, quiet_empty_prefix, write_generated

BASE_MJCF_NAME = "holonomic_base.xml"
BASE_JOINT_NAMES = ("base_x", "base_y", "base_yaw")
JOINT_NAMES = BASE_JOINT_NAMES + puma.JOINT_NAMES
"""All 9 joints (and actuators), in q order."""
BASE_BODY = "base"
ARM_MOUNT_SITE = "arm_mount"

ARM_MOUNT_HEIGHT = 0.52
"""Height of the ``arm_mount`` site (the pedestal's mounting surface) above the floor [m]."""
BASE_MASS = 150.0
"""Estimated base mass [kg] (see holonomic_base.xml)."""
BASE_FORCE_LIMITS = np.array([400.0, 400.0, 150.0])
"""Base actuator limits: N along x, N along y, N·m about z."""
BASE_FORCE_LIMITS.setflags(write=False)


def stanford_platform_spec() -> mujoco.MjSpec:
    """A fresh :class:`mujoco.MjSpec` of the platform (base with the PUMA attached), uncompiled."""
    base = mujoco.MjSpec.from_file(str(asset_path(BASE_MJCF_NAME)))
    arm = mujoco.MjSpec.from_file(str(puma.puma560_path()))
    base.modelname = "stanford_platform"
    mount = base.site(ARM_MOUNT_SITE)
    # Attach into an identity frame and give the pedestal the mount's pose ourselves: MuJoCo's
    # writer then emits no <frame> element, which Pinocchio's MJCF parser does not understand.
    frame = base.body(mount.parent.name).add_frame()
    with quiet_empty_prefix():  # our names are disjoint (the compiler checks)
        base.attach(arm, frame=frame, prefix="")
    ped = base.body("pedestal")
    pos, quat = np.zeros(3), np.zeros(4)
    mujoco.mju_rotVecQuat(pos, np.asarray(ped.pos, float), np.asarray(mount.quat, float))
    mujoco.mju_mulQuat(quat, np.asarray(mount.quat, float), np.asarray(ped.quat, float))
    ped.pos = np.asarray(mount.pos, float) + pos
    ped.quat = quat
    base.add_exclude(bodyname1=BASE_BODY, bodyname2="pedestal")
    return base


@functools.lru_cache(maxsize=1)
def stanford_platform_xml() -> str:
    """The composed platform MJCF as a string (deterministic)."""
    spec = stanford_platform_spec()
    with quiet_empty_prefix():  # MuJoCo repeats the note when saving
        return spec.to_xml()


def stanford_platform_path() -> Path:
    """Path of the generated platform MJCF (in the cache directory; rewritten if missing)."""
    return write_generated("stanford_platform", stanford_platform_xml())


def stanford_platform(*, backend: str | None = None) -> RobotModel:
    """The 9-DOF Stanford platform: ``base_x, base_y, base_yaw, joint1…joint6``, site ``ee``;
    ``backend`` as :meth:`RobotModel.from_mjcf`."""
    return RobotModel.from_mjcf(stanford_platform_path(), backend=backend)
