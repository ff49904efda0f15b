"""Scenes: several robots in a room, plus movable obstacles and people.

:func:`two_platform_room` builds, with :meth:`mujoco.MjSpec.attach`, a room (floor, four walls,
light, overview camera) holding two Stanford platforms whose elements are prefixed
``platform1/`` and ``platform2/`` (joints ``platform1/base_x`` … ``platform1/joint6``, sites
``platform1/ee``, sensors ``platform1/ft_force`` …).

Both platforms are attached at the room's origin, so each platform's joint coordinates are the
coordinates of the single-robot model :func:`opspace.robots.stanford_platform` *in the room's
world frame*: the controller of platform k uses that model with q = the room's qpos slice of
``platformk/…`` joints, no frame transform. Their starting poses are set by the keyframe
``home`` (base_x, base_y, base_yaw of each platform and the arm posture) — reset the simulation
with ``mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)``: at qpos = 0 the two
platforms overlap.

Obstacles and people are mocap bodies (``obstacle…`` / ``person…``), moved by writing
``data.mocap_pos`` / ``data.mocap_quat``; robots collide with them; they do not collide with the
room (floor, walls).

Collision bits: robots, walls, floor and free objects use contype 1 / conaffinity 1 (MuJoCo's
default); obstacles use contype 2 / conaffinity 0 and robot geoms have conaffinity 3, so robots
touch obstacles while obstacles ignore the floor, the walls and each other.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from opspace.errors import ConfigError
from opspace.robots import puma
from opspace.robots._assets import quiet_empty_prefix, write_generated
from opspace.robots.platform import stanford_platform_spec

OBSTACLE_CONTYPE = 2
ROBOT_CONAFFINITY = 3

_SHAPES = {
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
}


@dataclass(frozen=True)
class Obstacle:
    """A movable (mocap) obstacle: ``shape`` in sphere/box/cylinder/capsule, MuJoCo ``size``
    (half-sizes, m), ``pos`` (m, world) of its centre."""

    name: str
    pos: Sequence[float]
    size: Sequence[float] = (0.2,)
    shape: str = "sphere"
    rgba: Sequence[float] = (0.85, 0.25, 0.2, 0.6)


def add_obstacle(spec: mujoco.MjSpec, name: str, pos, size=(0.2,), shape: str = "sphere",
                 quat=(1.0, 0.0, 0.0, 0.0), rgba=(0.85, 0.25, 0.2, 0.6)) -> mujoco.MjsBody:
    """Add a mocap obstacle body to ``spec``'s world; returns it.

    ``name`` must start with ``obstacle`` or ``person`` (what the elastic strip looks for); the body
    and its geom are named ``name`` and ``name + "_geom"``. ``size`` as MuJoCo's geom size (m).
    """
    if not (name.startswith("obstacle") or name.startswith("person")):
        raise ConfigError(f"obstacle name {name!r} must start with 'obstacle' or 'person'")
    if shape not in _SHAPES:
        raise ConfigError(f"obstacle shape {shape!r} not one of {sorted(_SHAPES)}")
    size = np.asarray(size, float).ravel()
    if size.size == 0 or size.size > 3 or not np.all(np.isfinite(size)) or np.any(size <= 0):
        raise ConfigError(f"obstacle {name!r}: size must be 1-3 positive numbers, got {size}")
    pos = np.asarray(pos, float).ravel()
    if pos.shape != (3,) or not np.all(np.isfinite(pos)):
        raise ConfigError(f"obstacle {name!r}: pos must be 3 finite numbers, got {pos}")
    body = spec.worldbody.add_body(name=name, pos=pos, quat=np.asarray(quat, float), mocap=True)
    body.add_geom(name=f"{name}_geom", type=_SHAPES[shape], size=np.pad(size, (0, 3 - size.size)),
                  rgba=np.asarray(rgba, float), contype=OBSTACLE_CONTYPE, conaffinity=0, mass=0.0)
    return body


def add_person(spec: mujoco.MjSpec, name: str, xy, height: float = 1.75,
               radius: float = 0.2) -> mujoco.MjsBody:
    """Add a standing person (a vertical capsule ``height`` m tall, ``radius`` m) at ``xy`` on the
    floor, as a mocap body named ``name`` (must start with ``person``)."""
    if not name.startswith("person"):
        raise ConfigError(f"person name {name!r} must start with 'person'")
    if not (height > 2 * radius > 0):
        raise ConfigError(f"person {name!r}: need height > 2 radius > 0, got {height}, {radius}")
    half = 0.5 * height - radius  # capsule half-length of the cylinder part
    xy = np.asarray(xy, float).ravel()
    if xy.shape != (2,):
        raise ConfigError(f"person {name!r}: xy must be 2 numbers, got {xy}")
    return add_obstacle(spec, name, (xy[0], xy[1], 0.5 * height + 0.005), size=(radius, half),
                        shape="capsule", rgba=(0.9, 0.75, 0.6, 0.8))


def add_floor(spec: mujoco.MjSpec, size=(4.0, 4.0), *, texrepeat=(4, 4), collide: bool = True):
    """Add to ``spec`` a checkered floor plane ``size`` (x, y) [m] centred at the origin (geom
    ``floor``; ``collide`` False: contype = conaffinity = 0) and a light-grey gradient sky (the
    renderer's background, instead of black).  Returns the floor geom."""
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, width=512, height=3072,
                     rgb1=[0.93, 0.94, 0.96], rgb2=[0.62, 0.68, 0.76])
    spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=512, height=512,
                     rgb1=[0.82, 0.8, 0.75], rgb2=[0.72, 0.7, 0.66])
    mat = spec.add_material(name="floor")
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
    mat.texrepeat = list(texrepeat)
    bits = {} if collide else {"contype": 0, "conaffinity": 0}
    return spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE,
                                   size=[size[0] / 2, size[1] / 2, 0.05], material="floor", **bits)


TWO_PLATFORM_POSES = ((-1.0, 0.0, 0.0), (1.0, 0.0, np.pi))


def platform_room_spec(*, poses=TWO_PLATFORM_POSES, arm_posture: str = "qn",
                       room_size=(8.0, 6.0), wall_height: float = 1.2,
                       obstacles: Sequence[Obstacle] = (),
                       people: Sequence[tuple[str, Sequence[float]]] = ()) -> mujoco.MjSpec:
    """The room scene as an uncompiled :class:`mujoco.MjSpec` (see :func:`platform_room`)."""
    poses = np.asarray(poses, float)
    if poses.ndim != 2 or poses.shape[1] != 3 or len(poses) < 1 or not np.all(np.isfinite(poses)):
        raise ConfigError(f"poses must be one or more (x, y, yaw) triples, got {poses}")
    if arm_posture not in puma.POSTURES:
        raise ConfigError(f"arm_posture {arm_posture!r} not one of {sorted(puma.POSTURES)}")
    lx, ly = (float(v) for v in room_size)
    if not (lx > 0 and ly > 0 and wall_height > 0):
        raise ConfigError(f"room_size and wall_height must be positive: {room_size}, {wall_height}")

    spec = mujoco.MjSpec()
    spec.modelname = f"platform_room_{len(poses)}"
    spec.compiler.degree = False
    spec.option.timestep = 0.001
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.gravity = [0.0, 0.0, -9.81]
    w = spec.worldbody
    add_floor(spec, (lx, ly), texrepeat=(lx, ly))
    walls = w.add_body(name="walls")
    t = 0.05
    for name, pos, size in (
            ("wall_east", (lx / 2 + t, 0, wall_height / 2), (t, ly / 2 + 2 * t, wall_height / 2)),
            ("wall_west", (-lx / 2 - t, 0, wall_height / 2), (t, ly / 2 + 2 * t, wall_height / 2)),
            ("wall_north", (0, ly / 2 + t, wall_height / 2), (lx / 2, t, wall_height / 2)),
            ("wall_south", (0, -ly / 2 - t, wall_height / 2), (lx / 2, t, wall_height / 2))):
        walls.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=pos, size=size,
                       rgba=[0.9, 0.9, 0.88, 1])
    w.add_light(name="sun", pos=[0, 0, 4], dir=[0, 0, -1],
                type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    w.add_camera(name="overview", pos=[0, -0.9 * ly, 0.9 * max(lx, ly)],
                 xyaxes=[1, 0, 0, 0, 0.7, 0.7])

    for k in range(1, len(poses) + 1):
        plat = stanford_platform_spec()
        for g in plat.geoms:  # robots also collide with obstacles (contype 2)
            if g.contype or g.conaffinity:
                g.conaffinity = ROBOT_CONAFFINITY
        frame = w.add_frame()  # identity: no <frame> is written; placement is by the keyframe
        with quiet_empty_prefix():
            spec.attach(plat, frame=frame, prefix=f"platform{k}/")
    for ob in obstacles:
        add_obstacle(spec, ob.name, ob.pos, ob.size, ob.shape, rgba=ob.rgba)
    for name, xy in people:
        add_person(spec, name, xy)

    arm = puma.POSTURES[arm_posture]
    qpos = np.concatenate([np.concatenate([p, arm]) for p in poses])
    spec.add_key(name="home", qpos=qpos)
    return spec


def platform_room(*, poses=TWO_PLATFORM_POSES, arm_posture: str = "qn",
                  room_size=(8.0, 6.0), wall_height: float = 1.2,
                  obstacles: Sequence[Obstacle] = (),
                  people: Sequence[tuple[str, Sequence[float]]] = ()) -> Path:
    """Write a room MJCF with ``len(poses)`` platforms and return its path (deterministic).

    Platform k (1-based) is prefixed ``platformk/``.
    ``poses``: (x [m], y [m], yaw [rad]) of each platform's base in keyframe ``home``;
    ``arm_posture``: a name of :data:`opspace.robots.puma.POSTURES`; ``room_size`` (x, y) [m] of
    the floor inside the walls; ``obstacles``: :class:`Obstacle` s; ``people``: (name, (x, y))
    pairs, standing persons. The qpos layout is ``platform1/`` (9), ``platform2/`` (9), …
    """
    spec = platform_room_spec(poses=poses, arm_posture=arm_posture, room_size=room_size,
                              wall_height=wall_height, obstacles=obstacles, people=people)
    return write_spec(spec, f"platform_room_{len(poses)}")


def two_platform_room(**kwargs) -> Path:
    """:func:`platform_room` with the two Stanford platforms facing each other (the paper's)."""
    kwargs.setdefault("poses", TWO_PLATFORM_POSES)
    return platform_room(**kwargs)


def scale_link_masses(spec: mujoco.MjSpec, prefix: str, factor: float) -> int:
    """Model error in the plant: every body of ``spec`` whose name starts with ``prefix`` gets
    ``factor`` × its mass (kg) and rotational inertia (kg·m², about its centre of mass, which
    stays where it is) — before compiling, so the compiled model is consistent (``mj_setConst``
    derived quantities included). Joint armature (rotor inertia) is not a link's and stays:
    the plant's joint-space inertia becomes ``A' = factor (A − diag(armature)) +
    diag(armature)``, its gravity torques ``g' = factor · g``. Returns the bodies scaled."""
    from opspace._validate import number

    factor = number(factor, "link mass factor", 0.0, 100.0, lo_open=True)
    n = 0
    for body in spec.bodies:
        if body.name.startswith(prefix) and body.mass > 0:
            body.mass = body.mass * factor
            body.inertia = np.asarray(body.inertia, float) * factor
            full = np.asarray(body.fullinertia, float)
            if np.all(np.isfinite(full)):
                body.fullinertia = full * factor
            n += 1
    if n == 0:
        raise ConfigError(f"no body with mass named {prefix!r}… to scale")
    return n


def write_spec(spec: mujoco.MjSpec, stem: str) -> Path:
    """Compile ``spec`` (to check it), write its MJCF to the cache as ``stem-<hash>.xml``."""
    with quiet_empty_prefix():
        spec.compile()
        xml = spec.to_xml()
    return write_generated(stem, xml)
