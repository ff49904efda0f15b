"""Tools on the PUMA flange: a vacuum head, an iron, a gripper for a door handle.

A :class:`Tool` is a rigid body attached to the massless body ``flange`` (so the wrist
force/torque sensor ``ft_force``/``ft_torque`` sees its weight and every contact on it), with an
explicit mass, centre of mass and inertia (kg, m, kg·m², flange axes), collision/visual geoms, and
a *tip* site: the operational point of the compliant task (the nozzle's or the soleplate's
bottom centre, the gripper's grasp centre), axes = flange axes.

The same tool is put into the plant's scene (:func:`attach_tool`, names prefixed like the robot,
``platform1/vacuum_tip``) and into the controller's model (:func:`robot_with_tool`: the robot
MJCF with the tool attached, parsed by Pinocchio), so ``p`` (gravity) and ``Λ`` include the tool —
as on a real robot whose tool's mass properties are configured — while contacts and the door
remain unknown to the controller.

Tool frame at the working postures used here (tool pointing down): x = −world x, y = world y,
z = −world z (down). The vacuum nozzle's wide side and the iron's long side are along its y. The
iron is mounted tilted on the flange (``mount_quat``) so that the wrist stays bent.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from opspace import robots
from opspace.errors import ConfigError
from opspace.model import RobotModel
from opspace.robots._assets import quiet_empty_prefix

_G = mujoco.mjtGeom
_TYPES = {"box": _G.mjGEOM_BOX, "capsule": _G.mjGEOM_CAPSULE, "cylinder": _G.mjGEOM_CYLINDER,
          "sphere": _G.mjGEOM_SPHERE, "ellipsoid": _G.mjGEOM_ELLIPSOID}


@dataclass(frozen=True)
class ToolGeom:
    """One geom of a tool, in the tool body's (= flange's) frame. ``contact``: True for the geom
    that touches the environment (it gets explicit contact pairs, see :mod:`.scenes`)."""

    name: str
    type: str
    size: tuple
    pos: tuple = (0.0, 0.0, 0.0)
    fromto: tuple | None = None
    rgba: tuple = (0.3, 0.3, 0.32, 1.0)
    contact: bool = False


@dataclass(frozen=True)
class Tool:
    """A rigid tool: ``name`` (its body), mass (kg), ``com`` (m) and principal inertia ``inertia``
    (kg·m², about the centre of mass), ``tip`` (m: the operational point), geoms — all in the tool
    body's frame, which is the flange frame rotated by ``mount_quat`` (w, x, y, z) — and the
    friction coefficient of its contact geom (sliding, torsional, rolling). The tip site's axes
    are the tool body's."""

    name: str
    mass: float
    com: tuple
    inertia: tuple
    tip: tuple
    geoms: tuple[ToolGeom, ...]
    friction: tuple = (0.3, 0.005, 0.0001)
    notes: str = ""
    mount_quat: tuple = (1.0, 0.0, 0.0, 0.0)

    @property
    def tip_site(self) -> str:
        return f"{self.name}_tip"

    @property
    def contact_geoms(self) -> list[str]:
        return [g.name for g in self.geoms if g.contact]

    @property
    def mount_rotation(self) -> np.ndarray:
        """Rotation (3 × 3) of the tool body in the flange (= sensor) frame."""
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, np.asarray(self.mount_quat, float))
        return R.reshape(3, 3)

    def com_in_sensor(self) -> np.ndarray:
        """Centre of mass in the sensor (ft_site = flange) axes, m."""
        return self.mount_rotation @ np.asarray(self.com, float)


VACUUM_LENGTH = 0.70  # flange → nozzle sole (m)
VACUUM = Tool(
    name="vacuum", mass=1.2, com=(0.0, 0.0, 0.52), inertia=(0.03, 0.03, 0.004),
    tip=(0.0, 0.0, VACUUM_LENGTH),
    geoms=(
        ToolGeom("vacuum_wand", "capsule", (0.018,), fromto=(0, 0, 0.07, 0, 0, VACUUM_LENGTH - 0.05),
                 rgba=(0.55, 0.55, 0.6, 1)),
        # nozzle: 0.10 m (flange x) × 0.32 m (flange y) × 0.04 m, sole at the tip
        ToolGeom("vacuum_nozzle", "box", (0.05, 0.16, 0.02), pos=(0, 0, VACUUM_LENGTH - 0.02),
                 rgba=(0.15, 0.45, 0.75, 1), contact=True),
    ),
    friction=(0.25, 0.005, 0.0001),
    notes="wand 0.63 m + nozzle 0.32 m wide (flange y) x 0.10 m deep, 1.2 kg")

IRON_LENGTH = 0.22  # flange → soleplate (m)
IRON_TILT = -0.25  # rad about flange y: keeps the PUMA's wrist bent (q5 ≈ −0.5…−1.5) over the board
IRON = Tool(
    name="iron", mass=1.3, com=(0.0, 0.0, 0.18), inertia=(0.006, 0.002, 0.007),
    tip=(0.0, 0.0, IRON_LENGTH),
    geoms=(
        ToolGeom("iron_post", "capsule", (0.02,), fromto=(0, 0, 0.07, 0, 0, IRON_LENGTH - 0.045),
                 rgba=(0.2, 0.2, 0.22, 1)),
        # body + soleplate: 0.12 m (flange x) × 0.22 m (flange y) × 0.05 m, sole at the tip
        ToolGeom("iron_sole", "box", (0.06, 0.11, 0.025), pos=(0, 0, IRON_LENGTH - 0.025),
                 rgba=(0.75, 0.2, 0.25, 1), contact=True),
    ),
    friction=(0.15, 0.005, 0.0001),
    mount_quat=(float(np.cos(IRON_TILT / 2)), 0.0, float(np.sin(IRON_TILT / 2)), 0.0),
    notes="soleplate 0.22 m long x 0.12 m wide, 1.3 kg, mounted tilted 0.25 rad on the flange")

GRIPPER_LENGTH = 0.14  # flange → grasp centre (m)
GRIPPER = Tool(
    name="gripper", mass=0.6, com=(0.0, 0.0, 0.09), inertia=(0.0012, 0.0012, 0.0006),
    tip=(0.0, 0.0, GRIPPER_LENGTH),
    geoms=(
        ToolGeom("gripper_palm", "box", (0.035, 0.045, 0.02), pos=(0, 0, 0.085),
                 rgba=(0.25, 0.25, 0.28, 1)),
        ToolGeom("gripper_finger_a", "box", (0.012, 0.008, 0.035), pos=(0, 0.03, 0.14),
                 rgba=(0.35, 0.35, 0.38, 1)),
        ToolGeom("gripper_finger_b", "box", (0.012, 0.008, 0.035), pos=(0, -0.03, 0.14),
                 rgba=(0.35, 0.35, 0.38, 1)),
    ),
    notes="parallel gripper; the grasp is a weld made at grasp time (no finger contacts)")

TOOLS = {t.name: t for t in (VACUUM, IRON, GRIPPER)}

#: bodies of the arm near the flange that a tool may touch geometrically (contacts excluded)
_NEAR_FLANGE = ("link6", "link5", "link4")


def attach_tool(spec: mujoco.MjSpec, tool: Tool, prefix: str = "") -> mujoco.MjsBody:
    """Add ``tool`` as a child body of ``prefix + "flange"`` in ``spec``; returns its body.

    Names are prefixed (``prefix + tool.name``, ``prefix + geom.name``, ``prefix + tool.tip_site``).
    Tool geoms do not collide with anything by default (contype = conaffinity = 0): the scene adds
    explicit contact pairs for the contact geom, with the surface's stiffness and friction.
    """
    if not isinstance(tool, Tool):
        raise ConfigError(f"tool must be a Tool, got {type(tool)}")
    flange = spec.body(prefix + robots.FLANGE_BODY)
    if flange is None:
        raise ConfigError(f"no body {prefix + robots.FLANGE_BODY!r} in the spec")
    body = flange.add_body(name=prefix + tool.name, quat=np.asarray(tool.mount_quat, float))
    body.explicitinertial = True
    body.mass = float(tool.mass)
    body.ipos = np.asarray(tool.com, float)
    body.inertia = np.asarray(tool.inertia, float)
    for g in tool.geoms:
        kw = dict(name=prefix + g.name, type=_TYPES[g.type],
                  size=np.pad(np.asarray(g.size, float), (0, 3 - len(g.size))),
                  rgba=np.asarray(g.rgba, float), contype=0, conaffinity=0, mass=0.0, group=1)
        if g.fromto is not None:
            kw["fromto"] = np.asarray(g.fromto, float)
        else:
            kw["pos"] = np.asarray(g.pos, float)
        if g.contact:
            kw["friction"] = np.asarray(tool.friction, float)
        body.add_geom(**kw)
    body.add_site(name=prefix + tool.tip_site, pos=np.asarray(tool.tip, float), size=[0.008, 0, 0],
                  rgba=[1, 0.8, 0, 1])
    for link in _NEAR_FLANGE:
        if spec.body(prefix + link) is not None:
            spec.add_exclude(bodyname1=prefix + link, bodyname2=prefix + tool.name)
    return body


def robot_spec_with_tool(robot: str, tool: Tool, *, mount=None) -> mujoco.MjSpec:
    """The robot's MJCF spec with ``tool`` on its flange (uncompiled).

    ``robot``: ``"platform"`` (Stanford platform, 9 DOF) or ``"puma"`` (fixed-base PUMA 560).
    ``mount`` (PUMA only): translation (3,) m of the PUMA in the world, e.g. where a locked
    platform's arm is. Pinocchio's MJCF parser ignores the placement of the root body, so the
    offset is applied *inside* the pedestal (its geoms, centre of mass and ``link1``): the
    pedestal body stays at the origin and both MuJoCo and Pinocchio see the same kinematics.
    """
    if robot == "platform":
        if mount is not None:
            raise ConfigError("mount is only for robot='puma'")
        spec = robots.stanford_platform_spec()
    elif robot == "puma":
        spec = mujoco.MjSpec.from_file(str(robots.puma560_path()))
        if mount is not None:
            off = np.asarray(mount, float).reshape(3)
            ped = spec.body("pedestal")
            for g in ped.geoms:
                if np.all(np.isfinite(g.fromto)) and np.any(g.fromto != 0):
                    g.fromto = np.asarray(g.fromto) + np.concatenate([off, off])
                else:
                    g.pos = np.asarray(g.pos) + off
            ped.ipos = np.asarray(ped.ipos) + off
            for b in ped.bodies:
                b.pos = np.asarray(b.pos) + off
    else:
        raise ConfigError(f"robot must be 'platform' or 'puma', got {robot!r}")
    attach_tool(spec, tool)
    spec.modelname = f"{spec.modelname}_{tool.name}"
    return spec


def robot_with_tool(robot: str, tool: Tool, *, mount=None, backend: str | None = None
                    ) -> RobotModel:
    """The controller's model of ``robot`` holding ``tool`` (see :func:`robot_spec_with_tool`);
    ``backend`` as :meth:`RobotModel.from_mjcf`."""
    spec = robot_spec_with_tool(robot, tool, mount=mount)
    stem = f"{robot}_{tool.name}"
    with quiet_empty_prefix():
        path: Path = robots.write_spec(spec, stem)
    return RobotModel.from_mjcf(path, backend=backend)
