"""Scenes for cooperative carrying, and the grasp in the plant.

:func:`carry_scene` extends :func:`opspace.robots.platform_room_spec` with

- the load: a free body ``object`` (box or disc, centre of mass at its origin) starting on a
  ``stand`` (a static pedestal) at the grasp height,
- one weld equality ``graspk`` between ``platformk/flange`` and ``object`` per platform, inactive
  at start (``model.eq_active0 = 0``): the gripper closes at grasp time (:class:`Grippers`),
- contact exclusions between the load and each platform's wrist links (the gripper itself),
- optionally a ``handle`` site on the load, where a person pulls (``human-guided`` scenarios).

The platforms are placed so that, at the arm's nominal posture ``qn``, each flange (wrist centre,
tool axis horizontal, pointing along the base heading) sits on its grasp point: the robots start
at their grasps and the load starts at rest on the stand.

The wrist force/torque sensor ``platformk/ft_force`` / ``ft_torque`` reads the wrench the arm
exerts on the (massless) flange and, through the closed weld, on the load — i.e. the grasp
wrench *applied to the load*, in ``ft_site`` axes, moment about the flange origin (checked in
``tests/test_cooperation.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from opspace import robots
from opspace._math import yaw_matrix
from opspace.cooperation.augmented import RigidLoad
from opspace.errors import ConfigError
from opspace.sim.plant import Plant

#: Flange position at the nominal arm posture qn, in the base frame (m): forward, left, up.
FLANGE_AT_QN = np.array([0.59630315, -0.15005, 1.16564573])
#: Gripper length (m): the load's face is this far from the flange along the tool axis.
GRIPPER = 0.05
#: Weld constraint softness (MuJoCo solref: time constant s, damping ratio); stiff, ≥ 2 dt.
WELD_SOLREF = (0.004, 1.0)
#: Wrist links that touch the load (contacts excluded: they are the gripper).
GRIPPER_LINKS = ("link6", "link5", "link4")


@dataclass
class CarryScene:
    """What a carrying scene is made of (all poses in the world, m, rad)."""

    path: Path
    n_robots: int
    poses: np.ndarray  # (N, 3) base (x, y, yaw) in keyframe home
    load: RigidLoad
    object_pos: np.ndarray  # (3,) nominal start position of the load's centre of mass
    object_yaw: float
    grasp_points: np.ndarray  # (N, 3) grasp points (flanges) in the load's frame
    shape: str
    size: np.ndarray  # MuJoCo geom size of the load
    handle: np.ndarray | None = None  # (3,) handle in the load's frame
    stand_top: float = 0.0
    meta: dict = field(default_factory=dict)

    @property
    def object_R(self) -> np.ndarray:
        return yaw_matrix(self.object_yaw)


def platform_pose_for_grasp(grasp_world, heading: float) -> np.ndarray:
    """Base pose (x, y, yaw) that puts the flange at ``grasp_world`` (its height must be the qn
    flange height) with the tool axis along ``heading`` (rad)."""
    xy = np.asarray(grasp_world, float)[:2] - yaw_matrix(heading)[:2, :2] @ FLANGE_AT_QN[:2]
    return np.array([xy[0], xy[1], heading])


def carry_scene(n_robots: int = 2, *, mass: float = 8.0, center=(0.0, 0.0),
                grasp_spacing: float = 0.8, half_thickness: float = 0.03,
                width: float = 0.5, handle=None, stand: bool = True,
                stem: str | None = None, link_mass_scale: float = 1.0) -> CarryScene:
    """Build and write the scene; returns its :class:`CarryScene`.

    ``n_robots = 2``: a box (a table top) of ``mass`` kg whose grasp points are
    ``grasp_spacing`` m apart along world x, platforms facing each other.
    ``n_robots ≥ 3``: a disc of ``mass`` kg with grasp points on a circle of diameter
    ``grasp_spacing``, platforms evenly spaced around it, facing its centre.
    ``handle``: a point in the load's frame (m) where a person holds it (a ``handle`` site).
    ``link_mass_scale``: the plant's platforms (base and arm links) that many times heavier
    than the controllers' model believes (:func:`opspace.robots.scale_link_masses`; model error).
    """
    n = int(n_robots)
    if n < 2:
        raise ConfigError(f"a carrying team needs at least 2 robots, got {n}")
    if not (grasp_spacing > 2 * GRIPPER + 0.1 and mass > 0 and half_thickness > 0):
        raise ConfigError("carry_scene: need grasp_spacing > 0.2 m, mass > 0, thickness > 0")
    c = np.array([center[0], center[1], FLANGE_AT_QN[2]])
    if n == 2:
        shape = "box"
        half = np.array([0.5 * grasp_spacing - GRIPPER, 0.5 * width, half_thickness])
        grasp_obj = np.array([[-0.5 * grasp_spacing, 0, 0], [0.5 * grasp_spacing, 0, 0]])
        headings = np.array([0.0, np.pi])
        load = RigidLoad.box(mass, half)
        size = half
    else:
        shape = "cylinder"
        rho = 0.5 * grasp_spacing
        radius = rho - GRIPPER
        ang = np.pi + 2 * np.pi * np.arange(n) / n  # grasp k at angle ang_k from the centre
        grasp_obj = np.column_stack([rho * np.cos(ang), rho * np.sin(ang), np.zeros(n)])
        headings = ang + np.pi  # tool axis points to the centre
        Izz = 0.5 * mass * radius**2
        Ixx = mass * (3 * radius**2 + (2 * half_thickness) ** 2) / 12
        load = RigidLoad(mass, np.diag([Ixx, Ixx, Izz]))
        size = np.array([radius, half_thickness, 0.0])
    poses = np.array([platform_pose_for_grasp(c + g, h) for g, h in zip(grasp_obj, headings, strict=False)])

    spec = robots.platform_room_spec(poses=poses)
    if link_mass_scale != 1.0:
        robots.scale_link_masses(spec, "platform", link_mass_scale)
    body = spec.worldbody.add_body(name="object", pos=c)
    body.add_freejoint(name="object_free")
    gtype = mujoco.mjtGeom.mjGEOM_BOX if shape == "box" else mujoco.mjtGeom.mjGEOM_CYLINDER
    body.add_geom(name="object_geom", type=gtype, size=size, rgba=[0.72, 0.5, 0.28, 1.0],
                  mass=0.0, contype=1, conaffinity=1)
    body.mass = load.mass
    body.inertia = np.diag(load.inertia)
    body.ipos = [0.0, 0.0, 0.0]
    body.explicitinertial = True
    body.add_site(name="object_site", size=[0.015], rgba=[0.1, 0.6, 0.1, 1])
    h = None
    if handle is not None:
        h = np.asarray(handle, float)
        if h.shape != (3,) or not np.all(np.isfinite(h)):
            raise ConfigError(f"handle must be 3 finite numbers (m), got {handle}")
        body.add_site(name="handle", pos=h, size=[0.03], rgba=[0.9, 0.2, 0.2, 1])
        body.add_geom(name="handle_geom", type=mujoco.mjtGeom.mjGEOM_CAPSULE, pos=h,
                      size=[0.015, 0.05, 0], rgba=[0.2, 0.2, 0.2, 1], contype=0, conaffinity=0,
                      mass=0.0)
    stand_top = c[2] - half_thickness
    if stand:
        sz = 0.12
        spec.worldbody.add_geom(name="stand", type=mujoco.mjtGeom.mjGEOM_BOX,
                                pos=[c[0], c[1], 0.5 * stand_top],
                                size=[sz, sz, 0.5 * stand_top], rgba=[0.45, 0.45, 0.5, 1])
    for k in range(1, n + 1):
        eq = spec.add_equality(name=f"grasp{k}", type=mujoco.mjtEq.mjEQ_WELD,
                               objtype=mujoco.mjtObj.mjOBJ_BODY, name1=f"platform{k}/flange",
                               name2="object", active=False)
        eq.solref = list(WELD_SOLREF)
        for link in GRIPPER_LINKS:
            spec.add_exclude(bodyname1=f"platform{k}/{link}", bodyname2="object")
    # the home keyframe: platforms at their poses, the load on its stand
    key = spec.keys[0]
    qpos = np.array(key.qpos, float)
    qpos = np.concatenate([qpos[:9 * n], c, [1.0, 0.0, 0.0, 0.0]])
    key.qpos = qpos
    path = robots.write_spec(spec, stem or f"carry_{n}" + ("" if link_mass_scale == 1.0 else
                                                          f"_links{link_mass_scale:g}"))
    return CarryScene(path=path, n_robots=n, poses=poses, load=load, object_pos=c,
                      object_yaw=0.0, grasp_points=grasp_obj, shape=shape, size=np.asarray(size),
                      handle=h, stand_top=float(stand_top))


class Grippers:
    """The grasps in the plant: weld equalities ``graspk`` between ``platformk/flange`` and the
    load, closed at grasp time at the current relative pose (no jump), and a grip limit.

    ``grip_force_limit`` (N) / ``grip_moment_limit`` (N·m): a grasp whose wrench exceeds a limit
    for ``slip_time`` s lets go (the weld is deactivated): the load may drop.
    """

    def __init__(self, plant: Plant, n: int, *, grip_force_limit: float = 600.0,
                 grip_moment_limit: float = 60.0, slip_time: float = 0.02):
        m = plant.model
        self.plant, self.n = plant, int(n)
        self.eq = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, f"grasp{k}")
                            for k in range(1, n + 1)])
        if np.any(self.eq < 0):
            raise ConfigError("scene has no grasp equality constraints grasp1…graspN")
        self.flange = np.array([plant.body_id(f"platform{k}/flange") for k in range(1, n + 1)])
        self.site = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"platform{k}/ft_site")
                              for k in range(1, n + 1)])
        self.obj = plant.body_id("object")
        self.force_limit, self.moment_limit = float(grip_force_limit), float(grip_moment_limit)
        self._limits = np.array([self.force_limit, self.moment_limit])  # against loads() rows
        self.slip_steps = max(1, int(round(slip_time / plant.dt)))
        self._over = np.zeros(self.n, dtype=int)
        self.released = np.zeros(self.n, dtype=bool)
        ids = [(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, f"platform{k}/ft_force"),
                mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, f"platform{k}/ft_torque"))
               for k in range(1, n + 1)]
        self._ft = [(int(m.sensor_adr[a]), int(m.sensor_adr[b])) for a, b in ids]
        # sensordata indices (N, 2, 3) of every wrist's [force; torque]: one gather per cycle
        self._ft_idx = np.array([[np.arange(fa, fa + 3), np.arange(ta, ta + 3)]
                                 for fa, ta in self._ft])

    def close(self, k: int) -> None:
        """Close gripper ``k`` (0-based): weld at the current flange–load relative pose."""
        m, d = self.plant.model, self.plant.data
        b1, b2 = self.flange[k], self.obj
        R1 = d.xmat[b1].reshape(3, 3)
        R2 = d.xmat[b2].reshape(3, 3)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, (R1.T @ R2).ravel())
        e = self.eq[k]
        # the weld point is the grasp point (the flange origin), in the load's frame: the grasp
        # wrench acts there, not about the load's centre (no lever arm in the soft constraint)
        # MuJoCo's weld: anchor (body2 frame) = data[0:3]; its match on body1 is the point
        # data[3:6] (body1 frame) — both the flange origin here; data[6:10] the relative rotation
        m.eq_data[e, 0:3] = R2.T @ (d.xpos[b1] - d.xpos[b2])
        m.eq_data[e, 3:6] = 0.0
        m.eq_data[e, 6:10] = quat
        m.eq_data[e, 10] = 1.0  # torquescale
        d.eq_active[e] = 1
        self.released[k] = False

    def open(self, k: int) -> None:
        self.plant.data.eq_active[self.eq[k]] = 0

    def closed(self) -> np.ndarray:
        return self.plant.data.eq_active[self.eq].astype(bool)

    def wrenches(self) -> np.ndarray:
        """(N, 6) grasp wrenches on the load [f; m] (N, N·m), world axes, moment about each flange
        (from the wrist sensors: the plant's ground truth, for metrics)."""
        d = self.plant.data
        R = d.site_xmat[self.site].reshape(self.n, 1, 3, 3)  # each sensor's axes, world
        return (R @ d.sensordata[self._ft_idx][..., None]).reshape(self.n, 6)  # [R f; R m]

    @staticmethod
    def loads(wrenches: np.ndarray) -> np.ndarray:
        """(N, 2) ``[‖f_k‖, ‖m_k‖]`` of grasp wrenches (N, 6) [f; m] (N, N·m)."""
        w = np.asarray(wrenches, float)
        return np.sqrt(np.add.reduce(np.square(w).reshape(len(w), 2, 3), axis=2))

    def readings(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Robot k's wrist sensor readings (ft_force, ft_torque), sensor axes (copies)."""
        sd = self.plant.data.sensordata
        fa, ta = self._ft[k]
        return sd[fa:fa + 3].copy(), sd[ta:ta + 3].copy()

    def enforce_limits(self, wrenches: np.ndarray | None = None,
                       loads: np.ndarray | None = None) -> bool:
        """Release any grasp whose wrench has exceeded the grip limits for ``slip_time``; returns
        True when a grasp let go at this call (``loads``: :meth:`loads` of ``wrenches``, when
        the caller has them)."""
        L = self.loads(self.wrenches() if wrenches is None else wrenches) if loads is None \
            else loads
        if (L <= self._limits).all():  # every grasp within both limits (the usual cycle)
            self._over[:] = 0
            return False
        over = self.closed() & ((L[:, 0] > self.force_limit) | (L[:, 1] > self.moment_limit))
        self._over += 1
        self._over *= over  # steps over a limit in a row
        slip = self._over >= self.slip_steps
        if not slip.any():
            return False
        for k in np.flatnonzero(slip):
            self.open(int(k))
            self.released[k] = True
        return True


def object_state(plant: Plant, body: int | None = None) -> tuple[np.ndarray, np.ndarray,
                                                                 np.ndarray]:
    """The load's true pose and twist (plant ground truth, for metrics only): position (3,),
    rotation (3 × 3), twist (6,) [linear of the centre of mass; angular], world axes.
    ``body``: the load's body id (``plant.body_id("object")``, looked up when None)."""
    d = plant.data
    b = plant.body_id("object") if body is None else body
    p = d.xpos[b].copy()
    R = d.xmat[b].reshape(3, 3).copy()
    jid = plant.model.body_jntadr[b]
    va = plant.model.jnt_dofadr[jid]
    # free joint qvel: linear velocity (world), angular velocity (body frame)
    v = d.qvel[va:va + 3].copy()
    w = R @ d.qvel[va + 3:va + 6]
    return p, R, np.concatenate([v, w])
