"""``opspace eval avoid --trials N --seed S``: randomised evaluation of the elastic strip against
two baselines on the same trials.

Each trial draws the crossing platform's speed (0.25–0.5 m/s), crossing point (x ∈ [−0.4, 1.2]
m), crossing time (7.5–10.5 s) and heading (π/2 ± 0.3 rad) from ``(seed, trial)`` (the crossing
cut to the room, :func:`_inside_room`), and runs
the ``avoid`` scenario (30 s simulated) three times: with the elastic strip, executing the plan
unmodified, and with a purely reactive potential field (no strip). Per method: success rate
(goal reached with no contact), minimum clearance (MuJoCo geometry), path-length ratio to the
plan, time to goal. Writes ``trials.json``, ``summary.json``, ``summary.md`` and
``comparison.png`` into the output folder.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from opspace.errors import ConfigError
from opspace.scenarios._run import RunConfig
from opspace.strips.scenario import METHODS, Mover, run_avoidance

__all__ = ["main", "trial_spec", "evaluate", "summarise", "write_summary"]

LABELS = {"strip": "elastic strip", "plan": "plan unmodified", "potential": "potential field"}
#: simulated seconds per trial (long enough for detours, stops and replanning)
EVAL_DURATION = {"avoid": 30.0, "avoid-person": 30.0, "avoid-many": 40.0}


def trial_spec(scenario: str, seed: int, trial: int, duration: float | None = None):
    rng = np.random.default_rng([seed, trial])
    if scenario == "avoid":
        from opspace.scenarios import avoid

        kw = dict(crossing_x=float(rng.uniform(-0.4, 1.2)), speed2=float(rng.uniform(0.25, 0.5)),
                  t_cross=float(rng.uniform(7.5, 10.5)),
                  angle=float(np.pi / 2 + rng.uniform(-0.3, 0.3)))
        sp = avoid.spec(seed, **kw, duration=duration or avoid.DURATION)
        sp.platform2 = _inside_room(sp.platform2, sp.room_size)
    elif scenario == "avoid-person":
        from opspace.scenarios import avoid_person

        kw = dict(crossing_x=float(rng.uniform(-0.6, 1.0)), speed=float(rng.uniform(0.5, 1.2)),
                  t_cross=float(rng.uniform(3.5, 6.0)))
        sp = avoid_person.spec(seed, **kw, duration=duration or avoid_person.DURATION)
    elif scenario == "avoid-many":
        from opspace.scenarios import avoid_many

        kw = {"layout_seed": int(rng.integers(1 << 30))}
        sp = avoid_many.spec(kw["layout_seed"], duration=duration or avoid_many.DURATION)
    else:
        raise ConfigError(f"eval supports avoid, avoid-person, avoid-many; got {scenario!r}")
    return sp, kw


def _inside_room(mv: Mover, room, margin: float = 0.6) -> Mover:
    """The straight crossing ``mv`` (two poses) cut to the room less ``margin`` (m, the
    platform's footprint and some): ``avoid.spec`` starts it at the wall line, where MuJoCo ejects
    it from the wall at ~3 m/s across the other platform's path. Same speed and timing inside."""
    (t0, t1), (p0, p1) = mv.times, mv.points
    half = np.asarray(room, float) / 2 - margin
    d = p1[:2] - p0[:2]
    lo, hi = 0.0, 1.0
    for k in range(2):  # clip the segment p0 + s d, s ∈ [0, 1], to |x_k| ≤ half_k
        if abs(d[k]) > 1e-12:
            a, b = sorted(((-half[k] - p0[k]) / d[k], (half[k] - p0[k]) / d[k]))
            lo, hi = max(lo, a), min(hi, b)
    if hi <= lo:
        return mv
    pts = np.array([p0 + lo * (p1 - p0), p0 + hi * (p1 - p0)])
    return Mover(mv.name, [t0 + lo * (t1 - t0), t0 + hi * (t1 - t0)], pts)


def evaluate(scenario: str, trials: int, seed: int, out: Path, duration: float | None = None,
             methods=METHODS, progress: bool = False) -> list[dict]:
    rows = []
    for i in range(trials):
        sp, kw = trial_spec(scenario, seed, i, duration)
        for mth in methods:
            cfg = RunConfig(out=out / f"trial{i:03d}_{mth}", seed=seed + i, video=False,
                            progress=progress, duration=duration)
            m = run_avoidance(cfg, sp, mth, report=False)
            rows.append({"trial": i, "method": mth, **kw, **m})
            print(f"trial {i} {mth:9s} goal={m['goal_reached']} contacts={m['contacts']} "
                  f"clear={m['min_clearance_m']:.3f} ratio={m['path_length_ratio']:.2f}",
                  flush=True)
    return rows


def summarise(rows: list[dict]) -> dict:
    out = {}
    for mth in dict.fromkeys(r["method"] for r in rows):
        rs = [r for r in rows if r["method"] == mth]
        ok = [r for r in rs if r["goal_reached"]]

        def stat(key, sel=rs):
            v = np.array([r[key] for r in sel if r[key] is not None], float)
            v = v[np.isfinite(v)]
            return {"mean": float(v.mean()) if v.size else None,
                    "std": float(v.std()) if v.size else None,
                    "min": float(v.min()) if v.size else None}

        out[mth] = {"trials": len(rs), "success_rate": len(ok) / len(rs),
                    "contact_trials": sum(r["contacts"] > 0 for r in rs),
                    "min_clearance_m": stat("min_clearance_m"),
                    "path_length_ratio": stat("path_length_ratio", ok or rs),
                    "time_to_goal_s": stat("time_to_goal_s", ok),
                    "strip_update_ms_p50": stat("strip_update_ms_p50")}
    return out


def _plot(summary: dict, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from opspace.report.plots import COLORS

    keys = [("success_rate", "success rate"), ("min_clearance_m", "min clearance (m)"),
            ("path_length_ratio", "path length / plan"), ("time_to_goal_s", "time to goal (s)")]
    fig = Figure(figsize=(10, 2.8))
    FigureCanvasAgg(fig)
    ms = list(summary)
    for k, (key, title) in enumerate(keys):
        ax = fig.add_subplot(1, 4, k + 1)
        vals, errs = [], []
        for m in ms:
            v = summary[m][key]
            if isinstance(v, dict):
                vals.append(v["mean"] if v["mean"] is not None else np.nan)
                errs.append(v["std"] if v["std"] is not None else 0.0)
            else:
                vals.append(v)
                errs.append(0.0)
        ax.bar(range(len(ms)), vals, yerr=errs, color=COLORS[:len(ms)], capsize=3)
        ax.set_xticks(range(len(ms)), [LABELS.get(m, m) for m in ms], rotation=20, fontsize=7)
        ax.set_title(title, fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(args) -> int:
    trials = int(args.trials)
    if trials < 1:
        raise ConfigError(f"--trials must be >= 1, got {trials}")
    out = Path(args.out or f"runs/eval-{args.scenario}")
    out.mkdir(parents=True, exist_ok=True)
    duration = getattr(args, "duration", None) or EVAL_DURATION.get(args.scenario)
    methods = tuple(getattr(args, "methods", None).split(",")) if getattr(args, "methods", None) \
        else METHODS
    if not methods or not set(methods) <= set(METHODS):
        raise ConfigError(f"--methods must be a comma-separated subset of {METHODS}, "
                          f"got {args.methods!r}")
    rows = evaluate(args.scenario, trials, int(args.seed), out, duration, methods=methods)
    print(write_summary(rows, out, f"{args.scenario}: {trials} trials, seed {args.seed}"))
    return 0


def write_summary(rows: list[dict], out: Path, title: str) -> str:
    """trials.json, summary.json, summary.md and comparison.png of ``rows`` in ``out``; returns
    the markdown table."""
    summary = summarise(rows)
    (out / "trials.json").write_text(json.dumps(rows, indent=1, default=float) + "\n")
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    lines = [f"# eval {title}", "",
             "| method | success | contact trials | min clearance (m) | path ratio | time to goal (s) |",
             "|---|---|---|---|---|---|"]

    def f(x):
        return "–" if x is None else f"{x:.3f}"

    for m, s in summary.items():
        lines.append(f"| {LABELS.get(m, m)} | {s['success_rate']:.2f} | {s['contact_trials']} | "
                     f"{f(s['min_clearance_m']['min'])} (mean {f(s['min_clearance_m']['mean'])}) | "
                     f"{f(s['path_length_ratio']['mean'])} | {f(s['time_to_goal_s']['mean'])} |")
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    _plot(summary, out / "comparison.png")
    return "\n".join(lines)
