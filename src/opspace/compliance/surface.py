"""One robot doing surface work (vacuuming, ironing) in closed loop with the plant.

:func:`surface_controller` builds the whole-body controller: a :class:`~opspace.tasks.force.ForceTask`
at the tool tip (force along the world vertical, motion in the five other directions) and, on the
platform, the macro/mini posture (base/arm coordination + joint limits) in its null space.
:class:`SurfaceRun` wires plant, sensor model, friction, controller and behaviour, records every
step, and computes the force/path metrics from the plant's contact forces.
"""

from __future__ import annotations

import math

import numpy as np

from opspace.compliance.behaviors import SurfacePath, SurfaceWork
from opspace.compliance.contact import SurfaceFriction
from opspace.compliance.scenes import Scene
from opspace.compliance.sensing import FTSensorModel
from opspace.recipes import ARM, surface_controller
from opspace.safety import Reflexes, model_limits
from opspace.sim import Plant, Recorder
from opspace.tasks.force import STATES


class SurfaceRun:
    """Scene + plant + controller + behaviour for one surface-work run of ``duration`` s, one
    servo period at a time (a :class:`~opspace.session.Session`).

    :meth:`step` records, every step, what only the loop knows (:attr:`CHANNELS`); the channels
    that follow exactly from the logged MuJoCo state (:attr:`DERIVED`: torques = ``ctrl`` × gear,
    base pose and arm posture from ``qpos``) are filled in by :meth:`log` after the run, in whole
    arrays, instead of once per servo cycle.  :meth:`metrics` are the force/path metrics
    (:func:`surface_metrics`, the first ``settle`` s after each touchdown excluded)."""

    CHANNELS = [("tip_pos", (3,)), ("tip_target", (3,)), ("tip_yaw", ()), ("fn_plant", ()),
                ("fn_sensed", ()), ("fn_desired", ()), ("state", ()), ("phase", ()),
                ("path_err", ()), ("friction", (3,)), ("saturated", ())]
    DERIVED = ("tau", "base_xy", "base_yaw", "arm_dev")
    PHASES = ("approach", "work", "lift", "done")

    def __init__(self, sc: Scene, path: SurfacePath, push: float, duration: float, *, seed: int = 0,
                 settle: float = 0.3, gains=None, channel_prefix: str = "", **controller_kw):
        self.sc = sc
        self.plant = Plant(sc.path)
        self.dt = self.plant.dt
        self.steps, self.settle = int(round(duration / self.dt)), float(settle)
        model = sc.model
        self.port = self.plant.port(model, sc.prefix)
        self.plant.reset("home")
        self.ctl, self.task = surface_controller(sc, push, self.plant.dt, gains=gains,
                                                 **controller_kw)
        self.push = float(push)
        self.reflexes = Reflexes(model, model_limits(model), self.dt)  # opspace.safety
        self.ft = FTSensorModel(self.port, seed=seed)
        self.friction = SurfaceFriction(self.plant.model, sc.prefix + sc.tool.name,
                                        [sc.info["tool_geom"]], sc.info["surfaces"],
                                        mu=sc.info["mu"])
        x0, R0 = model.frame_pose(self.port.q(), sc.tool.tip_site)
        self.path = path
        self.behaviour = SurfaceWork(self.task, path, R0, n_hover=x0[2], dt=self.plant.dt)
        self.rec = Recorder(self.plant, self.steps)
        self.cp = channel_prefix
        for name, shape in self.CHANNELS:
            self.rec.channel(self.cp + name, shape)
        self._keys = {name: self.cp + name for name, _ in self.CHANNELS}
        self.has_base = "base_x" in model.dof_names
        self.arm_idx = np.array([model.dof_index(j) for j in ARM])
        self.site = self.plant.model.site(sc.prefix + sc.tool.tip_site).id
        d = self.plant.data  # the tool tip's rows (views: MuJoCo keeps these arrays in place)
        self._tip_xpos, self._tip_xmat = d.site_xpos[self.site], d.site_xmat[self.site]
        self.last: dict = {}

    def step(self) -> None:
        b, task, port, d, k = self.behaviour, self.task, self.port, self.plant.data, self._keys
        b.update()
        q, v, t = port.q(), port.v(), d.time
        tau = self.ctl.compute(q, v, self.ft.read())
        x0, x1 = task.x[:2].tolist()
        t0, t1 = b.target[:2].tolist()
        err = math.hypot(x0 - t0, x1 - t1)  # in-plane tracking error (m)
        self.reflexes.resume_when_clear(t, v, err)
        tau = self.reflexes.apply(t, q, v, tau, err)
        port.apply(tau)
        self.friction.apply(d)
        xm = self._tip_xmat  # row-major 3 × 3: yaw of the tool's x axis
        tip_yaw = math.atan2(xm[3], xm[0])
        path_err = err if b.phase == "work" else 0.0
        a = task.normal_axis
        fn_d = task.approach_dir * float(task.cycle_force[a]) if task.in_contact else 0.0
        self.last = {
            k["tip_pos"]: self._tip_xpos, k["tip_target"]: b.target,
            k["tip_yaw"]: tip_yaw, k["fn_plant"]: self.friction.last_normal,
            k["fn_sensed"]: task.approach_dir * float(task.wrench[a]), k["fn_desired"]: fn_d,
            k["state"]: task.state_index, k["phase"]: self.PHASES.index(b.phase),
            k["path_err"]: path_err, k["friction"]: self.friction.last_force,
            k["saturated"]: self.ctl.saturated}
        self.rec.record(**self.last)
        self.plant.step()

    def record(self) -> dict:
        return self.rec.sample(self.last)

    def log(self) -> dict[str, np.ndarray]:
        """The recorded log with the :attr:`DERIVED` channels added (also to ``rec.arrays``, so
        that they are saved): ``tau`` (N·m, N) = ``ctrl`` × gear of the robot's motors,
        ``base_xy`` (m), ``base_yaw`` (rad), ``arm_dev`` = ‖q_arm − q_arm,nominal‖ (rad)."""
        arrays, port, cp, n = self.rec.arrays, self.port, self.cp, self.rec.n
        ctrl = arrays["ctrl"]
        qpos = arrays["qpos"]
        gear = self.plant.model.actuator_gear[port.act, 0]
        arrays[cp + "tau"] = ctrl[:, port.act] * gear
        if self.has_base:
            arrays[cp + "base_xy"] = qpos[:, port.qadr[:2]]
            arrays[cp + "base_yaw"] = qpos[:, port.qadr[2]]
        else:
            arrays[cp + "base_xy"] = np.zeros((len(qpos), 2))
            arrays[cp + "base_yaw"] = np.zeros(len(qpos))
        q_arm = qpos[:, port.qadr[self.arm_idx]]
        arrays[cp + "arm_dev"] = np.linalg.norm(q_arm - self.sc.q_arm_nominal, axis=1)
        return {key: v[:n] for key, v in arrays.items()}

    def metrics(self) -> dict:
        """Force and path metrics from the plant (see :func:`surface_metrics`)."""
        return {**surface_metrics(self.log(), self, self.settle, self.cp),
                **self.reflexes.metrics()}


def force_window(state: np.ndarray, phase: np.ndarray, dt: float, settle: float) -> np.ndarray:
    """Samples in contact during the work phase, ``settle`` s or more after each touchdown."""
    inc = (state == STATES.index("contact")) & (phase == SurfaceRun.PHASES.index("work"))
    ok = np.zeros_like(inc)
    n = int(round(settle / dt))
    run_len = 0
    for k, c in enumerate(inc):
        run_len = run_len + 1 if c else 0
        ok[k] = run_len > n
    return ok


def surface_metrics(log: dict, run: SurfaceRun, settle: float, cp: str = "") -> dict:
    """Normal-force tracking (plant contact forces, N) and path tracking (m) of a surface run.

    ``normal_force_rms_err_n``: RMS of (plant normal force − desired) over the work phase while in
    contact, excluding ``settle`` s after each touchdown (the desired force's ramp-in);
    ``normal_force_peak_n``: the largest plant normal force of the whole run (touchdown
    included); ``normal_force_peak_working_n`` over the window above; path errors: in-plane
    distance of the tool tip from its target over the same window.
    """
    dt = run.plant.dt
    fn = log[cp + "fn_plant"]
    win = force_window(log[cp + "state"], log[cp + "phase"], dt, settle)
    err = fn[win] - run.push
    work = log[cp + "phase"] == SurfaceRun.PHASES.index("work")
    t = log["time"]
    t_first = float(t[np.argmax(work)]) if work.any() else float("nan")
    t_end = float(t[len(work) - 1 - np.argmax(work[::-1])]) if work.any() else float("nan")
    pe = log[cp + "path_err"][win]
    first_win = int(np.argmax(win)) if win.any() else len(fn)
    b, task = run.behaviour, run.task
    return {
        "normal_force_rms_err_n": float(np.sqrt(np.mean(err ** 2))) if err.size else float("nan"),
        "normal_force_mean_n": float(fn[win].mean()) if err.size else float("nan"),
        "normal_force_peak_n": float(fn.max()),
        "normal_force_peak_working_n": float(fn[win].max()) if err.size else float("nan"),
        "normal_force_min_working_n": float(fn[win].min()) if err.size else float("nan"),
        "touchdown_force_peak_n": float(fn[:max(first_win, 1)].max()),
        "path_rms_m": float(np.sqrt(np.mean(pe ** 2))) if pe.size else float("nan"),
        "path_max_m": float(pe.max()) if pe.size else float("nan"),
        "work_time_s": t_end - t_first,
        "path_done": bool(b.phase in ("lift", "done")),
        "path_progress": float(b.clock / run.path.duration),
        "contact_losses": int(task.n_lost),
        "base_travel_m": float(np.sum(np.linalg.norm(np.diff(log[cp + "base_xy"], axis=0),
                                                     axis=1))),
        "arm_posture_dev_max_rad": float(log[cp + "arm_dev"].max()),
        "max_torque_ratio": float(np.max(np.abs(log[cp + "tau"]) / run.sc.model.limits.tau)),
        "saturated_steps": int(log[cp + "saturated"].sum()),
    }
