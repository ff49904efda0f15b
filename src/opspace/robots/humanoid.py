"""A 24-DOF humanoid (the paper's Fig. 2), from ``assets/humanoid24.xml``.

**Base.** The pelvis is fixed to the world (a humanoid on a stand, soles 1 cm above the floor):
no floating base, no foot contact. Every coordinate is a hinge, so MuJoCo's and Pinocchio's
``q`` and ``v`` coincide (nq = nv = 24). The root body is the visual-only ``stand`` at the world
origin (10 kg, fixed, no effect on the dynamics) and the pelvis is placed in it: Pinocchio's MJCF
parser drops the pose of a root body, so a root away from the origin would put Pinocchio's frames
0.9 m below MuJoCo's.

**Coordinates** (in q order; axes are +x, +y or +z of the body frame, which at q = 0 is aligned
with the world: x forward, y to the robot's left, z up; q = 0 is standing, arms hanging, palms
towards the thighs):

==========================================  ============================================
``waist_pitch, waist_roll, waist_yaw``      lumbar flexion (+ = forward), side bend, axial turn
``neck_yaw, neck_pitch, neck_roll``         head pan, tilt (+ = down), roll
``l_shoulder_pitch … l_wrist_pitch`` (7)    shoulder pitch (− = forward flexion), roll (+ = left
                                            abduction), yaw; elbow (− = flexion); forearm yaw
                                            (pronation/supination); wrist roll, wrist pitch
``r_shoulder_pitch … r_wrist_pitch`` (7)    the mirror image (roll: − = right abduction)
``l_hip_pitch, l_knee, r_hip_pitch, r_knee``  hip (− = flexion), knee (+ = flexion)
==========================================  ============================================

Each joint has a motor actuator of the same name (gear 1, ``ctrlrange`` = :data:`JOINTS` torque).

**Mass properties.** de Leva (1996), *Adjustments to Zatsiorsky-Seluyanov's segment inertia
parameters*, J. Biomech. 29(9):1223-1230, Table 4, male: body mass 73.0 kg, stature 1.741 m
(the sample's means). Segment lengths, masses (fraction of body mass), centres of mass (fraction
of the length from the proximal end point, on the segment axis) and radii of gyration (fraction of
the length; sagittal → body x axis, transverse → y, longitudinal → segment axis) are in
:data:`DE_LEVA_MALE`; :func:`segment_inertial` turns them into the MJCF ``<inertial>`` s. The
trunk is de Leva's three sub-segments (upper trunk CERV–XYPH, middle trunk XYPH–OMPH, lower
trunk OMPH–MIDH), the head is VERT–CERV (head + neck), the shank KJC–LMAL, the hand WJC–MET3.
Joints whose anatomical counterpart is a 2- or 3-DOF joint are split into hinges on small
*hub* bodies (MuJoCo needs positive mass on every moving body): 11 hubs of
:data:`HUB_MASS` each, in addition to the 73 kg (total 73.55 kg).

**Not from de Leva** (stated estimates): the lateral positions of the hip (±0.085 m) and
shoulder (±0.18 m) joint centres and the shoulder height (1.40 m), the ankle height (chosen so
that sole-to-vertex equals the 1.741 m stature), the collision capsules (circumference-like
radii), joint ranges (rounded normal adult ranges of motion) and the actuator torque limits
(rounded adult-male peak joint strengths, sized so the controller never saturates in the
scenario). No armature, damping or friction: the controller's model (Pinocchio, same file) is
exact.

**Frames.** Sites ``left_hand`` / ``right_hand`` on the palm surface (site axes = hand body axes:
at q = 0 the fingers point along −z and the palm normal is ∓y) and ``head`` between the eyes
(its x axis is the gaze direction). Bodies: ``pelvis`` (fixed), ``abdomen``, ``chest`` (the
upper torso: the upright-torso task acts on it), ``head_link``, ``l_upper_arm``, ``l_forearm``,
``l_hand``, ``l_thigh``, ``l_shank``, ``l_foot`` and the ``r_`` mirrors.

**Self-collision.** Robot geoms collide with each other except parent/child bodies and the
``<exclude>`` d pairs that always touch or cannot move relative to each other
(pelvis–abdomen, chest–upper arms, chest–head, the two legs, which only move in parallel
sagittal planes). :func:`self_collision_pairs` lists the capsule/sphere pairs MuJoCo checks —
the same pairs :class:`opspace.behaviors.SelfCollisionAvoidance` keeps apart.
"""

from __future__ import annotations

import functools
from pathlib import Path

import mujoco
import numpy as np

from opspace.model import RobotModel
from opspace.robots._assets import asset_path, write_generated

MJCF_NAME = "humanoid24.xml"

BODY_MASS = 73.0
"""de Leva's male sample mean body mass [kg]."""
STATURE = 1.741
"""de Leva's male sample mean stature [m]."""
HUB_MASS = 0.05
"""Mass of each hub body between the hinges of a multi-DOF joint [kg] (inertia 2e-5 kg m²)."""
HUB_INERTIA = 2e-5

#: de Leva (1996) Table 4, male: segment → (end points, length [m], mass fraction,
#: CM fraction from the first end point, radii of gyration fractions (sagittal, transverse,
#: longitudinal)).
DE_LEVA_MALE = {
    "head": ("VERT-CERV", 0.2429, 0.0694, 0.5002, (0.303, 0.315, 0.261)),
    "upper_trunk": ("CERV-XYPH", 0.2421, 0.1596, 0.5066, (0.505, 0.320, 0.465)),
    "middle_trunk": ("XYPH-OMPH", 0.2155, 0.1633, 0.4502, (0.482, 0.383, 0.468)),
    "lower_trunk": ("OMPH-MIDH", 0.1457, 0.1117, 0.6115, (0.615, 0.551, 0.587)),
    "upper_arm": ("SJC-EJC", 0.2817, 0.0271, 0.5772, (0.285, 0.269, 0.158)),
    "forearm": ("EJC-WJC", 0.2689, 0.0162, 0.4574, (0.276, 0.265, 0.121)),
    "hand": ("WJC-MET3", 0.0862, 0.0061, 0.7900, (0.628, 0.513, 0.401)),
    "thigh": ("HJC-KJC", 0.4222, 0.1416, 0.4095, (0.329, 0.329, 0.149)),
    "shank": ("KJC-LMAL", 0.4340, 0.0433, 0.4459, (0.255, 0.249, 0.103)),
    "foot": ("HEEL-TTIP", 0.2581, 0.0137, 0.4415, (0.257, 0.245, 0.124)),
}

#: MJCF body → de Leva segment.
BODY_SEGMENTS = {
    "pelvis": "lower_trunk", "abdomen": "middle_trunk", "chest": "upper_trunk",
    "head_link": "head",
    "l_upper_arm": "upper_arm", "l_forearm": "forearm", "l_hand": "hand",
    "r_upper_arm": "upper_arm", "r_forearm": "forearm", "r_hand": "hand",
    "l_thigh": "thigh", "l_shank": "shank", "l_foot": "foot",
    "r_thigh": "thigh", "r_shank": "shank", "r_foot": "foot",
}

#: Hub bodies (mass :data:`HUB_MASS`), between the hinges of one anatomical joint.
HUB_BODIES = ("lumbar", "neck_yaw_link", "neck_pitch_link",
              "l_shoulder_pitch_link", "l_shoulder_roll_link", "l_wrist_yaw_link",
              "l_wrist_roll_link",
              "r_shoulder_pitch_link", "r_shoulder_roll_link", "r_wrist_yaw_link",
              "r_wrist_roll_link")

# Heights of de Leva's landmarks at q = 0 [m], soles 0.01 m above the floor.
SOLE_GAP = 0.01
LMAL_HEIGHT = SOLE_GAP + 0.04  # lateral malleolus: 0.04 m above the sole (chosen, see docstring)
KJC_HEIGHT = LMAL_HEIGHT + DE_LEVA_MALE["shank"][1]
HJC_HEIGHT = KJC_HEIGHT + DE_LEVA_MALE["thigh"][1]      # = MIDH, the pelvis origin
OMPH_HEIGHT = HJC_HEIGHT + DE_LEVA_MALE["lower_trunk"][1]  # waist pitch/roll axes
XYPH_HEIGHT = OMPH_HEIGHT + DE_LEVA_MALE["middle_trunk"][1]  # chest origin (waist yaw)
CERV_HEIGHT = XYPH_HEIGHT + DE_LEVA_MALE["upper_trunk"][1]  # neck joints
VERT_HEIGHT = CERV_HEIGHT + DE_LEVA_MALE["head"][1]
SHOULDER = np.array([0.0, 0.18, 1.40])
"""Left shoulder joint centre at q = 0 [m] (estimate; the right one is mirrored in y)."""
HIP_HALF_WIDTH = 0.085
"""Lateral offset of each hip joint centre from the mid-hip point [m] (estimate)."""

#: joint → (axis, lower [rad], upper [rad], torque limit [N·m]), in q order.
JOINTS = {
    "waist_pitch": ("y", -0.5, 1.2, 250.0),
    "waist_roll": ("x", -0.6, 0.6, 200.0),
    "waist_yaw": ("z", -0.8, 0.8, 120.0),
    "neck_yaw": ("z", -1.4, 1.4, 20.0),
    "neck_pitch": ("y", -1.0, 1.1, 40.0),
    "neck_roll": ("x", -0.7, 0.7, 30.0),
    "l_shoulder_pitch": ("y", -3.0, 1.0, 100.0),
    "l_shoulder_roll": ("x", -0.6, 2.8, 90.0),
    "l_shoulder_yaw": ("z", -1.5, 1.5, 50.0),
    "l_elbow": ("y", -2.5, 0.0, 80.0),
    "l_forearm_yaw": ("z", -1.5, 1.5, 12.0),
    "l_wrist_roll": ("x", -1.4, 1.2, 15.0),
    "l_wrist_pitch": ("y", -0.6, 0.6, 12.0),
    "r_shoulder_pitch": ("y", -3.0, 1.0, 100.0),
    "r_shoulder_roll": ("x", -2.8, 0.6, 90.0),
    "r_shoulder_yaw": ("z", -1.5, 1.5, 50.0),
    "r_elbow": ("y", -2.5, 0.0, 80.0),
    "r_forearm_yaw": ("z", -1.5, 1.5, 12.0),
    "r_wrist_roll": ("x", -1.2, 1.4, 15.0),
    "r_wrist_pitch": ("y", -0.6, 0.6, 12.0),
    "l_hip_pitch": ("y", -2.0, 0.5, 200.0),
    "l_knee": ("y", 0.0, 2.3, 200.0),
    "r_hip_pitch": ("y", -2.0, 0.5, 200.0),
    "r_knee": ("y", 0.0, 2.3, 200.0),
}
#: Joint velocity limit of every joint [rad/s]: a stated typical value (the MJCF, like the
#: humanoid's source data, has none), the order of the rated joint speeds of electrically
#: actuated humanoid joints (3–10 rad/s) and well below human peak joint speeds in fast
#: movements (over 10 rad/s at the elbow); 3.3× the fastest joint of the ``humanoid`` scenario
#: (neck pitch, 1.84 rad/s). The model carries it as Pinocchio's ``velocityLimit``, so its
#: reflexes (:func:`opspace.safety.model_limits`) stop the robot above it.
VELOCITY_LIMIT = 6.0
JOINT_NAMES = tuple(JOINTS)
"""The 24 hinge joints (and their motors, same names), in q order."""
ARM_JOINTS = {side: tuple(j for j in JOINT_NAMES if j.startswith(f"{side}_") and
                          not j.endswith(("hip_pitch", "knee"))) for side in ("l", "r")}
LEG_JOINTS = ("l_hip_pitch", "l_knee", "r_hip_pitch", "r_knee")
TORSO_JOINTS = ("waist_pitch", "waist_roll", "waist_yaw")
NECK_JOINTS = ("neck_yaw", "neck_pitch", "neck_roll")

LEFT_HAND = "left_hand"
RIGHT_HAND = "right_hand"
HEAD = "head"
TORSO = "chest"

_HOME_ARM = {"shoulder_pitch": -0.35, "shoulder_roll": 0.2, "shoulder_yaw": 0.25, "elbow": -1.5,
             "forearm_yaw": 0.0, "wrist_roll": 0.0, "wrist_pitch": 0.0}


def _posture(**joints: float) -> np.ndarray:
    q = np.zeros(len(JOINT_NAMES))
    for name, val in joints.items():
        q[JOINT_NAMES.index(name)] = val
    q.setflags(write=False)
    return q


def _home() -> np.ndarray:
    vals = {"neck_pitch": 0.35, "l_hip_pitch": -0.2, "l_knee": 0.2, "r_hip_pitch": -0.2,
            "r_knee": 0.2}
    for k, v in _HOME_ARM.items():
        mirror = -1.0 if k in ("shoulder_roll", "shoulder_yaw", "forearm_yaw", "wrist_roll") else 1.0
        vals[f"l_{k}"] = v
        vals[f"r_{k}"] = mirror * v
    return _posture(**vals)


POSTURES = {
    "zero": _posture(),
    "home": _home(),
}
"""Named postures [rad]: ``zero`` (q = 0: arms hanging, touching the hips — not collision-free),
``home`` (forearms forward, elbows bent, knees slightly bent, shanks vertical; the MJCF
keyframe ``home``)."""


def segment_inertial(segment: str, body_mass: float = BODY_MASS
                     ) -> tuple[float, float, np.ndarray]:
    """de Leva (1996) inertial of ``segment``: (mass [kg], distance of the centre of mass from the
    proximal end point along the segment [m], principal moments about the centre of mass
    ``(I_sag, I_trans, I_long)`` [kg m²] = ``m (r L)²``)."""
    _, length, frac, com, radii = DE_LEVA_MALE[segment]
    m = frac * body_mass
    return m, com * length, m * (np.asarray(radii) * length) ** 2


def humanoid24_path() -> Path:
    """Path of the humanoid MJCF (``opspace/assets/humanoid24.xml``)."""
    return asset_path(MJCF_NAME)


def humanoid24(*, backend: str | None = None) -> RobotModel:
    """The 24-DOF humanoid (pelvis fixed to the world), joints :data:`JOINT_NAMES`, sites
    ``left_hand``, ``right_hand``, ``head``, joint velocity limits :data:`VELOCITY_LIMIT`;
    ``backend`` as :meth:`RobotModel.from_mjcf`."""
    model = RobotModel.from_mjcf(humanoid24_path(), backend=backend)
    model.pin_model.velocityLimit = np.full(model.nv, VELOCITY_LIMIT)
    return model


def self_collision_pairs(mj: mujoco.MjModel | None = None) -> list[tuple[str, str]]:
    """The robot's self-collision geom pairs (names), as MuJoCo filters them.

    A pair of capsule/sphere geoms that MuJoCo's broad phase would test: both collide
    (``contype & conaffinity``), different weld bodies, not parent/child (MuJoCo's
    ``filterparent``) and not ``<exclude>`` d. Both bodies belong to the robot.
    """
    if mj is None:
        mj = mujoco.MjModel.from_xml_path(str(humanoid24_path()))
    kinds = (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_SPHERE))
    excluded = set(int(s) for s in mj.exclude_signature[: mj.nexclude])
    geoms = [g for g in range(mj.ngeom) if int(mj.geom_type[g]) in kinds and
             mj.geom_bodyid[g] != 0 and (mj.geom_contype[g] or mj.geom_conaffinity[g])]
    pairs = []
    for a_i, g1 in enumerate(geoms):
        for g2 in geoms[a_i + 1:]:
            if not ((mj.geom_contype[g1] & mj.geom_conaffinity[g2]) or
                    (mj.geom_contype[g2] & mj.geom_conaffinity[g1])):
                continue
            b1, b2 = int(mj.geom_bodyid[g1]), int(mj.geom_bodyid[g2])
            w1, w2 = int(mj.body_weldid[b1]), int(mj.body_weldid[b2])
            if w1 == w2:
                continue
            p1, p2 = int(mj.body_weldid[mj.body_parentid[w1]]), int(mj.body_weldid[mj.body_parentid[w2]])
            if w1 != 0 and w2 != 0 and (p1 == w2 or p2 == w1):  # filterparent skips the world
                continue
            lo, hi = min(b1, b2), max(b1, b2)
            if (lo << 16) + hi in excluded:
                continue
            pairs.append((mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_GEOM, g1),
                          mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_GEOM, g2)))
    return pairs


# ------------------------------------------------------------------------------- the scene
BOX_SIZE = (0.24, 0.30, 0.20)
"""Size (x, y, z) [m] of the manipulated box (a mocap body: the hands' targets, not a load)."""
BOX_START = np.array([0.45, 0.0, 1.12])
"""Where the box stands at the start (its centre, m): the ``humanoid`` scenario's scene."""


@functools.lru_cache(maxsize=4)
def _scene_xml(box_pos: tuple[float, float, float], table: bool) -> str:
    from opspace.robots.scenes import add_floor  # scenes imports the robots' own modules

    spec = mujoco.MjSpec.from_file(str(humanoid24_path()))
    spec.modelname = "humanoid24_scene"
    w = spec.worldbody
    add_floor(spec, (8.0, 8.0), texrepeat=(8, 8), collide=False)  # the feet never touch it
    w.add_light(name="sun", pos=[0.5, -1.0, 3.0], dir=[-0.2, 0.3, -1.0],
                type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    w.add_camera(name="overview", pos=[2.3, -1.9, 1.9], xyaxes=[0.64, 0.77, 0, -0.3, 0.25, 0.92])
    hx, hy, hz = (0.5 * s for s in BOX_SIZE)
    if table:
        top = box_pos[2] - hz
        w.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX,
                   pos=[box_pos[0] + 0.1, 0, top / 2], size=[0.14, 0.2, top / 2],
                   contype=0, conaffinity=0, rgba=[0.55, 0.42, 0.3, 1])
    box = w.add_body(name="box", mocap=True, pos=list(box_pos))
    box.add_geom(name="box", type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx, hy, hz],
                 contype=0, conaffinity=0, rgba=[0.85, 0.6, 0.25, 0.9])
    gaze = w.add_body(name="gaze_target", mocap=True, pos=list(box_pos))
    gaze.add_geom(name="gaze_target", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.012, 0, 0],
                  contype=0, conaffinity=0, rgba=[0.1, 0.6, 0.9, 0.8])
    spec.compile()
    return spec.to_xml()


def humanoid_scene(box_pos=(0.40, 0.0, 1.05), *, table: bool = True) -> Path:
    """Scene MJCF with the humanoid, a floor, light, camera ``overview``, its stand, a table and
    the mocap bodies ``box`` (at ``box_pos`` [m]) and ``gaze_target``; none of the scenery
    collides with the robot. Written to the cache (deterministic name); start with
    ``plant.reset("home")``."""
    key = tuple(float(x) for x in box_pos)
    return write_generated("humanoid24_scene", _scene_xml(key, bool(table)))
