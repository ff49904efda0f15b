"""What every scenario shares: the servo loop with its progress bar, and the run folder writer.

A run folder holds ``scene.xml`` (the exact MJCF simulated), ``log.npz`` (time, MuJoCo qpos/qvel/
ctrl of every step plus the scenario's channels), ``log.mcap`` (the same log in Foxglove's
schemas, :mod:`opspace.report.mcap`), ``metrics.json``, ``meta.json``, PNG plots, an MP4
rendered offscreen and ``report.html`` (DESIGN.md §5).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from opspace.report.mcap import write_mcap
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
    options: dict = field(default_factory=dict)  # scenario-specific switches (e.g. bus="zenoh")


class LoopTime(float):
    """The wall time (s) of a servo loop, with ``cpu_s``: the CPU time of the thread that ran it.

    ``sim time / cpu_s`` is the real-time factor on one core, which a shared, loaded machine does
    not distort (the wall-clock factor it does). A float, so it goes wherever a wall time went.
    """

    cpu_s: float

    def __new__(cls, wall_s: float, cpu_s: float):
        t = super().__new__(cls, wall_s)
        t.cpu_s = float(cpu_s)
        return t


def servo_loop(plant: Plant, steps: int, cycle: Callable[[int], None], *, progress: bool = True,
               label: str = "") -> LoopTime:
    """Call ``cycle(i)`` then step the plant, ``steps`` times; returns the wall (and CPU) time.

    ``cycle`` reads sensors, computes and applies torques and records; the plant steps once per
    cycle at its timestep (1 kHz). A progress bar appears for loops lasting more than a second.
    """
    t0, c0 = time.perf_counter(), time.thread_time()
    bar = tqdm(total=steps, desc=label, unit="step", delay=1.0, disable=not progress,
               mininterval=0.5, leave=False)
    chunk = max(1, steps // 200)
    for i in range(steps):
        cycle(i)
        plant.step()
        if (i + 1) % chunk == 0:
            bar.update(chunk)
    bar.close()
    return LoopTime(time.perf_counter() - t0, time.thread_time() - c0)


def finish_run(cfg: RunConfig, *, plant: Plant, recorder: Recorder, metrics: dict, name: str,
               description: str, params: dict, plots: list[dict], wall_time: float) -> Path:
    """Write the run folder (scene, log, metrics, meta, plots, video, report) and return it."""
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    plant.save_xml(out / "scene.xml")
    recorder.save(out)
    write_mcap(out, recorder.log(), plant.model)  # log.mcap: the same log, for Foxglove
    sim_time = float(recorder.n * plant.dt)
    metrics = {k: _plain(v) for k, v in metrics.items()}
    metrics.setdefault("duration_s", sim_time)
    metrics.setdefault("realtime_factor", sim_time / wall_time if wall_time > 0 else float("inf"))
    cpu = getattr(wall_time, "cpu_s", 0.0)
    if cpu > 0:  # on one core, undistorted by the machine's load (see LoopTime)
        metrics.setdefault("realtime_factor_cpu", sim_time / cpu)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, sort_keys=True) + "\n")
    meta = {"scenario": name, "description": description,
            "parameters": {"seed": cfg.seed, "duration_s": sim_time, **params}, "plots": plots}
    (out / "meta.json").write_text(json.dumps(meta, indent=2, default=_plain) + "\n")
    from opspace.report import build_report

    build_report(out, video=cfg.video)
    return out


def _plain(v):
    """JSON-friendly scalar: numpy numbers → Python numbers, non-finite → None (reported)."""
    if isinstance(v, (np.bool_, bool)):
        return bool(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.floating, float)):
        return float(v) if np.isfinite(v) else None
    if isinstance(v, np.ndarray):
        return [_plain(x) for x in v.tolist()]
    return v
