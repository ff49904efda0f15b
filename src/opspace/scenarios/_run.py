"""What every scenario shares: its options (:class:`RunConfig`) and the run folder writer.

A scenario's run is a :class:`~opspace.session.Session` driven by
:func:`~opspace.session.servo_loop`; :func:`finish_run` writes what it did.

A run folder holds ``scene.xml`` (the exact MJCF simulated), ``log.npz`` (time, MuJoCo qpos/qvel/
ctrl of every step plus the scenario's channels), ``log.mcap`` (the same log in Foxglove's
schemas, :mod:`opspace.report.mcap`), ``metrics.json``, ``meta.json``, PNG plots, an MP4
rendered offscreen and ``report.html`` (docs/architecture.md).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from opspace._validate import number
from opspace.errors import ConfigError
from opspace.report.mcap import write_mcap
from opspace.session import LoopTime, interrupted
from opspace.sim.plant import Plant
from opspace.sim.record import Recorder


@dataclass
class RunConfig:
    """Options common to every scenario run."""

    out: Path
    seed: int = 0
    duration: float | None = None  # s; None → the scenario's default
    progress: bool = True
    video: bool = True
    report: bool = True  # plots, thumbnail and report.html (False: the data files only, no video)
    options: dict = field(default_factory=dict)  # scenario-specific switches (e.g. bus="zenoh")

    def __post_init__(self):
        self.seed = number(self.seed, "seed", 0, 2**32 - 1, integer=True)
        if self.duration is not None:
            self.duration = number(self.duration, "duration (s)", 0.0, 1e6, lo_open=True)
        for name in ("progress", "video", "report"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"RunConfig.{name} must be True or False, got "
                                  f"{getattr(self, name)!r}")


def finish_run(cfg: RunConfig, *, plant: Plant, recorder: Recorder, metrics: dict, name: str,
               description: str, params: dict, plots: list[dict],
               loops: Mapping[str, LoopTime],
               variant_loops: Mapping[str, LoopTime] | None = None) -> Path:
    """Write the run folder (scene, log, metrics, meta, plots, video, report) and return it.

    With ``cfg.report`` False only the data files are written (scene, logs, metrics, meta).

    ``meta.json`` holds ``name``, ``description``, the parameters, ``plots`` and the scenario's
    ``KEY_METRICS`` (``key_metrics``: what its card in the index shows).

    The only place real-time factors are computed: for each ``suffix → loop`` of ``loops``
    (:func:`~opspace.session.servo_loop`'s times; suffix ``""`` is the run's own loop)
    ``status`` is ``"completed"``, or ``"interrupted"`` when Ctrl-C ended the run early
    (:func:`~opspace.session.interruptible`: the files then hold the steps simulated so far).
    ``realtime_factor{_suffix}`` = simulated / wall time and ``realtime_factor_cpu{_suffix}`` =
    simulated / thread CPU time; for each ``name → loop`` of ``variant_loops`` the same two keys
    in ``metrics["variants"][name]``.  ``duration_s`` defaults to the recorded simulated time.
    These keys are added to ``metrics`` itself (the caller's dict); the file holds its JSON form
    (numpy numbers as Python numbers, non-finite numbers as null).
    """
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    metrics["status"] = "interrupted" if interrupted() else "completed"
    plant.save_xml(out / "scene.xml")
    recorder.save(out)
    write_mcap(out, recorder.log(), plant.model)  # log.mcap: the same log, for Foxglove
    sim_time = float(recorder.n * plant.dt)
    metrics.setdefault("duration_s", sim_time)
    for suffix, loop in loops.items():
        metrics.update(_realtime_factors(loop, f"_{suffix}" if suffix else ""))
    for vname, loop in (variant_loops or {}).items():
        metrics["variants"][vname].update(_realtime_factors(loop))
    (out / "metrics.json").write_text(json.dumps(plain(metrics), indent=2, sort_keys=True) + "\n")
    meta = {"scenario": name, "description": description,
            "parameters": {"seed": cfg.seed, "duration_s": sim_time, **params}, "plots": plots,
            "key_metrics": key_metrics(name)}
    (out / "meta.json").write_text(json.dumps(meta, indent=2, default=plain) + "\n")
    if cfg.report:
        from opspace.report import build_report

        build_report(out, video=cfg.video)
    return out


#: what a run writes in its folder (file names and patterns); a folder that holds a previous run
#: (its metrics.json or meta.json) loses these files when a new run starts in it
RUN_FILES = ("scene.xml", "log.npz", "log.mcap", "metrics.json", "meta.json", "report.html",
             "*.png", "*.mp4")


def start_run_folder(out: Path, name: str) -> None:
    """Before a run in ``out``: remove a previous run's files (:data:`RUN_FILES`, only when the
    folder holds a run: other files stay) and write ``metrics.json`` with ``"status":
    "running"`` — so that a run killed before it writes its own files leaves a folder that says
    so, never one that looks like an older, finished run."""
    out = Path(out)
    if (out / "metrics.json").is_file() or (out / "meta.json").is_file():
        for pattern in RUN_FILES:
            for f in out.glob(pattern):
                if f.is_file():
                    f.unlink()
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps({"scenario": name, "status": "running"}) + "\n")


def mark_ended(out: Path, name: str, status: str) -> None:
    """``metrics.json`` of a run that ended (``status`` "interrupted" or "failed") before it
    wrote its folder — e.g. Ctrl-C while variants ran in worker processes, or an error: status
    only (nothing is written over a folder the run already wrote)."""
    f = Path(out) / "metrics.json"
    if f.is_file() and json.loads(f.read_text()).get("status") == "running":
        f.write_text(json.dumps({"scenario": name, "status": status}) + "\n")


def key_metrics(name: str) -> list[str]:
    """The ``KEY_METRICS`` of scenario ``name`` (``[]`` for a name that is not a scenario)."""
    from opspace import scenarios  # the package imports this module

    return list(scenarios.get(name).KEY_METRICS) if name in scenarios.names() else []


def _realtime_factors(loop: LoopTime, suffix: str = "") -> dict:
    """Simulated / wall and simulated / thread CPU time of one servo loop."""
    inf = float("inf")
    return {f"realtime_factor{suffix}": loop.sim_s / loop if loop > 0 else inf,
            f"realtime_factor_cpu{suffix}": loop.sim_s / loop.cpu_s if loop.cpu_s > 0 else inf}


def plain(v):
    """JSON-safe copy of nested metrics: numpy numbers → Python numbers, non-finite → None
    (reported as null), arrays → lists, dict keys → strings."""
    if isinstance(v, dict):
        return {str(k): plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if np.isfinite(v) else None
    if isinstance(v, np.ndarray):
        return plain(v.tolist())
    return v
