"""Robot descriptions: the PUMA 560, the Stanford mobile platform (holonomic base + PUMA 560), and
scenes with several platforms.

Each robot function returns a :class:`opspace.model.RobotModel` built from one MJCF file — the
file the MuJoCo plant simulates (``model.mjcf_path``).

===========================  ======================================================================
``puma560()``                fixed-base PUMA 560, joints ``joint1``…``joint6``
``stanford_platform()``      9 DOF: ``base_x, base_y, base_yaw, joint1``…``joint6``
``two_platform_room(...)``   path of a room MJCF with ``platform1/…`` and ``platform2/…``
``load(name)``               any robot of :mod:`opspace.robots.catalog` by name: the three above
                             and URDF arms of ``example-robot-data`` (``panda``, ``ur5``, …)
===========================  ======================================================================

Every robot has the sites ``ee`` (operational point, at the PUMA flange frame F_6) and
``ft_site`` with the wrist force/torque sensors ``ft_force`` / ``ft_torque``.
"""

from opspace.robots import catalog
from opspace.robots._assets import ASSETS_DIR, asset_path, cache_dir
from opspace.robots.catalog import load
from opspace.robots.humanoid import humanoid24, humanoid24_path, humanoid_scene
from opspace.robots.platform import (
    BASE_JOINT_NAMES,
    stanford_platform,
    stanford_platform_path,
    stanford_platform_spec,
    stanford_platform_xml,
)
from opspace.robots.platform import JOINT_NAMES as PLATFORM_JOINT_NAMES
from opspace.robots.puma import (
    EE_SITE,
    FLANGE_BODY,
    FT_FORCE_SENSOR,
    FT_SITE,
    FT_TORQUE_SENSOR,
    puma560,
    puma560_path,
)
from opspace.robots.puma import JOINT_NAMES as PUMA_JOINT_NAMES
from opspace.robots.puma import POSTURES as PUMA_POSTURES
from opspace.robots.scenes import (
    Obstacle,
    add_obstacle,
    add_person,
    platform_room,
    platform_room_spec,
    scale_link_masses,
    two_platform_room,
    write_spec,
)

__all__ = [
    "ASSETS_DIR", "asset_path", "cache_dir",
    "puma560", "puma560_path", "PUMA_JOINT_NAMES", "PUMA_POSTURES",
    "stanford_platform", "stanford_platform_path", "stanford_platform_spec",
    "stanford_platform_xml", "PLATFORM_JOINT_NAMES", "BASE_JOINT_NAMES",
    "EE_SITE", "FT_SITE", "FT_FORCE_SENSOR", "FT_TORQUE_SENSOR", "FLANGE_BODY",
    "two_platform_room", "platform_room", "platform_room_spec", "add_obstacle", "add_person", "Obstacle",
    "scale_link_masses",
    "write_spec", "catalog", "load", "humanoid24", "humanoid24_path", "humanoid_scene",
]
