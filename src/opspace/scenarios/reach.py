"""``reach``: the effector leaves the arm's workspace; the base follows through the posture.

``-o robot=NAME`` runs the same controller on a fixed-base URDF arm of ``example-robot-data``
(:func:`opspace.robots.catalog.simulated`): a shorter line ``ARM_MOVE`` inside its workspace.
"""

from __future__ import annotations

import math

import numpy as np

from opspace import robots
from opspace._validate import OneOf
from opspace.recipes import ARM, Q_ARM, REACH, reach_controller
from opspace.robots import catalog
from opspace.safety import Reflexes, arm_limits, platform_limits
from opspace.scenarios._run import RunConfig, finish_run
from opspace.session import servo_loop
from opspace.sim import Plant, Recorder
from opspace.trajectory import min_jerk

NAME = "reach"
DESCRIPTION = (
    "A Stanford platform (holonomic base + PUMA 560, 9 DOF) tracks an effector trajectory that "
    "leaves the arm's workspace: a 6 s minimum-jerk line of 2.15 m, orientation held. The effector "
    "task is controlled in operational space (F = Λ F* + μ + p); the only instruction to the base "
    "is the posture behaviour that holds the arm near a nominal posture in the dynamically "
    "consistent null space (macro/mini coordination), so the base carries the effector beyond "
    "the arm's reach while the effector task stays decoupled.")
DURATION = 10.0
KEY_METRICS = ("ee_max_err_m", "ee_rms_err_m", "base_travel_m", "max_torque_ratio")
#: ``-o key=value`` options and their valid values (checked before a run)
OPTIONS = {"robot": OneOf("platform", *catalog.simulated())}
MOVE = np.array([2.0, 0.8, 0.0])  # effector displacement (m)
ARM_MOVE = np.array([0.1, 0.2, -0.1])  # a fixed-base arm's effector displacement (m)
MOVE_TIME = 6.0  # s
#: what each servo period logs: torques (N·m, N), the effector target (m), the position and
#: orientation errors x − x_d (m) and log(R R_dᵀ) (rad), ‖x − x_d‖ (m), the saturation flag
CHANNELS = [("tau", "nv"), ("ee_target", (3,)), ("ee_pos_error", (3,)), ("ee_rot_error", (3,)),
            ("ee_err", ()), ("saturated", ())]
#: what is derived from them and the logged qpos, once, for the whole log (:meth:`ReachSession.
#: derived`): effector position (m), base x, y (m), ‖log(R R_dᵀ)‖ (rad), ‖q_arm − q_nom‖ (rad)
DERIVED = ("ee_pos", "base_xy", "ee_rot_err", "arm_dev")


class ReachSession:
    """``reach`` one servo period at a time (a :class:`~opspace.session.Session`).

    The effector target at the plant's time ``t`` is ``target(t)`` → position, velocity,
    acceleration (m, m/s, m/s²); by default :meth:`line`: the minimum-jerk line ``MOVE`` in
    ``MOVE_TIME`` from the effector's start (the live viewer passes a dragged goal's filter).
    ``record=False`` keeps no log (only :meth:`record`'s latest sample): a session without end.
    ``seed`` is unused (the scenario has no randomness).
    """

    def __init__(self, seed: int = 0, duration: float | None = None, *, record: bool = True,
                 target=None, robot: str = "platform"):
        if robot == "platform":
            self.model = model = robots.stanford_platform()
            self.plant = plant = Plant(robots.platform_room(poses=[(-1.5, -0.6, 0.0)]))
            self.port = plant.port(model, "platform1/")
            plant.reset("home")
            self.ctl, self.task = reach_controller(model)
            self.arm_idx = np.array([model.dof_index(j) for j in ARM])
            self.q_arm, self.move = Q_ARM, MOVE
        else:  # a fixed-base URDF arm, started at rest in its home posture
            e = catalog.entry(robot)
            self.model = model = catalog.load(e.name)
            self.plant = plant = catalog.plant(e.name)
            self.port = plant.port(model)
            self.ctl, self.task = reach_controller(model, effector=e.effector, q_nominal=e.home)
            self.arm_idx, self.q_arm, self.move = np.arange(model.nv), np.array(e.home), ARM_MOVE
        self.mobile = robot == "platform"
        self.dt = plant.dt
        limits = platform_limits(model) if self.mobile else arm_limits(model)
        self.reflexes = Reflexes(model, limits, plant.dt)
        self.x0, self.R0 = model.frame_pose(self.port.q().copy(), self.task.position.frame)
        self.steps = int(round((duration or DURATION) / plant.dt))
        self.rec = Recorder(plant, self.steps) if record else None
        if self.rec is not None:
            for name, shape in CHANNELS:
                self.rec.channel(name, (model.nv,) if shape == "nv" else shape)
        self.target = target
        if target is None:  # the line sampled once on the servo grid, then held at its end:
            t = np.arange(int(round(MOVE_TIME / plant.dt)) + 1) * plant.dt  # the position
            self._line = list(zip(*self.line(t), strict=True))  # targets (x_d, ẋ_d, ẍ_d) of
            self._k = -1  # each period; the line sample last assigned
            self.task.orientation.set_target(self.R0)  # the orientation held (ω_d = ω̇_d = 0)
        self.last: dict = {}
        self._q = None  # the configuration of the last period

    def line(self, t: float):
        """The scenario's effector targets at time ``t`` (s): position, velocity, acceleration
        (m, m/s, m/s²) on the minimum-jerk line ``MOVE`` (an arm's ``ARM_MOVE``) in
        ``MOVE_TIME``."""
        return min_jerk(self.x0, self.x0 + self.move, MOVE_TIME, t)

    def step(self) -> None:
        plant, task, port = self.plant, self.task, self.port
        if self.target is None:  # the scenario's line, checked once: assigned as it is
            k = min(int(round(plant.time / plant.dt)), len(self._line) - 1)
            if k != self._k:  # (held at its end after MOVE_TIME: nothing new to assign)
                task.position.assign_target(*self._line[k])
                self._k = k
            x_d = self._line[k][0]
        else:
            x_d, xd_d, xdd_d = self.target(plant.time)
            task.set_target(x_d, self.R0, xd_d, None, xdd_d)
        q, v = port.q(), port.v()
        tau_ctl = self.ctl.compute(q, v)
        e = task.position.error
        err = math.sqrt(e.dot(e))  # ‖x − x_d‖ (m), as np.linalg.norm rounds it
        tau = self.reflexes.apply(plant.time, q, v, tau_ctl, err)
        port.apply(tau)
        self._q = q
        self.last = dict(tau=tau, ee_target=x_d, ee_pos_error=task.position.error,
                         ee_rot_error=task.orientation.error, ee_err=err,
                         saturated=self.ctl.saturated)
        if self.rec is not None:
            self.rec.record(**self.last)
        plant.step()

    def derived(self, log: dict, q: np.ndarray) -> dict:
        """The :data:`DERIVED` channels of logged samples ``log`` (name → (n, …) rows) at the
        configurations ``q`` (n, nq)."""
        arm_dev = q[:, self.arm_idx] - self.q_arm
        return {"ee_pos": log["ee_pos_error"] + log["ee_target"],
                "base_xy": q[:, :2] if self.mobile else np.zeros((len(q), 2)),
                "ee_rot_err": np.sqrt(np.einsum("ij,ij->i", log["ee_rot_error"],
                                                log["ee_rot_error"])),
                "arm_dev": np.sqrt(np.einsum("ij,ij->i", arm_dev, arm_dev))}

    def record(self) -> dict:
        if not self.last:
            return {}
        if self.rec is None:
            raw = {k: np.asarray(v)[None] for k, v in self.last.items()}
            q = self._q[None]
        else:
            i = self.rec.n - 1
            raw = {k: self.rec.arrays[k][i:i + 1] for k in self.last}
            q = self.rec.arrays["qpos"][i:i + 1, self.port.qadr]
        return {k: v[0] for k, v in {**raw, **self.derived(raw, q)}.items()}

    def _log(self) -> dict:
        """The log with its :data:`DERIVED` channels (written into the recorder's arrays, which
        ``log.npz`` saves)."""
        log = self.rec.log()
        self.rec.arrays.update(self.derived(log, log["qpos"][:, self.port.qadr]))
        return self.rec.log()

    def metrics(self) -> dict:
        log = self._log()
        base_xy = log["base_xy"]
        return {
            "ee_rms_err_m": float(np.sqrt(np.mean(log["ee_err"] ** 2))),
            "ee_max_err_m": float(log["ee_err"].max()),
            "ee_final_err_m": float(log["ee_err"][-1]),
            "ee_rot_rms_err_rad": float(np.sqrt(np.mean(log["ee_rot_err"] ** 2))),
            "max_torque_ratio": float(np.max(np.abs(log["tau"]) / self.model.limits.tau)),
            "saturated_steps": int(log["saturated"].sum()),
            "base_travel_m": float(np.sum(np.linalg.norm(np.diff(base_xy, axis=0), axis=1))),
            "effector_travel_m": float(np.linalg.norm(self.move)),
            "arm_posture_dev_final_rad": float(log["arm_dev"][-1]),
            **self.reflexes.metrics(),
        }


def session(cfg: RunConfig) -> ReachSession:
    return ReachSession(cfg.seed, cfg.duration, robot=cfg.options.get("robot", "platform"))


def run(cfg: RunConfig) -> dict:
    s = session(cfg)
    loop = servo_loop(s, s.steps, progress=cfg.progress, label=NAME)
    metrics = s.metrics()
    model = s.model
    plots = [
        {"file": "ee_error.png", "title": "Effector tracking error", "ylabel": "error (mm, mrad)",
         "series": [{"key": "ee_err", "label": "position (mm)", "scale": 1e3},
                    {"key": "ee_rot_err", "label": "orientation (mrad)", "scale": 1e3}]},
        {"type": "xy", "file": "paths.png", "title": "Effector and base paths (top view)",
         "paths": [{"key": "ee_target", "label": "effector target", "style": "--"},
                   {"key": "ee_pos", "label": "effector"}, {"key": "base_xy", "label": "base"}]},
        {"file": "arm_posture.png", "title": "Arm deviation from its nominal posture",
         "ylabel": "‖q_arm − q_nom‖ (rad)", "series": [{"key": "arm_dev", "label": "arm"}]},
        {"file": "torques.png", "title": "Joint torques / forces", "ylabel": "N·m, N",
         "series": [{"key": "tau", "column": i, "label": n} for i, n in enumerate(model.dof_names)]},
    ]
    finish_run(cfg, plant=s.plant, recorder=s.rec, metrics=metrics, name=NAME,
               description=DESCRIPTION,
               params={"kp": REACH["kp"], "k_base": REACH["k_base"],
                       "k_arm": REACH["k_arm"], "kv_posture": REACH["kv_posture"],
                       "move_m": s.move.tolist(), "move_time_s": MOVE_TIME,
                       "robot": cfg.options.get("robot", "platform")},
               plots=plots, loops={"": loop})
    return metrics
