"""``door``: a Stanford platform grasps a lever handle, unlatches and pulls a door open ≥ 80°."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from opspace.compliance import scenes
from opspace.compliance.door import PHASES, DoorOpening
from opspace.compliance.sensing import FTSensorModel
from opspace.recipes import ARM, DOOR, door_controller
from opspace.safety import Reflexes, model_limits
from opspace.scenarios._run import RunConfig, finish_run
from opspace.session import servo_loop
from opspace.sim import Plant, Recorder

NAME = "door"
DESCRIPTION = (
    "A Stanford platform with a gripper on its wrist force/torque sensor opens a latched, spring-"
    "closed door (0.82 m, 15 kg; closer 3 N·m/rad, hinge damping 2 N·m·s/rad; lever handle with a "
    "return spring whose latch bolt catches a keeper on the jamb). It reaches the lever and grasps "
    "it (a weld made at grasp time), turns it 0.6 rad to lift the bolt, then pulls the door open "
    "to 90°. The gripper runs a unified motion/force task (F = Λ Ω F*_motion + Ω̄ F*_force + μ + "
    "p): motion only along the estimated tangent of the handle's path and about the lever's "
    "axis, zero force/torque (compliance) in the four other directions, so the door's hinge "
    "guides the hand along its circle; the tangent comes from the measured hand velocity, the "
    "radius is never given (the robot's estimate is reported). The base is moved only by the "
    "posture behaviour (base/arm coordination) in the null space: it backs off and swings round "
    "the opening door. Interaction forces are the plant's (exact wrist wrench, tool weight "
    "removed).")
DURATION = 16.0  # s
KEY_METRICS = ("door_opened", "door_angle_max_deg", "time_to_80deg_s", "interaction_force_peak_n")
#: ``-o key=value`` options and their valid values (checked before a run)
OPTIONS = {}
TARGET_DEG = 90.0
CHANNELS = [("tip_pos", (3,)), ("tip_target", (3,)), ("door_angle_est", ()), ("ft_ideal", (6,)),
            ("ft_up", (3,)), ("grasp_pos", (3,)), ("grasped", ()), ("f_sensed", (6,)),
            ("phase", ()), ("radius_est", ()), ("saturated", ())]
"""Recorded each cycle: what only the loop knows; the rest follows from the log after the run."""


def close_gripper(plant: Plant, eq_name: str, body1: str, body2: str) -> None:
    """The world side of grasping: weld ``body2`` to ``body1`` at their current relative pose."""
    m, d = plant.model, plant.data
    eid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, eq_name)
    b1, b2 = plant.body_id(body1), plant.body_id(body2)
    q1inv = np.zeros(4)
    mujoco.mju_negQuat(q1inv, d.xquat[b1])
    rp, rq = np.zeros(3), np.zeros(4)
    mujoco.mju_rotVecQuat(rp, d.xpos[b2] - d.xpos[b1], q1inv)
    mujoco.mju_mulQuat(rq, q1inv, d.xquat[b2])
    m.eq_data[eid, 0:3] = 0.0
    m.eq_data[eid, 3:6] = rp
    m.eq_data[eid, 6:10] = rq
    m.eq_data[eid, 10] = 1.0
    d.eq_active[eid] = 1


def _derive(rec: Recorder, plant: Plant, port, sc, arm_idx, hinge: int, lever: int) -> None:
    """The channels that follow exactly from the log, added after the run (whole arrays):
    ``tau`` = ctrl × gear, base pose, door and lever angles, arm posture deviation, and the
    plant's interaction wrench at the wrist: the exact sensor reading (``ft_ideal``) minus the
    gripper's weight (``ft_up`` = world up in sensor axes), ``f_int``/``t_int`` its force and
    torque norms once grasped; ``handle_dist`` = |grasp centre − lever grip| (m)."""
    a, m, tool = rec.arrays, plant.model, sc.tool
    qpos = a["qpos"]
    a["tau"] = a["ctrl"][:, port.act] * m.actuator_gear[port.act, 0]
    a["base_xy"] = qpos[:, port.qadr[:2]]
    a["base_yaw"] = qpos[:, port.qadr[2]]
    a["door_angle"] = qpos[:, hinge]
    a["lever_angle"] = qpos[:, lever]
    a["arm_dev"] = np.linalg.norm(qpos[:, port.qadr[arm_idx]] - sc.q_arm_nominal, axis=1)
    g_s = a["ft_up"] * (tool.mass * 9.81)
    f = a["ft_ideal"][:, :3] - g_s
    t = a["ft_ideal"][:, 3:] - np.cross(tool.com_in_sensor(), g_s)
    on = a["grasped"] > 0
    a["f_int"] = np.where(on, np.linalg.norm(f, axis=1), 0.0)
    a["t_int"] = np.where(on, np.linalg.norm(t, axis=1), 0.0)
    a["handle_dist"] = np.linalg.norm(a["tip_pos"] - a["grasp_pos"], axis=1)


class DoorSession:
    """``door`` one servo period at a time (a :class:`~opspace.session.Session`): the behaviour
    (:class:`~opspace.compliance.door.DoorOpening`) sets the hybrid task's targets, closes the
    gripper when it asks, the controller runs on the sensed wrench."""

    def __init__(self, seed: int = 0, duration: float | None = None):
        self.sc = sc = scenes.door_scene()
        self.door = sc.info["door"]
        model, tool, prefix = sc.model, sc.tool, sc.prefix
        self.model = model
        self.plant = plant = Plant(sc.path)
        self.dt = plant.dt
        self.port = plant.port(model, prefix)
        plant.reset("home")
        self.ctl, self.task = door_controller(sc, plant.dt)
        self.reflexes = Reflexes(model, model_limits(model), plant.dt)  # opspace.safety
        self.ft = FTSensorModel(self.port, seed=seed)
        rng = np.random.default_rng(seed + 1)
        self.believed = sc.info["grasp_point"] + rng.normal(0.0, 0.002, 3)  # perception: ±2 mm
        self.behaviour = DoorOpening(self.task, grasp_point=self.believed,
                                     grasp_R=sc.info["tip_R"], pull_dir=(0.0, -1.0),
                                     pregrasp_tip=sc.info["pregrasp_tip"],
                                     target_angle=math.radians(TARGET_DEG), dt=plant.dt)
        m = plant.model
        self.hinge = m.joint("door_hinge").qposadr[0]
        self.lever = m.joint("door_lever_hinge").qposadr[0]
        self.steps = int(round((duration or DURATION) / plant.dt))
        self.rec = Recorder(plant, self.steps)
        for name, shape in CHANNELS:
            self.rec.channel(name, shape)
        self.arm_idx = np.array([model.dof_index(j) for j in ARM])
        self.sid = m.site(prefix + "ft_site").id
        self.grasp_site = m.site("door_grasp").id
        self.tip_site = m.site(prefix + tool.tip_site).id
        d = plant.data  # the rows the loop reads (views: MuJoCo keeps these arrays in place)
        self._tip_pos, self._grasp_pos = d.site_xpos[self.tip_site], d.site_xpos[self.grasp_site]
        self._ft_up = d.site_xmat[self.sid, 6:9]  # world up in sensor axes (R_sᵀ ẑ)
        self.last: dict = {}

    def step(self) -> None:
        plant, behaviour, task, ft, d = self.plant, self.behaviour, self.task, self.ft, self.plant.data
        behaviour.update()
        if behaviour.wants_grasp and not behaviour.is_grasped:
            close_gripper(plant, self.sc.info["grasp_eq"], self.sc.prefix + self.sc.tool.name,
                          "door_lever")
            behaviour.grasped()
        q, v, t = self.port.q(), self.port.v(), d.time
        tau = self.ctl.compute(q, v, ft.read())
        e = self._tip_pos - task.x_d
        err = math.sqrt(e.dot(e))  # ‖x_tip − x_d‖ (m), as np.linalg.norm rounds it
        self.reflexes.resume_when_clear(t, v, err)
        tau = self.reflexes.apply(t, q, v, tau, err)
        self.port.apply(tau)
        r = behaviour.radius_estimate
        self.last = dict(tip_pos=self._tip_pos, tip_target=task.x_d,
                         door_angle_est=behaviour.angle_estimate,
                         ft_ideal=ft.ideal(), ft_up=self._ft_up,
                         grasp_pos=self._grasp_pos, grasped=behaviour.is_grasped,
                         f_sensed=task.wrench, phase=PHASES.index(behaviour.phase),
                         radius_est=r if math.isfinite(r) else 0.0, saturated=self.ctl.saturated)
        self.rec.record(**self.last)
        plant.step()

    def record(self) -> dict:
        return self.rec.sample(self.last)

    def log(self) -> dict:
        """The log with the channels derived from it (:func:`_derive`)."""
        _derive(self.rec, self.plant, self.port, self.sc, self.arm_idx, self.hinge, self.lever)
        return self.rec.log()

    def metrics(self) -> dict:
        log, behaviour = self.log(), self.behaviour
        t = log["time"]
        ang = np.degrees(log["door_angle"])
        reached = np.flatnonzero(ang >= 80.0)
        t_open = float(t[reached[0]]) if reached.size else float("nan")
        t_unlatch = next((tt for tt, p in behaviour.events if p == "unlatch"), float("nan"))
        latch_free = np.flatnonzero(log["door_angle"] > 0.02)
        return {
            "door_angle_deg": float(ang[-1]),
            "door_angle_max_deg": float(ang.max()),
            "door_opened": bool(ang[-1] >= 80.0),
            "time_to_80deg_s": t_open,
            "unlatch_start_s": float(t_unlatch),
            "latch_released_s": float(t[latch_free[0]]) if latch_free.size else float("nan"),
            "interaction_force_peak_n": float(log["f_int"].max()),
            "interaction_torque_peak_nm": float(log["t_int"].max()),
            "door_radius_true_m": self.door.grasp_radius,
            "door_radius_est_m": float(behaviour.radius_estimate),
            "door_angle_est_final_deg": float(math.degrees(behaviour.angle_estimate)),
            "grasp_slip_max_m": float(log["handle_dist"][log["phase"] >= PHASES.index("unlatch")]
                                      .max()) if (log["phase"] >= 3).any() else float("nan"),
            "base_travel_m": float(np.sum(np.linalg.norm(np.diff(log["base_xy"], axis=0),
                                                         axis=1))),
            "base_yaw_change_deg": float(np.degrees(log["base_yaw"][-1] - log["base_yaw"][0])),
            "pull_blocked_s": float(behaviour.pull_blocked),
            "max_torque_ratio": float(np.max(np.abs(log["tau"]) / self.model.limits.tau)),
            "saturated_steps": int(log["saturated"].sum()),
            "phase_final": behaviour.phase,
            **self.reflexes.metrics(),
        }


def session(cfg: RunConfig) -> DoorSession:
    return DoorSession(cfg.seed, cfg.duration)


def run(cfg: RunConfig) -> dict:
    s = session(cfg)
    loop = servo_loop(s, s.steps, progress=cfg.progress, label=NAME)
    metrics = s.metrics()
    door, model, behaviour, believed, sc = s.door, s.model, s.behaviour, s.believed, s.sc
    plots = [
        {"file": "door_angle.png", "title": "Door angle (plant) and the robot's estimate",
         "ylabel": "deg", "series": [
             {"key": "door_angle", "label": "door (hinge)", "scale": 180 / math.pi},
             {"key": "door_angle_est", "label": "robot's estimate (hand heading)",
              "scale": 180 / math.pi, "style": "--"},
             {"key": "lever_angle", "label": "lever", "scale": 180 / math.pi, "style": ":"}],
         "hline": {"y": 80.0, "label": "80°"}},
        {"file": "interaction.png", "title": "Interaction wrench at the wrist (plant)",
         "ylabel": "N, N·m", "series": [{"key": "f_int", "label": "|force| (N)"},
                                        {"key": "t_int", "label": "|torque| (N·m)"}]},
        {"file": "sensed_wrench.png", "title": "Sensed wrench in the task frame (controller)",
         "ylabel": "N, N·m", "series": [
             {"key": "f_sensed", "column": i, "label": lab}
             for i, lab in enumerate(["f_tangent", "f_radial", "f_z", "τ_tangent", "τ_y",
                                      "τ_z"])]},
        {"type": "xy", "file": "paths.png", "title": "Hand and base paths (top view)",
         "paths": [{"key": "tip_pos", "label": "hand"}, {"key": "base_xy", "label": "base"}],
         "circles": [{"center": [door.hinge_x, door.wall_y], "radius": door.grasp_radius,
                      "label": "handle circle (unknown to the robot)"}],
         "points": [{"xy": [door.hinge_x, door.wall_y], "label": "hinge"}]},
        {"file": "phase.png", "title": "Behaviour phase (0 tare … 5 hold)", "ylabel": "index",
         "series": [{"key": "phase", "label": "phase"}]},
        {"file": "radius.png", "title": "Robot's running estimate of the door radius",
         "ylabel": "m", "series": [{"key": "radius_est", "label": "estimate (0: not yet)"}],
         "hline": {"y": door.grasp_radius, "label": "true"}},
        {"file": "torques.png", "title": "Joint torques / forces", "ylabel": "N·m, N",
         "series": [{"key": "tau", "column": i, "label": n}
                    for i, n in enumerate(model.dof_names)]},
    ]
    finish_run(cfg, plant=s.plant, recorder=s.rec, metrics=metrics, name=NAME,
               description=DESCRIPTION,
               params={"door_width_m": door.width, "door_mass_kg": door.mass,
                       "closer_nm_per_rad": door.stiffness, "hinge_damping": door.damping,
                       "unlatch_angle_rad": behaviour.unlatch_angle, "target_deg": TARGET_DEG,
                       "speed_mps": behaviour.speed,
                       **{k: DOOR[k] for k in ("kp_pos", "kp_rot", "k_f", "k_i", "k_vf", "k_base",
                                               "k_arm")},
                       "grasp_point_error_m": float(np.linalg.norm(
                           believed - sc.info["grasp_point"])),
                       "events": behaviour.events},
               plots=plots, loops={"": loop})
    return metrics
