"""How each scenario builds its whole-body controller: tasks, behaviours, priorities and gains.

One function per controller, shared by the scenarios (``opspace run``), the live viewer
(``opspace view``) and the benchmarks (``opspace bench``), so that what is measured and what is
shown is what runs.  Gains are bandwidths² (1/s²) and damping (1/s) unless noted.

==========================  ======================================================================
:func:`reach_controller`    ``reach``: pose task, then base/arm coordination + joint limits
:func:`surface_controller`  ``vacuum``, ``iron``: force/motion task at the tool, macro/mini posture
:func:`door_controller`     ``door``: hybrid task at the gripper, base/arm coordination posture
:func:`humanoid_controller` ``humanoid``: hands, gaze, torso, posture potentials (4 levels)
:func:`avoidance_controller` ``avoid*``: base (or effector) task, posture + obstacle potential
:func:`carry_controller`    ``carry*``, ``guided``: the load's point through one robot's grasp
==========================  ======================================================================
"""

from __future__ import annotations

import numpy as np

from opspace import robots
from opspace.behaviors import BaseArmCoordination, JointLimitAvoidance, NominalPosture
from opspace.control import WholeBodyController
from opspace.model import RobotModel
from opspace.tasks import PointingTask, PoseTask, PostureTask, TaskStack
from opspace.tasks.force import ForceTask, HybridTask, WristForceSensor

__all__ = ["ARM", "Q_ARM", "reach_controller", "surface_controller", "door_controller",
           "humanoid_controller", "avoidance_controller", "carry_controller", "REACH", "SURFACE",
           "DOOR", "HUMANOID", "FILTER_HZ"]

ARM = [f"joint{i}" for i in range(1, 7)]
"""The Stanford platform's PUMA 560 joints."""
Q_ARM = robots.PUMA_POSTURES["qn"]
"""The PUMA's nominal posture (Corke's ``qn``, rad)."""


# ------------------------------------------------------------------ reach
REACH = dict(kp=100.0, k_base=49.0, k_arm=25.0, kv_posture=14.0)
"""``reach``: pose-task stiffness (1/s²), posture bandwidths² (base, arm) and damping."""


def reach_controller(model: RobotModel, kp: float = REACH["kp"]):
    """``(controller, pose task)``: the effector's pose task first (``F = Λ F* + μ + p``), the
    base/arm coordination posture and joint-limit avoidance in its null space (macro/mini)."""
    task = PoseTask("ee", kp_pos=kp, kp_rot=kp)
    posture = PostureTask([BaseArmCoordination(model, ARM, Q_ARM, k_base=REACH["k_base"],
                                               k_arm=REACH["k_arm"]),
                           JointLimitAvoidance(model)], kv=REACH["kv_posture"])
    return WholeBodyController(model, [task, posture]), task


# ------------------------------------------------------------------ surface work (vacuum, iron)
SURFACE = dict(kp_pos=400.0, kp_rot=400.0, k_f=1.0, k_i=10.0, k_vf=30.0, contact_ff=0.8)
"""Default hybrid-task gains of surface work: motion kp (1/s²), force k_f (1), k_i (1/s), active
damping k_vf (1/s), friction feed-forward γ (see :class:`~opspace.tasks.force.HybridTask`)."""
FILTER_HZ = 40.0
"""Wrist force/torque sensor low-pass cut-off (Hz)."""


def surface_controller(sc, push: float, dt: float, *, gains=None,
                       approach_speed: float = 0.006, search_travel: float = 0.04,
                       k_base: float = 36.0, k_arm: float = 25.0, kv_posture: float = 12.0):
    """``(controller, force task)`` for scene ``sc``'s robot (a
    :class:`~opspace.compliance.scenes.Scene`) pushing down with ``push`` N: a
    :class:`~opspace.tasks.force.ForceTask` at the tool tip (force along the world vertical,
    motion in the five other directions) and, on the platform, the macro/mini posture (base/arm
    coordination + joint limits) in its null space; ``dt`` (s) is the sensor filter's period."""
    model, tool = sc.model, sc.tool
    g = dict(SURFACE if gains is None else gains)
    sensor = WristForceSensor(tool_mass=tool.mass, tool_com=tool.com_in_sensor(),
                              cutoff_hz=FILTER_HZ, dt=dt)
    task = ForceTask(tool.tip_site, sensor, push=push, approach_speed=approach_speed,
                     search_travel=search_travel, **g)
    if "base_x" in model.dof_names:
        behaviours = [BaseArmCoordination(model, ARM, sc.q_arm_nominal, k_base=k_base,
                                          k_arm=k_arm), JointLimitAvoidance(model)]
    else:
        behaviours = [JointLimitAvoidance(model)]
    posture = PostureTask(behaviours, kv=kv_posture)
    return WholeBodyController(model, [task, posture]), task


# ------------------------------------------------------------------ door
DOOR = dict(kp_pos=400.0, kp_rot=400.0, k_f=1.0, k_i=10.0, k_vf=30.0, k_base=36.0, k_arm=25.0,
            kv_posture=12.0)
"""``door``: hybrid-task gains (as :data:`SURFACE`) and the posture's."""


def door_controller(sc, dt: float):
    """``(controller, hybrid task)`` of the door opener (scene ``sc``): a unified motion/force
    task at the gripper (``F = Λ Ω F*_motion + Ω̄ F*_force + μ + p``) on the filtered wrist
    sensor (period ``dt`` s), base/arm coordination and joint limits in its null space."""
    model, tool = sc.model, sc.tool
    sensor = WristForceSensor(tool_mass=tool.mass, tool_com=tool.com_in_sensor(),
                              cutoff_hz=FILTER_HZ, dt=dt)
    task = HybridTask(tool.tip_site, sensor, name="door_grip",
                      **{k: DOOR[k] for k in ("kp_pos", "kp_rot", "k_f", "k_i", "k_vf")})
    posture = PostureTask([BaseArmCoordination(model, ARM, sc.q_arm_nominal,
                                               k_base=DOOR["k_base"], k_arm=DOOR["k_arm"]),
                           JointLimitAvoidance(model)], kv=DOOR["kv_posture"])
    return WholeBodyController(model, [task, posture]), task


# ------------------------------------------------------------------ humanoid
HUMANOID = dict(kp_hands=100.0, kp_gaze=100.0, kp_torso=64.0, k_nominal=16.0, kv_posture=8.0,
                k_limits=200.0, limit_margin=0.15, k_self=400.0, d0_self=0.05, k_upright=36.0,
                k_gaze=36.0)
"""``humanoid``: task stiffnesses (1/s²), posture potentials' gains, the joint-limit margin (rad),
the self-collision influence distance (m); ``k_upright``, ``k_gaze``: the potentials of
``hierarchy="paper"``."""


def humanoid_controller(model: RobotModel, hierarchy: str = "levels", q_nominal=None,
                        gaze_point=None):
    """The humanoid's controller and its parts.

    Returns ``(controller, parts)`` with ``parts`` a dict: ``hands`` (:class:`TaskStack` of the
    ``left``/``right`` :class:`PoseTask` s), ``gaze``, ``torso`` (:class:`PointingTask` s, level 2
    and 3 — with ``hierarchy="paper"`` the :class:`~opspace.behaviors.humanoid.Gaze` /
    :class:`~opspace.behaviors.humanoid.UprightTorso` potentials instead), ``posture``
    (:class:`PostureTask`), ``nominal``, ``limits``, ``self_collision``.  The gaze first looks at
    ``gaze_point`` (m; default the box's start, :data:`opspace.robots.humanoid.BOX_START`).
    """
    from opspace.behaviors.humanoid import Gaze, SelfCollisionAvoidance, UprightTorso
    from opspace.errors import ConfigError
    from opspace.robots import humanoid as hm

    h = HUMANOID
    gaze_point = hm.BOX_START if gaze_point is None else gaze_point
    q_nominal = hm.POSTURES["home"] if q_nominal is None else q_nominal
    left = PoseTask(hm.LEFT_HAND, kp_pos=h["kp_hands"], kp_rot=h["kp_hands"], name="left_hand")
    right = PoseTask(hm.RIGHT_HAND, kp_pos=h["kp_hands"], kp_rot=h["kp_hands"],
                     name="right_hand")
    hands = TaskStack([left, right], name="hands")
    nominal = NominalPosture(model, q_nominal, k=h["k_nominal"])
    limits = JointLimitAvoidance(model, margin=h["limit_margin"], k=h["k_limits"])
    self_collision = SelfCollisionAvoidance(model, d0=h["d0_self"], k=h["k_self"])
    parts = {"hands": hands, "left": left, "right": right, "nominal": nominal, "limits": limits,
             "self_collision": self_collision}
    if hierarchy == "levels":
        gaze = PointingTask(hm.HEAD, "x", kp=h["kp_gaze"], name="gaze")
        gaze.set_target(point=gaze_point)
        torso = PointingTask(hm.TORSO, "z", kp=h["kp_torso"], name="torso")
        torso.set_target(direction=(0.0, 0.0, 1.0))
        posture = PostureTask([nominal, limits, self_collision], kv=h["kv_posture"])
        tasks = [hands, gaze, torso, posture]
    elif hierarchy == "paper":
        gaze = Gaze(model, target=gaze_point, k=h["k_gaze"])
        torso = UprightTorso(model, k=h["k_upright"])
        posture = PostureTask([nominal, limits, self_collision, torso, gaze], kv=h["kv_posture"])
        tasks = [hands, posture]
    else:
        raise ConfigError(f"hierarchy must be 'levels' or 'paper', got {hierarchy!r}")
    parts.update(gaze=gaze, torso=torso, posture=posture)
    return WholeBodyController(model, tasks), parts


# ------------------------------------------------------------------ elastic-strip avoidance
def avoidance_controller(model: RobotModel, kin, q_nominal, *, manipulation: bool = False):
    """The controller tracking an elastic strip (``avoid``, ``avoid-person``, ``avoid-many``).

    Transport (default): the base follows the strip's base coordinates (a joint-space
    :class:`~opspace.strips.execution.ConfigurationTask`, kp 100), the arm holds ``q_nominal``
    (arm posture bandwidth² 25) and the obstacle potential (``kin``'s hull; k_r 400 N, d0 0.25 m)
    acts on the arm's joints, all in the null space, applied as ``Γ = Jᵀ F + Nᵀ Γ_posture``.
    ``manipulation``: the effector's pose (kp 100) first; posture (25 on every joint) and
    obstacle potential on the whole body in its null space.

    Returns ``(controller, task, obstacle behaviour, nominal posture)``.
    """
    from opspace.behaviors.obstacles import ObstacleAvoidance
    from opspace.strips.execution import ConfigurationTask

    k_post = np.zeros(model.nv)
    k_post[3:] = 25.0
    if manipulation:  # effector task first; the posture tracks the strip's configuration
        k_post[:3] = 25.0
        task = PoseTask("ee", kp_pos=100.0, kp_rot=100.0, name="effector")
        avoid = ObstacleAvoidance(kin, k_r=400.0, d0=0.25)
    else:  # transport: the base follows the strip, the arm holds its posture
        task = ConfigurationTask(model, ["base_x", "base_y", "base_yaw"], kp=100.0, name="base")
        avoid = ObstacleAvoidance(kin, k_r=400.0, d0=0.25, dofs=np.arange(3, 9))
    nominal = NominalPosture(model, q_nominal, k_post)
    posture = PostureTask([nominal, avoid, JointLimitAvoidance(model)], kv=14.0)
    ctl = WholeBodyController(model, [task, posture], posture_mode="projected")
    return ctl, task, avoid, nominal


# ------------------------------------------------------------------ cooperative carrying
def carry_controller(model: RobotModel, gains):
    """One platform's whole-body controller for carrying (``gains``: a
    :class:`~opspace.cooperation.mission.CarryGains`): the load's operational point (through its
    grasp) as level 1, base/arm coordination and joint limits as the posture, applied as the
    paper's eq. (8), ``Γ = J_oᵀ F + Nᵀ Γ_posture`` (``posture_mode="projected"``).

    Returns ``(controller, object task)``."""
    from opspace.cooperation.grasp import ObjectTask

    task = ObjectTask("flange", gains.kp_pos, gains.kp_rot, gains.kv_pos, gains.kv_rot)
    posture = PostureTask([BaseArmCoordination(model, ARM, Q_ARM, k_base=gains.k_base,
                                               k_arm=gains.k_arm),
                           JointLimitAvoidance(model)], kv=gains.kv_posture)
    return WholeBodyController(model, [task, posture], posture_mode="projected"), task
