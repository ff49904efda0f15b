"""Scenario plumbing for cooperative carrying: run several variants, write one run folder.

:func:`run_team_scenario` runs each :class:`~opspace.cooperation.runner.Variant` (in-process
variants in parallel worker processes, Zenoh variants one after the other), then writes the
standard run folder of the *headline* variant (its full log: replay, video) with

- ``metrics.json``: the headline's metrics at the top level, every variant's under
  ``variants`` (and a flat table ``variant_table``), plus cross-variant figures
  (``decentralized_vs_centralized_pos_rms_ratio`` …);
- ``log.npz``: the headline's channels plus ``err__<variant>`` and ``tension__<variant>`` of
  every variant (same length: comparable plots);
- ``meta.json``: parameters, the variants' settings, the grasp welds' data, plot specs.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from dataclasses import dataclass

import numpy as np

from opspace._validate import Num, OneOf
from opspace._validate import options as check_options
from opspace.cooperation.bus import ChannelModel
from opspace.cooperation.mission import Mission
from opspace.cooperation.runner import Guidance, TeamSession, Variant, run_variant
from opspace.cooperation.scene import CarryScene
from opspace.errors import ConfigError
from opspace.scenarios._run import plain

#: The decentralized settings of the paper's question: servo at 1 kHz everywhere, bus at
#: 1000/100/20 Hz with 0/10/50 ms latency.
RATES_HZ = (1000.0, 100.0, 20.0)
LATENCIES_S = (0.0, 0.010, 0.050)


def variant_name(rate: float, latency: float) -> str:
    return f"decentralized_{rate:g}hz_{latency * 1e3:g}ms"


def standard_variants(seed: int, *, bus: str = "inprocess", rates=RATES_HZ,
                      latencies=LATENCIES_S, centralized: bool = True, jitter: float = 0.0,
                      loss: float = 0.0, naive: bool = True) -> list[Variant]:
    """Centralized, decentralized at every rate × latency, and (``naive``) the slowest link
    with the naive synchronisation (followers extrapolate, no playout delay) for comparison."""
    out = [Variant("centralized", "centralized")] if centralized and bus == "inprocess" else []
    for r in rates:
        for lat in latencies:
            out.append(Variant(variant_name(r, lat), channel=ChannelModel(
                r, lat, jitter=jitter, loss=loss, seed=seed), bus=bus))
    if naive:
        r, lat = min(rates), max(latencies)
        out.append(Variant(variant_name(r, lat) + "_extrapolated", channel=ChannelModel(
            r, lat, jitter=jitter, loss=loss, seed=seed), bus=bus, sync="extrapolate"))
    return out


#: the cooperation scenarios' ``-o key=value`` options and their valid values
TEAM_OPTIONS = {"bus": OneOf("inprocess", "zenoh"), "variants": str,
                "rate": Num(0.0, 1e4, lo_open=True), "latency": Num(0.0, 10.0),
                "jitter": Num(0.0, 10.0), "loss": Num(0.0, 1.0, hi_open=True),
                "jobs": Num(1, 256, integer=True), "squeeze": Num(0.0, 1e4),
                "mass": Num(0.0, 1e3, lo_open=True)}


def parse_options(options: dict, seed: int) -> dict:
    """Scenario options (strings from ``-o key=value``): ``bus`` (inprocess | zenoh),
    ``variants`` (all | headline | comma-separated names), ``rate`` (Hz) and ``latency`` (s) for
    a single custom decentralized variant, ``jitter`` (s), ``loss`` (0–1), ``jobs``."""
    given = check_options(options, TEAM_OPTIONS, "team scenario")
    out = {"bus": "inprocess", "variants": "all", "jitter": 0.0, "loss": 0.0,
           "jobs": min(2, os.cpu_count() or 1), "squeeze": 30.0, "mass": 8.0, **given}
    if "rate" in given or "latency" in given:
        out["custom"] = (given.get("rate", 100.0), given.get("latency", 0.010))
    return out


def select_variants(opts: dict, seed: int, headline: str, *, rates=RATES_HZ,
                    latencies=LATENCIES_S) -> tuple[list[Variant], str]:
    """The variants to run for parsed options, and the headline's name."""
    bus = opts["bus"]
    if "custom" in opts:
        r, lat = opts["custom"]
        v = Variant(variant_name(r, lat), channel=ChannelModel(r, lat, jitter=opts["jitter"],
                                                                 loss=opts["loss"], seed=seed),
                    bus=bus)
        return [v], v.name
    allv = standard_variants(seed, bus=bus, rates=rates, latencies=latencies,
                             jitter=opts["jitter"], loss=opts["loss"])
    sel = opts["variants"]
    if sel == "all":
        chosen = allv
    elif sel == "headline":
        chosen = [v for v in allv if v.name == headline]
    else:
        names = [s.strip() for s in sel.split(",") if s.strip()]
        by = {v.name: v for v in allv}
        bad = [n for n in names if n not in by]
        if bad:
            raise ConfigError(f"unknown variants {bad}; known: {sorted(by)}")
        chosen = [by[n] for n in names]
    names = [v.name for v in chosen]
    if headline in names:
        return chosen, headline
    dec = [n for n in names if n.startswith("decentralized")]
    return chosen, (dec[0] if dec else names[0])


def _worker(args):
    scene, mission, variant, duration, guidance = args
    r = run_variant(scene, mission, variant, duration=duration, guidance=guidance)
    return variant.name, r["log"], r["metrics"], r["loop"]


def run_variants(scene, mission, variants, duration, guidance=None, jobs: int = 1,
                 progress: bool = False) -> dict:
    """{name: (log, metrics, loop time)} for every variant; in-process ones on ``jobs`` worker
    processes."""
    import copy

    results = {}
    local = [v for v in variants if v.bus == "inprocess"]
    remote = [v for v in variants if v.bus != "inprocess"]
    tasks = [(scene, copy.deepcopy(mission), v, duration, guidance) for v in local]
    if jobs > 1 and len(tasks) > 1:
        ctx = mp.get_context("spawn")
        with ctx.Pool(min(jobs, len(tasks))) as pool:
            for i, (name, log, m, loop) in enumerate(pool.imap(_worker, tasks)):
                results[name] = (log, m, loop)
                if progress:
                    print(f"  [{i + 1}/{len(variants)}] {name}: object rms "
                          f"{m['object_pos_rms_m'] * 1e3:.3f} mm", flush=True)
    else:
        for i, t in enumerate(tasks):
            name, log, m, loop = _worker(t)
            results[name] = (log, m, loop)
            if progress:
                print(f"  [{i + 1}/{len(variants)}] {name}: object rms "
                      f"{m['object_pos_rms_m'] * 1e3:.3f} mm", flush=True)
    for v in remote:
        name, log, m, loop = _worker((scene, copy.deepcopy(mission), v, duration, guidance))
        results[name] = (log, m, loop)
        if progress:
            print(f"  [zenoh] {name}: object rms {m['object_pos_rms_m'] * 1e3:.3f} mm, bus p99 "
                  f"{m['bus_latency_ms_p99']} ms", flush=True)
    return {v.name: results[v.name] for v in variants}


TABLE_KEYS = ("object_pos_rms_m", "object_pos_max_m", "object_rot_rms_rad",
              "internal_force_rms_err_n", "grasp_force_peak_n", "load_dropped", "messages_sent",
              "messages_dropped", "bus_latency_ms_p50", "bus_latency_ms_p99", "max_torque_ratio",
              "human_effort_ns", "human_force_rms_n", "human_force_peak_n", "wall_time_s")


def run_team_scenario(cfg, *, name: str, description: str, scene, mission, variants,
                      headline: str, duration: float, guidance: Guidance | None = None,
                      params: dict | None = None, plots_extra: list | None = None,
                      jobs: int = 1) -> dict:
    """Run the variants and write the run folder (module docstring); returns the metrics."""
    from opspace.scenarios._run import finish_run
    from opspace.sim import Plant, Recorder

    t0 = time.perf_counter()
    results = run_variants(scene, mission, variants, duration, guidance, jobs=jobs,
                           progress=cfg.progress)
    wall = time.perf_counter() - t0
    log, head, head_loop = results[headline]
    plant = Plant(scene.path)
    steps = len(log["time"])
    rec = Recorder(plant, steps)
    for k, a in log.items():
        if k not in rec.arrays:
            rec.channel(k, a.shape[1:], a.dtype)
        rec.arrays[k][:] = a
    for vname, (vlog, _, _) in results.items():  # (a variant cut short by Ctrl-C: NaN after)
        n = min(steps, len(vlog["time"]))
        rec.channel(f"err__{vname}", ())
        rec.arrays[f"err__{vname}"][:] = np.nan
        rec.arrays[f"err__{vname}"][:n] = vlog["obj_err"][:n]
        tshape = vlog["tension"].shape[1:]
        rec.channel(f"tension__{vname}", tshape)
        rec.arrays[f"tension__{vname}"][:] = np.nan
        rec.arrays[f"tension__{vname}"][:n] = vlog["tension"][:n]
    rec.n = steps
    metrics = dict(head)
    metrics["headline_variant"] = headline
    metrics["variants"] = {k: m for k, (_, m, _) in results.items()}
    metrics["variant_table"] = [{"variant": k, **{c: m.get(c) for c in TABLE_KEYS if c in m}}
                                for k, (_, m, _) in results.items()]
    if "centralized" in results:
        c = results["centralized"][1]
        for k, (_, m, _) in results.items():
            if k != "centralized" and c.get("object_pos_rms_m", 0.0) > 0 and \
                    "object_pos_rms_m" in m:
                m["pos_rms_ratio_to_centralized"] = m["object_pos_rms_m"] / c["object_pos_rms_m"]
        ideal = [k for k in results if k.startswith("decentralized_1000hz_0ms")]
        if ideal and "object_pos_rms_m" in results[ideal[0]][1] and "object_pos_rms_m" in c:
            metrics["decentralized_vs_centralized_pos_rms_ratio"] = \
                results[ideal[0]][1]["object_pos_rms_m"] / max(c["object_pos_rms_m"], 1e-12)
    metrics["all_variants_wall_time_s"] = wall
    metrics = plain(metrics)
    series_err = [{"key": f"err__{k}", "label": k.replace("decentralized_", "dec "),
                   "scale": 1e3} for k in results]
    nm = log["tension"].shape[1]
    plots = [
        {"file": "object_error.png", "title": f"Load tracking error ({headline})",
         "ylabel": "error (mm, mrad)",
         "series": [{"key": "obj_err", "label": "position (mm)", "scale": 1e3},
                    {"key": "obj_rot_err", "label": "orientation (mrad)", "scale": 1e3}]},
        {"file": "object_error_variants.png", "title": "Load position error, every variant",
         "ylabel": "‖x − x_d‖ (mm)", "series": series_err},
        {"file": "internal_force.png", "title": f"Internal force vs desired ({headline})",
         "ylabel": "tension (N, < 0: squeeze)",
         "series": [{"key": "tension", "column": j, "label": f"member {j + 1}"}
                    for j in range(nm)] +
                   [{"key": "tension_d", "column": j, "label": f"desired {j + 1}", "style": "--"}
                    for j in range(nm)]},
        {"file": "internal_force_variants.png", "title": "Internal tension, every variant",
         "ylabel": "tension member 1 (N)",
         "series": [{"key": f"tension__{k}", "column": 0,
                     "label": k.replace("decentralized_", "dec ")} for k in results]},
        {"file": "grasp_forces.png", "title": "Grasp force at each wrist",
         "ylabel": "‖f_i‖ (N)",
         "series": [{"key": "grasp_force", "column": k, "label": f"platform{k + 1}"}
                    for k in range(mission.n_robots)]},
        {"file": "command_age.png", "title": "Age of the leader's object-level command at the "
         "followers", "ylabel": "ms", "series": [{"key": "cmd_age_ms", "label": "max age"}]},
        {"type": "xy", "file": "load_path.png", "title": "Load path (top view)",
         "paths": [{"key": "obj_ref", "label": "reference", "style": "--"},
                   {"key": "obj_pos", "label": "load"}]},
    ] + list(plots_extra or [])
    p = {"seed": cfg.seed, "headline_variant": headline,
         "variants": {v.name: {"mode": v.mode, "bus": v.bus,
                               **({"channel": v.channel.to_dict()} if v.mode == "decentralized"
                                  else {})} for v in variants},
         "mission": {"load_mass_kg": mission.load.mass, "tensions_n": mission.tensions.tolist(),
                     "grasp_points_m": mission.grasp_points.tolist(),
                     "gains": vars(mission.gains), "ramp_time_s": mission.ramp_time},
         "grasp": "MuJoCo weld equalities grasp1..graspN (platformk/flange ↔ object), closed at "
                  "t = 0.2 s at the current relative pose; to re-simulate in plain MuJoCo set "
                  "model.eq_data and data.eq_active from log.npz 'eq_data' / 'eq_active'",
         **(params or {})}
    finish_run(cfg, plant=plant, recorder=rec, metrics=metrics, name=name,
               description=description, params=p, plots=plots, loops={"": head_loop},
               variant_loops={k: loop for k, (_, _, loop) in results.items()})
    return metrics


@dataclass(frozen=True)
class TeamSetup:
    """What a cooperation scenario's options make: the scene, the mission, the variants to run
    (``headline`` the one a session steps and the run folder logs in full), the duration (s),
    worker processes, and the person's guidance (None: no person)."""

    scene: CarryScene
    mission: Mission
    variants: list[Variant]
    headline: str
    duration: float
    jobs: int = 1
    guidance: Guidance | None = None

    def session(self) -> TeamSession:
        """The headline variant as a steppable session."""
        variant = next(v for v in self.variants if v.name == self.headline)
        return TeamSession(self.scene, self.mission, variant, duration=self.duration,
                           guidance=self.guidance)

    def run(self, cfg, *, name: str, description: str, params: dict | None = None,
            plots_extra: list | None = None) -> dict:
        """Every variant, one run folder (:func:`run_team_scenario`); returns the metrics."""
        return run_team_scenario(cfg, name=name, description=description, scene=self.scene,
                                 mission=self.mission, variants=self.variants,
                                 headline=self.headline, duration=self.duration,
                                 guidance=self.guidance, params=params,
                                 plots_extra=plots_extra, jobs=self.jobs)


def check_duration(cfg, default: float) -> float:
    d = cfg.duration or default
    if not (np.isfinite(d) and d > 0.5):
        raise ConfigError(f"duration must be > 0.5 s (the grasp and ramp), got {d}")
    return float(d)


__all__ = ["TeamSetup", "run_team_scenario", "standard_variants", "select_variants", "parse_options",
           "variant_name", "run_variants", "check_duration"]
