"""Robots by name: ``robots.load("panda")``.

The project's own robots (MJCF, simulated by the MuJoCo plant) and a curated set of the URDF
robots that ship in the ``example-robot-data`` package (``pip install "opspace[robots]"``).
Each entry names its operational point (``effector``: the frame a task controls) so that
``operational_space(model, q, v, entry.effector)`` works for every one of them::

    from opspace import robots
    panda = robots.load("panda")                 # a RobotModel, fixed base, nq = nv = 9
    robots.entry("panda").effector               # "panda_hand_tcp"

The URDF models are kinematics and dynamics (Pinocchio; meshes are not loaded). Those with a
``home`` posture (:func:`simulated`) also have a MuJoCo plant from the same URDF
(:func:`plant`), so ``opspace run reach -o robot=panda`` simulates them; the other scenarios
keep to the MJCF robots. ``load`` passes its
keyword arguments on to :meth:`RobotModel.from_urdf`; the MJCF robots take none (ConfigError).
Every robot takes ``backend=`` (``"compiled"``, ``"reference"``; None: the default), as
:meth:`RobotModel.from_mjcf` / :meth:`RobotModel.from_urdf` do.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from opspace.errors import ConfigError, ModelLoadError
from opspace.model import RobotModel

ERD_DISTRIBUTION = "example-robot-data"
#: where the distribution puts its robots, relative to its install prefix
ERD_ROBOTS = "cmeel.prefix/share/example-robot-data/robots"


@dataclass(frozen=True)
class NamedRobot:
    """One loadable robot: where it comes from and its operational point."""

    name: str
    description: str
    effector: str  # frame of the operational point (Pinocchio frame name)
    source: str  # "opspace" (shipped MJCF) or "example-robot-data" (URDF)
    urdf: str | None = None  # path inside example-robot-data's robots/ folder
    build: Callable[..., RobotModel] | None = None  # shipped robots: build(backend=...)
    home: tuple[float, ...] | None = None  # a posture away from singularities and limits (rad, m)


def _own(name, description, effector, builder_name) -> NamedRobot:
    def build(backend: str | None = None) -> RobotModel:
        from opspace import robots

        return getattr(robots, builder_name)(backend=backend)

    return NamedRobot(name, description, effector, "opspace", build=build)


def _erd(name, description, effector, urdf, home=None) -> NamedRobot:
    return NamedRobot(name, description, effector, ERD_DISTRIBUTION, urdf=urdf, home=home)


_UR_HOME = (0.0, -1.571, 1.571, -1.571, -1.571, 0.0)  # upper arm up, forearm and tool level


CATALOG: dict[str, NamedRobot] = {r.name: r for r in [
    _own("puma560", "PUMA 560 on its pedestal (6 DOF)", "ee", "puma560"),
    _own("platform", "Stanford mobile platform: holonomic base + PUMA 560 (9 DOF)", "ee",
         "stanford_platform"),
    _own("humanoid", "24-DOF humanoid on a stand (de Leva segments)", "right_hand", "humanoid24"),
    _erd("panda", "Franka Emika Panda, 7 DOF + 2 finger slides", "panda_hand_tcp",
         "panda_description/urdf/panda.urdf",
         home=(0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785, 0.02, 0.02)),  # Franka's "ready"
    _erd("ur3", "Universal Robots UR3 (6 DOF)", "tool0", "ur_description/urdf/ur3_robot.urdf",
         home=_UR_HOME),
    _erd("ur5", "Universal Robots UR5 (6 DOF)", "tool0", "ur_description/urdf/ur5_robot.urdf",
         home=_UR_HOME),
    _erd("ur10", "Universal Robots UR10 (6 DOF)", "tool0", "ur_description/urdf/ur10_robot.urdf",
         home=_UR_HOME),
    _erd("kinova", "Kinova Jaco 2, j2s6s200 (6 DOF)", "j2s6s200_end_effector",
         "kinova_description/robots/kinova.urdf"),
    _erd("xarm7", "UFactory xArm 7 (7 DOF)", "link_eef", "xarm_description/urdf/xarm7.urdf"),
    # (no home, not simulated: its URDF declares joint damping up to 10 N·m·s/rad and friction
    # 1 N·m, which MuJoCo simulates and the rigid-body model leaves out: reach tracked to 26 mm)
    _erd("z1", "Unitree Z1 arm, 6 DOF + gripper", "gripperStator", "z1_description/urdf/z1.urdf"),
    _erd("so101", "SO-101 hobby arm, 5 DOF + gripper", "gripper_frame_link",
         "so_arm_description/urdf/so101.urdf"),
    _erd("talos-arm", "PAL Talos left arm, 6 DOF + gripper", "gripper_left_base_link",
         "talos_data/robots/talos_left_arm.urdf"),
    _erd("tiago", "PAL Tiago without hand: wheels, torso lift, head, 7-DOF arm (fixed base)",
         "arm_tool_link", "tiago_description/robots/tiago_no_hand.urdf"),
    _erd("baxter", "Rethink Baxter: two 7-DOF arms, head, grippers", "right_gripper",
         "baxter_description/urdf/baxter.urdf"),
]}
ALIASES = {"puma": "puma560", "stanford_platform": "platform", "humanoid24": "humanoid"}


def names() -> list[str]:
    """Every robot name :func:`load` accepts (aliases aside), the project's own first."""
    return list(CATALOG)


def entry(name: str) -> NamedRobot:
    """The catalogue entry of ``name`` (or an alias); raises ConfigError listing the names."""
    key = ALIASES.get(name, name)
    try:
        return CATALOG[key]
    except KeyError:
        raise ConfigError(f"unknown robot {name!r}; known: {', '.join(names())}") from None


@cache
def example_robot_data_dir() -> Path:
    """The ``robots/`` folder of the installed ``example-robot-data`` distribution."""
    from importlib import metadata

    try:
        dist = metadata.distribution(ERD_DISTRIBUTION)
    except metadata.PackageNotFoundError:
        raise ModelLoadError(f"robot models of {ERD_DISTRIBUTION} are not installed: "
                             f'pip install "opspace[robots]"') from None
    d = Path(dist.locate_file(ERD_ROBOTS))
    if not d.is_dir():
        raise ModelLoadError(f"{ERD_DISTRIBUTION} {dist.version} has no {ERD_ROBOTS} folder")
    return d


def urdf_path(name: str) -> Path:
    """Path of the URDF of an ``example-robot-data`` robot of the catalogue."""
    e = entry(name)
    if e.urdf is None:
        raise ConfigError(f"robot {e.name!r} is the project's own MJCF, not a URDF")
    return example_robot_data_dir() / e.urdf


def simulated() -> list[str]:
    """The URDF robots :func:`plant` can simulate (those with a ``home`` posture to start at)."""
    return [r.name for r in CATALOG.values() if r.urdf is not None and r.home is not None]


def plant(name: str):
    """A MuJoCo :class:`~opspace.sim.Plant` of the URDF robot ``name``, at rest in its ``home``
    posture (see :meth:`Plant.from_urdf`: rigid-body dynamics, meshes drawn, no contact)."""
    from opspace.sim import Plant

    e = entry(name)
    if e.name not in simulated():
        raise ConfigError(f"robot {e.name!r} has no simulated plant; these do: "
                          f"{', '.join(simulated())}")
    p = Plant.from_urdf(urdf_path(e.name),
                        package_dirs={ERD_DISTRIBUTION: example_robot_data_dir().parent})
    p.data.qpos[:] = e.home
    p.forward()
    return p


def load(name: str, *, backend: str | None = None, **kwargs) -> RobotModel:
    """The :class:`RobotModel` of the robot called ``name`` (see :data:`CATALOG`), computed by
    ``backend`` (``"compiled"``, ``"reference"``; None: :func:`opspace.backend.default`).

    Keyword arguments go to :meth:`RobotModel.from_urdf` for URDF robots (e.g.
    ``floating_base=True``); the project's own robots take none.
    """
    e = entry(name)
    if e.build is not None:
        if kwargs:
            raise ConfigError(f"robot {e.name!r} takes no options, got {sorted(kwargs)}")
        return e.build(backend=backend)
    return RobotModel.from_urdf(urdf_path(e.name), backend=backend, **kwargs)
