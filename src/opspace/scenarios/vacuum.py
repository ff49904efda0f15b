"""``vacuum``: a Stanford platform vacuums a 2 m × 1.5 m floor area, pushing the nozzle with 20 N."""

from __future__ import annotations

from opspace.compliance import scenes
from opspace.compliance.behaviors import SurfacePath
from opspace.compliance.coverage import CoverageGrid, boustrophedon
from opspace.compliance.surface import SurfaceRun
from opspace.recipes import FILTER_HZ, SURFACE
from opspace.scenarios._run import RunConfig, finish_run
from opspace.session import servo_loop

NAME = "vacuum"
DESCRIPTION = (
    "A Stanford platform (holonomic base + PUMA 560) with a vacuum wand (0.70 m, nozzle 0.32 m × "
    "0.10 m, 1.2 kg) on its wrist force/torque sensor covers a 2 m × 1.5 m floor area in "
    "back-and-forth lanes while pressing the nozzle on the floor with 20 N. The effector runs a "
    "unified motion/force task (Khatib 1987): F = Λ Ω F*_motion + Ω̄ F*_force + μ + p, force "
    "control along the floor normal from the filtered, tared wrist sensor (with its offset and "
    "noise) with active damping, motion control of the five other directions. The base is never "
    "commanded: the posture behaviour (macro/mini base/arm coordination) in the null space moves "
    "it under the arm. The path only advances while the nozzle is in contact. Coverage comes from "
    "the logged nozzle footprint wherever the plant's floor contact force exceeds 2 N; forces are "
    "the plant's (MuJoCo contact forces).")
PUSH = 20.0  # N
AREA = (-1.0, -0.75, 2.0, 1.5)  # x0, y0, lx, ly (m)
LANE_SPEED = 0.30  # m/s
RAMP = 0.6  # s
HOVER = 0.012  # m above the floor at the start
DURATION = 57.0  # s: tare 0.15 + approach ~2 + path ~52 + lift 1.3
KEY_METRICS = ("normal_force_rms_err_n", "coverage", "path_rms_m", "contact_losses")
#: ``-o key=value`` options and their valid values (checked before a run)
OPTIONS = {}
SETTLE = 0.3  # s after each touchdown excluded from the force-tracking error (the ramp-in)
ACTIVE_N = 2.0  # N: the nozzle counts as cleaning above this plant contact force


class VacuumSession(SurfaceRun):
    """``vacuum`` one servo period at a time: the surface run on the floor's lanes, whose
    :meth:`metrics` add the floor coverage (:attr:`grid`, from the logged nozzle footprint
    wherever the plant's contact force exceeds ``ACTIVE_N``)."""

    def __init__(self, seed: int = 0, duration: float | None = None):
        sc = scenes.vacuum_scene(area=AREA, hover=HOVER)
        self.half = sc.info["nozzle_half"]
        self.points = boustrophedon(AREA, 2 * self.half[1], 2 * self.half[0])
        path = SurfacePath(self.points, speed=LANE_SPEED, t_acc=RAMP)
        super().__init__(sc, path, PUSH, duration or DURATION, seed=seed, settle=SETTLE)
        self.grid: CoverageGrid | None = None

    def metrics(self) -> dict:
        metrics = super().metrics()
        log = self.log()
        half_d, half_w = self.half
        self.grid = grid = CoverageGrid(AREA, cell=0.01)
        grid.mark_path(log["tip_pos"][:, :2], log["tip_yaw"], half_d, half_w,
                       active=log["fn_plant"] > ACTIVE_N, stride=5)
        metrics["coverage"] = grid.coverage
        metrics["coverage_time_s"] = metrics["work_time_s"]
        return metrics


def session(cfg: RunConfig) -> VacuumSession:
    return VacuumSession(cfg.seed, cfg.duration)


def run(cfg: RunConfig) -> dict:
    r = session(cfg)
    loop = servo_loop(r, r.steps, progress=cfg.progress, label=NAME)
    metrics = r.metrics()
    log = r.log()
    out = cfg.out
    out.mkdir(parents=True, exist_ok=True)
    r.grid.save_png(out / "coverage_map.png", paths=[(log["tip_pos"][:, :2], "nozzle"),
                                                     (log["base_xy"], "base")])
    sc, path, points = r.sc, r.path, r.points
    model = sc.model
    plots = [
        {"file": "normal_force.png", "title": "Nozzle normal force (plant) vs desired",
         "ylabel": "N", "series": [{"key": "fn_plant", "label": "plant contact force"},
                                   {"key": "fn_sensed", "label": "wrist sensor estimate",
                                    "style": ":"},
                                   {"key": "fn_desired", "label": "desired", "style": "--"}],
         "hline": {"y": PUSH, "label": f"{PUSH:.0f} N"}},
        {"type": "xy", "file": "paths.png", "title": "Nozzle and base paths (top view)",
         "paths": [{"key": "tip_target", "label": "nozzle target", "style": "--"},
                   {"key": "tip_pos", "label": "nozzle"}, {"key": "base_xy", "label": "base"}]},
        {"file": "path_error.png", "title": "Nozzle path error (in the floor plane)",
         "ylabel": "mm", "series": [{"key": "path_err", "label": "|xy − xy_d|", "scale": 1e3}]},
        {"file": "contact_state.png", "title": "Force task state and behaviour phase",
         "ylabel": "index", "series": [
             {"key": "state", "label": "task: tare/approach/contact/hold/free"},
             {"key": "phase", "label": "behaviour: approach/work/lift/done", "style": "--"}]},
        {"file": "arm_posture.png", "title": "Arm deviation from its working posture",
         "ylabel": "rad", "series": [{"key": "arm_dev", "label": "‖q_arm − q_nom‖"}]},
        {"file": "torques.png", "title": "Joint torques / forces", "ylabel": "N·m, N",
         "series": [{"key": "tau", "column": i, "label": n}
                    for i, n in enumerate(model.dof_names)]},
    ]
    finish_run(cfg, plant=r.plant, recorder=r.rec, metrics=metrics, name=NAME,
               description=DESCRIPTION,
               params={"push_n": PUSH, "area_m": list(AREA), "lane_speed_mps": LANE_SPEED,
                       "lanes": int(len(points) // 2), "path_length_m": path.length,
                       "tool": sc.tool.notes, "contact": sc.info["contact"], "mu": sc.info["mu"],
                       **SURFACE, "force_filter_hz": FILTER_HZ, "settle_excluded_s": SETTLE,
                       "coverage_cell_m": 0.01, "coverage_active_n": ACTIVE_N},
               plots=plots, loops={"": loop})
    return metrics
