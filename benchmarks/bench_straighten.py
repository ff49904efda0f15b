"""Is the bend after "obstacle left" slow straightening, or avoidance? A counterfactual.

``straightened_deviation_m`` measures the base's largest distance from the segment (base at the
metric's "obstacle left" → goal), "left" being when the robot's MuJoCo clearance is at least
``d0`` for good (``d0_human`` with a person). For ``avoid`` and ``avoid-person`` (seed 0) and
the first ``--trials`` crossings of ``opspace eval avoid``, this runs each twice with the
elastic strip:

1. as the scenario runs it: ``straightened_deviation_m``, ``min_clearance_m``,
   ``obstacle_left_s`` (the metrics of :meth:`AvoidanceSession.metrics`);
2. the same, except that at ``obstacle_left_s`` the strip is replaced by the straight segment
   from the reference to the goal (resampled; :meth:`ElasticStrip.reset`) and never updated
   again — the robot drives the straight line the metric measures against. Its clearance from
   then on (``straight_clearance_m``, MuJoCo geometry) says what straightening at once would
   cost: where it falls well below the run's own, the bend after "left" is what keeps platform
   2 (which is still crossing the robot's way to the goal) at bay, not a slow contraction.

Also printed, from the run's metrics: ``strip_free_s``, the time from which no configuration of
the strip is within ``d0`` of an obstacle where it will be (the strip's own clearance), and
``straightened_free_deviation_m``, the base's deviation from then — how straight the robot
drives once nothing holds the strip.

    .venv/bin/python benchmarks/bench_straighten.py [--trials 8] [--seed 0]
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def run(spec, straight_at: float | None = None) -> tuple[dict, dict]:
    """One strip run of ``spec``; with ``straight_at`` (s) the strip becomes the straight
    segment to the goal then and is no longer updated. Returns (metrics, log)."""
    from opspace.strips.scenario import AvoidanceSession

    s = AvoidanceSession(spec, "strip", seed=0)
    ex, strip = s.executor, s.strip
    while s.i < s.steps:
        if straight_at is not None and s.plant.time >= straight_at and ex.update_every < 10**9:
            strip.reset(np.stack([strip.Q[0], strip.Q[-1]]))
            ex.seg = strip.segment_lengths()
            ex.update_every = 10**9
        s.step()
    return s.metrics(), s.log()


def trial(spec) -> dict:
    m, _ = run(spec)
    m2, log2 = run(spec, straight_at=m["obstacle_left_s"])
    after = log2["time"] >= m["obstacle_left_s"]
    return {"straightened_deviation_m": round(m["straightened_deviation_m"], 3),
            "min_clearance_m": round(m["min_clearance_m"], 3),
            "obstacle_left_s": round(m["obstacle_left_s"], 2),
            "straight_clearance_m": round(float(log2["clearance"][after].min()), 3),
            "straight_contacts": int(m2["contacts"]),
            "strip_free_s": round(m["strip_free_s"], 2),
            "straightened_free_deviation_m": round(m["straightened_free_deviation_m"], 3)}


def main() -> None:
    from opspace.scenarios import avoid, avoid_person
    from opspace.strips.evaluation import EVAL_DURATION, trial_spec

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    specs = [("avoid", avoid.spec(args.seed)), ("avoid-person", avoid_person.spec(args.seed))] + [
        (f"eval trial {i}", trial_spec("avoid", args.seed, i, EVAL_DURATION["avoid"])[0])
        for i in range(args.trials)]
    rows = []
    for name, sp in specs:
        r = {"run": name, **trial(sp)}
        rows.append(r)
        print(json.dumps(r), flush=True)
    ev = rows[2:]
    if ev:
        print(json.dumps({
            "eval_mean_straightened_deviation_m": round(float(np.mean(
                [r["straightened_deviation_m"] for r in ev])), 3),
            "eval_mean_straightened_free_deviation_m": round(float(np.nanmean(
                [r["straightened_free_deviation_m"] for r in ev])), 3),
            "eval_worst_straight_clearance_m": min(r["straight_clearance_m"] for r in ev)}))


if __name__ == "__main__":
    main()
