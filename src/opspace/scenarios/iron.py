"""``iron``: strokes with a 30 N normal force over a 0.5 m × 0.3 m area of an ironing board,
on the Stanford platform (base free) and on the fixed-base PUMA (base locked)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from opspace._validate import OneOf
from opspace.compliance import scenes
from opspace.compliance.behaviors import SurfacePath
from opspace.compliance.surface import SurfaceRun
from opspace.errors import ConfigError
from opspace.recipes import FILTER_HZ, SURFACE
from opspace.scenarios._run import RunConfig, finish_run
from opspace.session import servo_loop

NAME = "iron"
DESCRIPTION = (
    "A PUMA 560 irons a cloth on an ironing board: six 0.5 m strokes (forward and back on three "
    "lanes 0.15 m apart, a 0.5 m × 0.3 m area of the soleplate centre) pressing with 30 N. The "
    "soleplate lands on the cloth (soft contact; option -o surface=board: on the bare, stiff "
    "board). Unified "
    "motion/force control at the soleplate (Khatib 1987: F = Λ Ω F*_motion + Ω̄ F*_force + μ + "
    "p), force along the board normal from the filtered, tared wrist sensor with active damping. "
    "The same task runs twice: on the Stanford platform with its base free (9 DOF; the base is "
    "moved only by the posture behaviour in the null space: macro/mini) and with the base locked "
    "(the fixed-base PUMA at the platform's arm mount, 6 DOF) — the paper's comparison with "
    "fixed-base PUMA manipulators. Forces are the plant's (MuJoCo contact forces).")
PUSH = 30.0  # N
STROKE_SPEED = 0.15  # m/s
RAMP = 0.5  # s
DURATION = 32.0  # s (each configuration)
KEY_METRICS = ("normal_force_rms_err_n", "path_rms_m", "path_done", "contact_losses")
#: ``-o key=value`` options and their valid values (checked before a run)
OPTIONS = {"surface": OneOf("cloth", "board")}
SETTLE = 0.3  # s after each touchdown excluded from the force-tracking error
KEYS = ("normal_force_rms_err_n", "normal_force_peak_n", "normal_force_peak_working_n",
        "path_rms_m")


def stroke_points(center, area=scenes.IRON_AREA) -> np.ndarray:
    """Way points of the strokes: three lanes across the board (x), each forward and back (y)."""
    cx, cy = (float(v) for v in center)
    ax, ay = area
    pts = []
    for x in (cx - ax / 2, cx, cx + ax / 2):
        pts += [(x, cy - ay / 2), (x, cy + ay / 2), (x, cy - ay / 2)]
    return np.array(pts)


def _surface(cfg: RunConfig) -> str:
    surface = str(cfg.options.get("surface", "cloth"))
    if surface not in ("cloth", "board"):
        raise ConfigError(f"iron: option surface must be 'cloth' or 'board', got {surface!r}")
    return surface


class IronSession(SurfaceRun):
    """One configuration of ``iron`` one servo period at a time: the soleplate's strokes on the
    Stanford platform (``base="free"``) or on the fixed-base PUMA (``base="locked"``; its channels
    then prefixed ``locked_``). Its metrics add ``stroke_path_rms_m`` / ``stroke_path_max_m``."""

    def __init__(self, base: str = "free", seed: int = 0, duration: float | None = None,
                 surface: str = "cloth"):
        sc = scenes.ironing_scene(base=base, cloth=surface == "cloth")
        path = SurfacePath(stroke_points(sc.info["area_center"]), speed=STROKE_SPEED, t_acc=RAMP)
        super().__init__(sc, path, PUSH, duration or DURATION, seed=seed, settle=SETTLE,
                         channel_prefix="locked_" if base == "locked" else "")
        self.base = base

    def metrics(self) -> dict:
        m = super().metrics()
        m["stroke_path_rms_m"] = m["path_rms_m"]
        m["stroke_path_max_m"] = m["path_max_m"]
        return m


def session(cfg: RunConfig, base: str = "free") -> IronSession:
    """One configuration (``base`` free or locked) of the comparison ``run`` makes."""
    return IronSession(base, cfg.seed, cfg.duration, _surface(cfg))


def run(cfg: RunConfig) -> dict:
    # the locked (fixed-base PUMA) run first; its own scene.xml + log.npz go to locked/
    locked = session(cfg, "locked")
    loop_l = servo_loop(locked, locked.steps, progress=cfg.progress, label=f"{NAME} (locked)")
    log_l, m_l = locked.log(), locked.metrics()
    out = Path(cfg.out)
    (out / "locked").mkdir(parents=True, exist_ok=True)
    locked.plant.save_xml(out / "locked" / "scene.xml")  # replayable on its own
    locked.rec.save(out / "locked")
    free = session(cfg, "free")
    loop_f = servo_loop(free, free.steps, progress=cfg.progress, label=f"{NAME} (free)")
    log_f, m_f = free.log(), free.metrics()
    for k, v in log_l.items():  # the locked run's channels, aligned in time, for the plots
        if k.startswith("locked_"):
            free.rec.arrays[k] = v
    metrics = dict(m_f)
    for k, v in m_l.items():
        metrics[f"{k}_locked"] = v
    for k in KEYS:
        a, b = m_f.get(k), m_l.get(k)
        if a is not None and b is not None and b > 0:
            metrics[f"{k}_ratio_platform_to_locked"] = a / b
    plots = [
        {"file": "normal_force.png", "title": "Soleplate normal force (plant): platform vs locked",
         "ylabel": "N", "series": [
             {"key": "fn_plant", "label": "platform (base free)"},
             {"key": "locked_fn_plant", "label": "fixed-base PUMA (base locked)", "style": "-."},
             {"key": "fn_desired", "label": "desired", "style": "--"}],
         "hline": {"y": PUSH, "label": f"{PUSH:.0f} N"}},
        {"file": "normal_force_error.png", "title": "Normal-force error in contact (plant − desired)",
         "ylabel": "N", "ylim": [-3, 3], "series": [
             {"key": "fn_err", "label": "platform"},
             {"key": "locked_fn_err", "label": "locked base", "style": "-."}]},
        {"file": "stroke_error.png", "title": "Stroke path error (soleplate centre, board plane)",
         "ylabel": "mm", "series": [
             {"key": "path_err", "label": "platform", "scale": 1e3},
             {"key": "locked_path_err", "label": "locked base", "scale": 1e3, "style": "-."}]},
        {"type": "xy", "file": "strokes.png", "title": "Soleplate strokes and base (top view)",
         "paths": [{"key": "tip_target", "label": "stroke target", "style": "--"},
                   {"key": "tip_pos", "label": "platform"},
                   {"key": "locked_tip_pos", "label": "locked base", "style": ":"},
                   {"key": "base_xy", "label": "platform base"}]},
        {"file": "contact_state.png", "title": "Force task state (0 tare, 1 approach, 2 contact, "
         "3 hold, 4 free)", "ylabel": "index", "series": [
             {"key": "state", "label": "platform"},
             {"key": "locked_state", "label": "locked base", "style": "--"}]},
        {"file": "torques.png", "title": "Platform joint torques / forces", "ylabel": "N·m, N",
         "series": [{"key": "tau", "column": i, "label": n}
                    for i, n in enumerate(free.sc.model.dof_names)]},
    ]
    for cp, lg in (("", log_f), ("locked_", log_l)):
        err = np.where(lg[cp + "state"] == 2, lg[cp + "fn_plant"] - lg[cp + "fn_desired"], np.nan)
        free.rec.arrays[cp + "fn_err"] = np.nan_to_num(err, nan=0.0)
    finish_run(cfg, plant=free.plant, recorder=free.rec, metrics=metrics, name=NAME,
               description=DESCRIPTION,
               params={"push_n": PUSH, "stroke_area_m": list(scenes.IRON_AREA),
                       "stroke_speed_mps": STROKE_SPEED, "strokes": 6,
                       "tool": free.sc.tool.notes, "mu": free.sc.info["mu"],
                       "board_top_m": scenes.BOARD_TOP,
                       "surface": free.sc.info["surface"] + (" (soft)" if free.sc.info["surface"]
                                                             == "cloth" else " (stiff)"),
                       **SURFACE, "force_filter_hz": FILTER_HZ, "settle_excluded_s": SETTLE,
                       "locked_run": "locked/ (scene.xml + log.npz)"},
               plots=plots, loops={"": loop_f, "locked": loop_l})
    return metrics
