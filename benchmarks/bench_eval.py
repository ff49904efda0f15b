"""Eval dispatch: speed-up of ``--workers 2`` over 1, and Ray's overhead per trial.

Runs the same ``opspace eval avoid`` campaign (``--trials T --duration D``: 3 T runs) three
ways in this process — one worker, two local processes, a local Ray with 2 CPUs — checks that
the three ``trials.json`` are identical, and prints the wall times, the speed-up and the
overhead per run ``(wall · workers − Σ run wall) / runs`` (worker start-up, dispatch, result
transfer: what a run costs beyond itself). Wall-clock figures depend on the machine's other
load (printed beside); ``speedup_workers2_cpu`` does not: it is the speed-up an idle 2-core
machine would give, from CPU times (start-up of a worker + all runs, over the CPU time of the
busiest of the two workers). Also the round trip of a no-op task (process pool vs Ray).

    .venv/bin/python benchmarks/bench_eval.py [--trials 2] [--duration 2]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path


def _noop(x):
    return x


def campaign(out: Path, trials: int, duration: float, *, workers: int = 1,
             ray: str | None = None) -> dict:
    from opspace.strips.evaluation import evaluate, write_summary

    t0 = time.perf_counter()
    rows, timings = evaluate("avoid", trials, 0, out, duration, workers=workers, ray=ray)
    wall = time.perf_counter() - t0
    write_summary(rows, out, "bench", timings=timings, wall_s=wall)
    busy = sum(t["wall_s"] for t in timings)
    k = 2 if (ray or workers > 1) else 1
    # CPU time, which the machine's other load does not inflate: per process, its CPU at its
    # last run's end (imports and start-up included); the slowest process is the critical path
    per_pid: dict[int, list[dict]] = {}
    for t in timings:
        per_pid.setdefault(t["pid"], []).append(t)
    start_cpu = min(min(x["process_cpu_s"] for x in ts) - min(ts, key=lambda x: x[
        "process_cpu_s"])["cpu_s"] for ts in per_pid.values())
    return {"wall_s": wall, "runs": len(rows), "busy_s": busy,
            "overhead_per_run_s": (wall * k - busy) / len(rows),
            "runs_cpu_s": sum(t["cpu_s"] for t in timings),
            "processes": len(per_pid),
            "critical_path_cpu_s": max(max(x["process_cpu_s"] for x in ts)
                                       for ts in per_pid.values()),
            "start_cpu_s": start_cpu,
            "trials_json": (out / "trials.json").read_bytes()}


def noop_round_trip(n: int = 200) -> dict:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    import ray

    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        list(pool.map(_noop, range(4)))  # workers up
        t0 = time.perf_counter()
        list(pool.map(_noop, range(n)))
        pool_s = (time.perf_counter() - t0) / n
    task = ray.remote(num_cpus=1)(_noop)
    ray.get([task.remote(i) for i in range(4)])
    t0 = time.perf_counter()
    ray.get([task.remote(i) for i in range(n)])
    ray_s = (time.perf_counter() - t0) / n
    t0 = time.perf_counter()
    for i in range(50):
        ray.get(task.remote(i))
    ray_serial_s = (time.perf_counter() - t0) / 50
    return {"process_pool_task_s": pool_s, "ray_task_s": ray_s, "ray_task_serial_s": ray_serial_s}


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--trials", type=int, default=2)
    p.add_argument("--duration", type=float, default=2.0)
    a = p.parse_args()
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    import ray

    res = {"load_average_before": os.getloadavg()}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        res["workers1"] = campaign(root / "w1", a.trials, a.duration, workers=1)
        res["workers2"] = campaign(root / "w2", a.trials, a.duration, workers=2)
        t0 = time.perf_counter()
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
        res["ray_init_wall_s"] = time.perf_counter() - t0
        try:
            res["ray2"] = campaign(root / "ray", a.trials, a.duration, ray="local", workers=2)
            res["noop"] = noop_round_trip()
        finally:
            ray.shutdown()
    same = res["workers1"]["trials_json"] == res["workers2"]["trials_json"] == \
        res["ray2"]["trials_json"]
    for k in ("workers1", "workers2", "ray2"):
        del res[k]["trials_json"]
    res["identical_trials_json"] = same
    res["speedup_workers2_wall"] = res["workers1"]["wall_s"] / res["workers2"]["wall_s"]
    # on an otherwise idle machine: one process pays start-up + every run; two pay it each and
    # share the runs (the slower one bounds the campaign)
    w1, w2 = res["workers1"], res["workers2"]
    res["speedup_workers2_cpu"] = (w2["start_cpu_s"] + w1["runs_cpu_s"]) / w2["critical_path_cpu_s"]
    res["ray_vs_processes_per_run_s"] = (res["ray2"]["wall_s"] - res["workers2"]["wall_s"]) / \
        res["ray2"]["runs"]
    res["load_average_after"] = os.getloadavg()
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
