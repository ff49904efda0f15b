"""``opspace eval avoid --trials N --seed S``: randomised evaluation of the elastic strip against
two baselines on the same trials.

Each trial draws the crossing platform's speed (0.25–0.5 m/s), crossing point (x ∈ [−0.4, 1.2]
m), crossing time (7.5–10.5 s) and heading (π/2 ± 0.3 rad) from ``(seed, trial)`` (the crossing
cut to the room, :func:`_inside_room`), and runs
the ``avoid`` scenario (30 s simulated) three times: with the elastic strip, executing the plan
unmodified, and with a purely reactive potential field (no strip). Per method: success rate
(goal reached with no contact), minimum clearance (MuJoCo geometry), path-length ratio to the
plan, time to goal, with a Wilson 95 % interval on the success rate. Writes ``trials.json``,
``summary.json``, ``summary.md`` and ``comparison.png`` into the output folder.

**Dispatch.** The unit of work is one (trial, method): :func:`run_trial`, whose result depends
only on ``(scenario, seed, trial, method, duration)``. Units run one after another
(``--workers 1``), in ``K`` local processes (``--workers K``, :mod:`concurrent.futures`) or as
Ray tasks (``--ray local|auto|ADDRESS``, one CPU each); each finished unit is written at once to
``trials/NNNN_METHOD.json``, so ``--resume`` reruns only what is missing, and ``trials.json`` is
assembled from those files in (trial, method) order: the same bytes whichever way the trials
ran. Wall and CPU times of the machine (the strip's update times, each unit's run time) are kept
out of ``trials.json``, in ``timings.json``.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from opspace.errors import ConfigError
from opspace.scenarios._run import RunConfig
from opspace.strips.scenario import METHODS, V_REST, Mover, run_avoidance

__all__ = ["main", "trial_spec", "run_trial", "evaluate", "summarise", "wilson_interval",
           "write_summary"]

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

        approach = APPROACHES[trial % len(APPROACHES)]
        if approach == "cross":
            kw = dict(crossing_x=float(rng.uniform(-0.6, 1.0)), speed=float(rng.uniform(0.5, 1.2)),
                      t_cross=float(rng.uniform(3.5, 6.0)))
            sp = avoid_person.spec(seed, **kw, duration=duration or avoid_person.DURATION)
        else:
            sp = avoid_person.spec(seed, duration=duration or avoid_person.DURATION)
            kw = dict(speed=float(rng.uniform(1.0, 2.5)), offset=float(rng.uniform(-0.3, 0.3)),
                      t_meet=float(rng.uniform(3.0, 6.0)))
            if approach == "any":
                kw["heading"] = float(rng.uniform(-np.pi, np.pi))
            sp.people = [person_approach(sp, approach, **kw)]
        kw = {"approach": approach, **kw}
    elif scenario == "avoid-many":
        from opspace.scenarios import avoid_many

        kw = {"layout_seed": int(rng.integers(1 << 30))}
        sp = avoid_many.spec(kw["layout_seed"], duration=duration or avoid_many.DURATION)
    else:
        raise ConfigError(f"eval supports avoid, avoid-person, avoid-many; got {scenario!r}")
    return sp, kw


#: how the person comes at the robot in ``eval avoid-person`` (trial k: APPROACHES[k mod 4]):
#: across its path (0.5–1.2 m/s), head-on, overtaking it from behind, and from a random heading
#: (1.0–2.5 m/s; the robot drives at 0.5 m/s along +x)
APPROACHES = ("cross", "head-on", "overtake", "any")


def person_approach(sp, approach: str, *, speed: float, offset: float, t_meet: float,
                    heading: float = 0.0) -> Mover:
    """The person of ``avoid-person`` walking straight at the robot at ``speed`` (m/s):
    ``head-on`` (along −x), ``overtake`` (along +x, from behind) or ``any`` (along ``heading``,
    rad): through the point of the robot's path where the robot will be at ``t_meet`` (s, at
    its nominal speed after its start delay), ``offset`` (m) to its left; the walk is cut to the
    room (:func:`_inside_room`)."""
    a, b = np.asarray(sp.start[:2], float), np.asarray(sp.goal[:2], float)
    u = (b - a) / np.linalg.norm(b - a)
    meet = a + u * sp.speed * max(t_meet - 0.5, 0.0) + offset * np.array([-u[1], u[0]])
    direction = {"head-on": -u, "overtake": u,
                 "any": np.array([np.cos(heading), np.sin(heading)])}[approach]
    reach = 12.0  # m each way; cut to the room below
    p0, p1 = meet - reach * direction, meet + reach * direction
    t0, t1 = t_meet - reach / speed, t_meet + reach / speed
    return _inside_room(Mover("person1", [t0, t1], [p0, p1]), sp.room_size, margin=0.4)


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


#: metrics that measure the machine (wall / CPU time), not the trial: kept out of trials.json
MACHINE_KEYS = ("strip_update_ms_p50", "strip_update_ms_p99", "strip_update_cpu_ms_p50",
                "strip_update_cpu_ms_p99")
UNITS_DIR = "trials"


def run_trial(scenario: str, seed: int, trial: int, method: str,
              duration: float | None = None) -> tuple[dict, dict]:
    """One trial of one method: ``(row, timing)``. ``row`` depends only on the arguments;
    ``timing`` holds :data:`MACHINE_KEYS`, the unit's wall and thread CPU time (s), and the pid
    and CPU time (s) of the process that ran it, at its end (start-up included)."""
    t0, c0 = time.perf_counter(), time.thread_time()
    sp, kw = trial_spec(scenario, seed, trial, duration)
    cfg = RunConfig(out=Path(os.devnull), seed=seed + trial, video=False, progress=False,
                    duration=duration)
    m = run_avoidance(cfg, sp, method, report=False)
    row = {"trial": trial, "method": method, **kw,
           **{k: v for k, v in m.items() if k not in MACHINE_KEYS}}
    timing = {k: m[k] for k in MACHINE_KEYS if k in m}
    timing.update(wall_s=time.perf_counter() - t0, cpu_s=time.thread_time() - c0,
                  pid=os.getpid(), process_cpu_s=time.process_time())
    return row, timing


def _unit_path(out: Path, trial: int, method: str) -> Path:
    return out / UNITS_DIR / f"{trial:04d}_{method}.json"


def _campaign(scenario, seed, duration) -> dict:
    return {"scenario": scenario, "seed": int(seed), "duration_s": duration}


def _load_unit(path: Path, campaign: dict) -> tuple[dict, dict] | None:
    try:
        u = json.loads(path.read_text())
    except (OSError, ValueError):
        return None  # absent or half-written: run it again
    if u.get("campaign") != campaign:
        raise ConfigError(f"{path} belongs to another campaign ({u.get('campaign')}, not "
                          f"{campaign}); use another --out or drop --resume")
    return u["row"], u["timing"]


def _save_unit(path: Path, campaign: dict, row: dict, timing: dict) -> None:
    tmp = path.with_suffix(".part")
    tmp.write_text(json.dumps({"campaign": campaign, "row": row, "timing": timing},
                              default=float) + "\n")
    os.replace(tmp, path)  # a unit file is complete or absent


def _sequential(units, args) -> Iterator[tuple[tuple, tuple]]:
    for u in units:
        yield u, run_trial(*args(u))


def _processes(units, args, workers: int) -> Iterator[tuple[tuple, tuple]]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = multiprocessing.get_context("spawn")  # fresh interpreters: no state forked from here
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
    try:
        futures = {pool.submit(run_trial, *args(u)): u for u in units}
        for f in as_completed(futures):
            yield futures[f], f.result()
    finally:  # on an error or an interrupt, drop the trials not started
        pool.shutdown(wait=True, cancel_futures=True)


def _ray(units, args, address: str, workers: int) -> Iterator[tuple[tuple, tuple]]:
    try:
        import ray
    except ImportError:
        raise ConfigError('--ray needs Ray: pip install "opspace[ray]"') from None
    if not ray.is_initialized():
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no reporting home
        if address == "local":
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
    task = ray.remote(num_cpus=1)(run_trial)
    pending = {task.remote(*args(u)): u for u in units}
    try:
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            u = pending.pop(ref)
            yield u, ray.get(ref)
    finally:
        for ref in pending:
            ray.cancel(ref)


def evaluate(scenario: str, trials: int, seed: int, out: Path, duration: float | None = None,
             methods=METHODS, progress: bool = False, *, workers: int = 1,
             ray: str | None = None, resume: bool = False) -> tuple[list[dict], list[dict]]:
    """Run every (trial, method) not already in ``out/trials/`` (all of them unless ``resume``)
    and return ``(rows, timings)`` of the whole campaign in (trial, method) order.

    ``workers``: local processes (1: in this process); ``ray``: ``"local"`` (start Ray here with
    ``workers`` CPUs), ``"auto"`` (the running cluster) or a cluster address; ``None``: no Ray.
    """
    from tqdm import tqdm

    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    out = Path(out)
    (out / UNITS_DIR).mkdir(parents=True, exist_ok=True)
    campaign = _campaign(scenario, seed, duration)
    units = [(i, m) for i in range(trials) for m in methods]
    done = {}
    for u in units:
        p = _unit_path(out, *u)
        if not resume:
            p.unlink(missing_ok=True)
        elif (r := _load_unit(p, campaign)) is not None:
            done[u] = (r[0], {**r[1], "resumed": True})  # run by an earlier invocation
    todo = [u for u in units if u not in done]

    def args(u):
        return scenario, int(seed), u[0], u[1], duration

    if ray is not None:
        results = _ray(todo, args, ray, workers)
    elif workers > 1 and len(todo) > 1:
        results = _processes(todo, args, workers)
    else:
        results = _sequential(todo, args)
    bar = tqdm(total=len(units), initial=len(done), unit="trial", disable=not progress,
               desc=f"eval {scenario}", smoothing=0.1)
    try:
        for u, (row, timing) in results:
            _save_unit(_unit_path(out, *u), campaign, row, timing)
            done[u] = (row, timing)
            bar.update(1)
            if progress:
                bar.write(f"trial {u[0]} {u[1]:9s} goal={row['goal_reached']} "
                          f"contacts={row['contacts']} clear={row['min_clearance_m']:.3f} "
                          f"ratio={row['path_length_ratio']:.2f}")
    finally:
        bar.close()
    # a unit's JSON round trip is what makes trials.json identical however it was computed
    rows = [json.loads(json.dumps(done[u][0], default=float)) for u in units]
    return rows, [done[u][1] for u in units]


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % for the default ``z``):
    ``(p̂ + z²/2n ± z √(p̂(1−p̂)/n + z²/4n²)) / (1 + z²/n)``, which holds ``p̂``: its ends are
    clamped to ``[0, p̂]`` and ``[p̂, 1]`` (at ``p̂`` = 0 or 1 the rounding of the formula would
    put an end ~1e-17 beyond ``p̂``, and a plot's error bar below zero)."""
    if n <= 0 or not 0 <= successes <= n:
        raise ConfigError(f"need 0 <= successes <= n, n > 0; got {successes}/{n}")
    p = successes / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half))


def summarise(rows: list[dict]) -> dict:
    out = {}
    for mth in dict.fromkeys(r["method"] for r in rows):
        rs = [r for r in rows if r["method"] == mth]
        ok = [r for r in rs if r["goal_reached"]]

        def stat(key, sel=rs):
            v = np.array([r[key] for r in sel if r.get(key) is not None], float)
            v = v[np.isfinite(v)]
            return {"mean": float(v.mean()) if v.size else None,
                    "std": float(v.std()) if v.size else None,
                    "min": float(v.min()) if v.size else None}

        out[mth] = {"trials": len(rs), "success_rate": len(ok) / len(rs),
                    "success_ci95": list(wilson_interval(len(ok), len(rs))),
                    "contact_trials": sum(r["contacts"] > 0 for r in rs),
                    "min_clearance_m": stat("min_clearance_m"),
                    "path_length_ratio": stat("path_length_ratio", ok or rs),
                    "time_to_goal_s": stat("time_to_goal_s", ok),
                    "strip_update_ms_p50": stat("strip_update_ms_p50")}
        if any("contact_at_robot_speed" in r for r in rs):  # people: contacts the robot caused
            out[mth]["contact_at_robot_speed"] = sum(r.get("contact_at_robot_speed", 0) for r in rs)
            out[mth]["contact_at_robot_speed_trials"] = sum(
                r.get("contact_at_robot_speed", 0) > 0 for r in rs)
            out[mth]["by_approach"] = {
                a: {"trials": sum(r.get("approach") == a for r in rs),
                    "contact_trials": sum(r.get("approach") == a and r["contacts"] > 0 for r in rs),
                    "contact_at_robot_speed": sum(r.get("contact_at_robot_speed", 0) for r in rs
                                                  if r.get("approach") == a)}
                for a in dict.fromkeys(r["approach"] for r in rs if "approach" in r)}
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
                sd = v["std"] if v["std"] is not None else 0.0
                errs.append((sd, sd))
            else:  # the success rate: its Wilson 95 % interval
                lo, hi = summary[m]["success_ci95"]
                vals.append(v)
                errs.append((v - lo, hi - v))
        ax.bar(range(len(ms)), vals, yerr=np.array(errs).T, color=COLORS[:len(ms)], capsize=3)
        ax.set_xticks(range(len(ms)), [LABELS.get(m, m) for m in ms], rotation=20, fontsize=7)
        ax.set_title(title + (" (95 % CI)" if key == "success_rate" else " (± sd)"), fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(args) -> int:
    trials = int(args.trials)
    if trials < 1:
        raise ConfigError(f"--trials must be >= 1, got {trials}")
    if args.scenario not in EVAL_DURATION:
        raise ConfigError(f"eval supports {', '.join(EVAL_DURATION)}; got {args.scenario!r}")
    workers = int(getattr(args, "workers", 1))
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    out = Path(args.out or f"runs/eval-{args.scenario}")
    out.mkdir(parents=True, exist_ok=True)
    duration = getattr(args, "duration", None) or EVAL_DURATION.get(args.scenario)
    raw = getattr(args, "methods", None)
    methods = tuple(m.strip() for m in raw.split(",") if m.strip()) if raw else METHODS
    if not methods or not set(methods) <= set(METHODS):
        raise ConfigError(f"--methods must be a comma-separated subset of {METHODS}, "
                          f"got {raw!r}")
    ray = getattr(args, "ray", None)
    t0 = time.perf_counter()
    rows, timings = evaluate(args.scenario, trials, int(args.seed), out, duration,
                             methods=methods, progress=not getattr(args, "quiet", False),
                             workers=workers, ray=ray,
                             resume=bool(getattr(args, "resume", False)))
    wall = time.perf_counter() - t0
    how = f"ray {ray}" if ray else f"{workers} worker{'s' if workers > 1 else ''}"
    print(write_summary(rows, out, f"{args.scenario}: {trials} trials, seed {args.seed}",
                        timings=timings, wall_s=wall, dispatch=how))
    return 0


def write_summary(rows: list[dict], out: Path, title: str, *, timings: list[dict] | None = None,
                  wall_s: float | None = None, dispatch: str | None = None) -> str:
    """trials.json, summary.json, summary.md and comparison.png of ``rows`` in ``out`` (and
    timings.json of ``timings``, one per row); returns the markdown table."""
    timings = timings or [{} for _ in rows]
    summary = summarise([{**t, **r} for r, t in zip(rows, timings, strict=True)])
    (out / "trials.json").write_text(json.dumps(rows, indent=1, default=float) + "\n")
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    lines = [f"# eval {title}", "",
             "| method | success (95 % CI) | contact trials | min clearance (m) | path ratio "
             "| time to goal (s) |",
             "|---|---|---|---|---|---|"]

    def f(x):
        return "–" if x is None else f"{x:.3f}"

    for m, s in summary.items():
        lo, hi = s["success_ci95"]
        lines.append(f"| {LABELS.get(m, m)} | {s['success_rate']:.2f} [{lo:.2f}, {hi:.2f}] | "
                     f"{s['contact_trials']} | "
                     f"{f(s['min_clearance_m']['min'])} (mean {f(s['min_clearance_m']['mean'])}) | "
                     f"{f(s['path_length_ratio']['mean'])} | {f(s['time_to_goal_s']['mean'])} |")
    people = {m: s for m, s in summary.items() if "contact_at_robot_speed" in s}
    if people:
        lines += ["", "Contacts with the person, by approach: trials with a contact / contact "
                  "steps at robot speed (the robot moving towards her faster than "
                  f"{V_REST} m/s; must be 0)", "",
                  "| method | " + " | ".join(next(iter(people.values()))["by_approach"]) +
                  " | contact at robot speed |",
                  "|---|" + "---|" * (len(next(iter(people.values()))["by_approach"]) + 1)]
        for m, s in people.items():
            cells = [f"{a['contact_trials']}/{a['trials']} · {a['contact_at_robot_speed']}"
                     for a in s["by_approach"].values()]
            lines.append(f"| {LABELS.get(m, m)} | " + " | ".join(cells) +
                         f" | {s['contact_at_robot_speed']} |")
    unit_wall = [t["wall_s"] for t in timings if "wall_s" in t and not t.get("resumed")]
    if wall_s is not None and unit_wall:
        busy = float(np.sum(unit_wall))
        kept = len(rows) - len(unit_wall)
        lines += ["", f"{len(unit_wall)} runs ({dispatch}{f', {kept} kept from before' if kept else ''}"
                      f"): {wall_s:.1f} s wall, {busy:.1f} s in the runs themselves "
                      f"({busy / wall_s:.2f} runs at a time on average)"]
    (out / "timings.json").write_text(json.dumps(timings, indent=1, default=float) + "\n")
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    _plot(summary, out / "comparison.png")
    return "\n".join(lines)
