"""``opspace`` command line: list, robots, run, replay, demo, eval, faults, soak, view, bench."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from opspace._validate import number
from opspace.errors import ConfigError, OpspaceError


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (``opspace: error: …``, exit 2): no usage dump."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _num(name: str, lo=None, hi=None, **kw):
    """An argparse ``type``: :func:`opspace._validate.number` for option ``name`` (its message,
    with the valid range, is argparse's)."""

    def parse(text):
        try:
            return number(text, name, lo, hi, **kw)
        except ConfigError as e:
            raise argparse.ArgumentTypeError(str(e)) from None

    parse.__name__ = name
    return parse


_SEED = _num("--seed", 0, 2**32 - 1, integer=True)
_DURATION = _num("--duration (s)", 0.0, 1e6, lo_open=True)


def _key_values(pairs, flag: str = "-o") -> dict:
    """``KEY=VALUE`` strings → dict; ConfigError naming the malformed one."""
    out = {}
    for kv in pairs or []:
        key, eq, value = kv.partition("=")
        if not eq or not key.strip():
            raise ConfigError(f"{flag} {kv!r}: expected KEY=VALUE")
        out[key.strip()] = value
    return out


def _writable_path(path, flag: str, *, is_file: bool = False) -> Path:
    """Check, before anything runs, that ``path`` can be created or written: no ancestor is a
    regular file, the nearest existing ancestor is a writable directory (``is_file``: ``path``
    itself is not a directory). ConfigError naming ``flag`` otherwise."""
    import os

    path = Path(path)
    if is_file and path.is_dir():
        raise ConfigError(f"{flag} {path}: is a directory, expected a file")
    if not is_file and path.exists() and not path.is_dir():
        raise ConfigError(f"{flag} {path}: exists and is not a directory")
    parent = path.parent if (is_file or not path.exists()) else path
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ConfigError(f"{flag} {path}: {parent} is a file, not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"{flag} {path}: {parent} is not writable")
    return path


def _cmd_list(args) -> int:
    from opspace import scenarios
    from opspace.report.html import first_sentence

    for name in scenarios.names():
        print(f"{name:<14} {first_sentence(scenarios.get(name).DESCRIPTION)}")
    return 0


def _cmd_robots(args) -> int:
    from opspace.robots import catalog

    print(f"{'name':<10} {'nq':>3} {'nv':>3} {'frames':>6}  {'effector':<22} {'backend':<9} source")
    for name in args.names or catalog.names():
        e = catalog.entry(name)
        try:
            m = catalog.load(name)
        except OpspaceError as err:  # e.g. example-robot-data not installed
            print(f"{e.name:<10} {'-':>3} {'-':>3} {'-':>6}  {e.effector:<22} {'-':<9} "
                  f"{e.source}: {err}")
            continue
        print(f"{e.name:<10} {m.nq:>3} {m.nv:>3} {len(m.frame_names):>6}  {e.effector:<22} "
              f"{m.backend:<9} {e.source}: {e.description}")
    return 0


def _cmd_run(args) -> int:
    from opspace import scenarios

    out = _writable_path(args.out if args.out else Path("runs") / args.scenario, "--out")
    options = _key_values(args.option)
    if args.bus is not None:  # --bus X is -o bus=X (the cooperation scenarios' option)
        if options.get("bus", args.bus) != args.bus:
            raise ConfigError(f"--bus {args.bus} contradicts -o bus={options['bus']}")
        options["bus"] = args.bus
    cfg = scenarios.RunConfig(out=out, seed=args.seed, duration=args.duration,
                              progress=not args.quiet, video=not (args.no_video or args.no_report),
                              report=not args.no_report, options=options)
    scenarios.check(args.scenario, cfg)  # bad options fail before anything is simulated
    metrics = scenarios.run(args.scenario, cfg)
    print(json.dumps(metrics, indent=2, sort_keys=True))
    if cfg.report:
        print(f"report: {(out / 'report.html').resolve()}")
    return 0


def _cmd_replay(args) -> int:
    from opspace.report import render_video

    if not (Path(args.dir) / "scene.xml").is_file():
        raise ConfigError(f"replay {args.dir}: not a run folder (no scene.xml)")
    if args.out is not None:
        _writable_path(args.out, "--out", is_file=True)
    path = render_video(Path(args.dir), out=args.out, source=args.source)
    print(f"video: {path.resolve()}")
    return 0


def _cmd_demo(args) -> int:
    """Simulate the scenarios one after another; each run folder's video renders in a worker
    process (:class:`opspace.report.pool.VideoPool`) while the next one simulates."""
    import os

    from tqdm import tqdm

    from opspace import scenarios
    from opspace.report import write_index
    from opspace.report.pool import VideoPool
    from opspace.report.video import VIDEO_FPS

    root = _writable_path(args.out, "--out")
    names = args.scenarios or scenarios.names()
    modules = {name: scenarios.get(name) for name in names}  # unknown names fail first
    # frames of each video before it is simulated (the bar's total): its duration at VIDEO_FPS
    guess = {n: int(float(getattr(m, "DURATION", 0.0)) * VIDEO_FPS) + 1 for n, m in modules.items()}
    workers = args.workers or min(2, os.cpu_count() or 1)
    bar = tqdm(total=len(names), desc="simulated", unit="scenario", dynamic_ncols=True)
    with VideoPool(workers, expected_frames=sum(guess.values())) as pool:
        for name in names:
            bar.set_postfix_str(name)
            cfg = scenarios.RunConfig(out=root / name, seed=args.seed, progress=True, video=False)
            scenarios.run(name, cfg)
            pool.submit(root / name, announced=guess[name])
            bar.update()
        bar.set_postfix_str("")
        bar.close()
    index = write_index(root)
    print(f"index: {index.resolve()}")
    return 0


def _cmd_eval(args) -> int:
    from opspace.strips.evaluation import main as eval_main

    if args.out:
        _writable_path(args.out, "--out")
    return eval_main(args)


def _cmd_faults(args) -> int:
    from opspace.faults import main as faults_main

    _writable_path(args.out, "--out")
    return faults_main(args)


def _cmd_soak(args) -> int:
    from opspace.soak import main as soak_main

    _writable_path(args.out, "--out")
    return soak_main(args)


def _cmd_view(args) -> int:
    from opspace import scenarios
    from opspace.viewer import main as view_main

    options = _key_values(args.option)  # checked here, before the viewer starts
    if args.target in scenarios.names():
        scenarios.check(args.target, scenarios.RunConfig(out=Path("unused"), seed=args.seed,
                                                         duration=args.duration, options=options))
    elif options:
        raise ConfigError(f"-o options apply to a scenario, not to the run folder {args.target}")
    return view_main(args)


def _cmd_bench(args) -> int:
    from opspace.bench import SUITES
    from opspace.bench import main as bench_main

    if args.out:
        _writable_path(args.out, "--out", is_file=True)
    return bench_main(quick=args.quick, out=args.out, suites=tuple(args.suite or SUITES))


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="opspace", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sub.add_parser("list", help="list the scenarios").set_defaults(fn=_cmd_list)

    rb = sub.add_parser("robots", help="list the robots robots.load(NAME) knows, with nq/nv/frames")
    rb.add_argument("names", nargs="*", help="only these robots")
    rb.set_defaults(fn=_cmd_robots)

    r = sub.add_parser("run", help="run a scenario and write its run folder")
    r.add_argument("scenario")
    r.add_argument("--out", help="run folder (default runs/SCENARIO)")
    r.add_argument("--seed", type=_SEED, default=0)
    r.add_argument("--duration", type=_DURATION, help="simulated seconds (default: the scenario's)")
    r.add_argument("--option", "-o", action="append", metavar="KEY=VALUE",
                   help="scenario option, e.g. -o bus=zenoh")
    r.add_argument("--bus", choices=["inprocess", "zenoh"],
                   help="cooperation scenarios: the robots' bus (= -o bus=…); zenoh runs each "
                        "robot controller in its own process")
    r.add_argument("--no-video", action="store_true", help="skip the MP4")
    r.add_argument("--no-report", action="store_true",
                   help="write the data files only (scene, logs, metrics): no plots, video or report")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(fn=_cmd_run)

    rp = sub.add_parser("replay", help="render a run folder's log.npz or log.mcap into a video "
                                       "(no simulation)")
    rp.add_argument("dir")
    rp.add_argument("--out", help="output MP4 (default DIR/video.mp4)")
    rp.add_argument("--source", choices=["auto", "npz", "mcap"], default="auto",
                    help="the log to render (auto: log.npz if present, else log.mcap)")
    rp.set_defaults(fn=_cmd_replay)

    d = sub.add_parser("demo", help="run every scenario and write an index page")
    d.add_argument("--out", default="runs")
    d.add_argument("--seed", type=_SEED, default=0)
    d.add_argument("--workers", type=_num("--workers", 1, 64, integer=True),
                   help="video-rendering processes (default: 2, or 1 on a single core)")
    d.add_argument("scenarios", nargs="*")
    d.set_defaults(fn=_cmd_demo)

    e = sub.add_parser("eval", help="randomised evaluation of a scenario against baselines")
    e.add_argument("scenario")
    e.add_argument("--trials", type=_num("--trials", 1, 10**6, integer=True), default=20)
    e.add_argument("--seed", type=_SEED, default=0)
    e.add_argument("--out", help="output folder (default runs/eval-SCENARIO)")
    e.add_argument("--methods", help="comma-separated subset of strip,plan,potential (default all)")
    e.add_argument("--duration", type=_DURATION, help="simulated seconds per trial (default: the "
                                                   "scenario's eval duration)")
    e.add_argument("--workers", type=_num("--workers", 1, 1024, integer=True), default=1,
                   help="trials at a time: local processes, or CPUs of a local Ray (default 1)")
    e.add_argument("--ray", metavar="ADDRESS",
                   help="run the trials as Ray tasks: 'local' (start Ray here), 'auto' (the "
                        "running cluster) or a cluster address (pip install 'opspace[ray]')")
    e.add_argument("--resume", action="store_true",
                   help="keep the trials already in the output folder, run only the others")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.set_defaults(fn=_cmd_eval)

    from opspace.faults import FAULTS

    fl = sub.add_parser("faults", help="fault campaign: each fault kind in a short run, a table "
                                       "fault | figure | verdict (faults.md, faults.json)")
    fl.add_argument("--out", default="runs/faults", help="output folder (default runs/faults)")
    fl.add_argument("--only", action="append", choices=list(FAULTS),
                    help="run only these groups of faults (repeatable; default all)")
    fl.set_defaults(fn=_cmd_faults)

    from opspace.soak import SOAKS

    sk = sub.add_parser("soak", help="long runs looking for drift: figures and memory per "
                                     "simulated minute, the log's hash (soak-NAME.json, .md)")
    sk.add_argument("names", nargs="*", metavar="NAME",
                    help=f"soaks to run: {', '.join(SOAKS)} (default all)")
    sk.add_argument("--minutes", type=_num("--minutes", 0.0, 1e4, lo_open=True), default=10.0,
                    help="simulated minutes (default 10)")
    sk.add_argument("--window", type=_num("--window (s)", 0.0, 1e6, lo_open=True), default=60.0,
                    help="simulated seconds per window of the table (default 60)")
    sk.add_argument("--rate-hz", type=_num("--rate-hz", 0.0, 1000.0, lo_open=True), default=20.0,
                    help="carry: the decentralized bus's rate (default 20 Hz)")
    sk.add_argument("--latency", type=_num("--latency (s)", 0.0, 10.0), default=0.010,
                    help="carry: the bus's latency (default 0.010 s)")
    sk.add_argument("--repeat", type=_num("--repeat", 1, 100, integer=True), default=2,
                    help="runs of each soak with the same seed, their log hashes compared "
                         "(default 2)")
    sk.add_argument("--seed", type=_SEED, default=0)
    sk.add_argument("--out", default="runs/soak", help="output folder (default runs/soak)")
    sk.add_argument("--quiet", action="store_true", help="no line per window")
    sk.set_defaults(fn=_cmd_soak)

    w = sub.add_parser("view", help="live browser viewer of a scenario, or replay of a run folder")
    w.add_argument("target", help="a scenario name or a run folder")
    w.add_argument("--host", default="127.0.0.1")
    w.add_argument("--port", type=_num("--port", 1, 65535, integer=True), default=8080)
    w.add_argument("--seed", type=_SEED, default=0)
    w.add_argument("--duration", type=_DURATION, help="stop after this many simulated seconds")
    w.add_argument("--option", "-o", action="append", metavar="KEY=VALUE",
                   help="scenario option, e.g. -o task=manipulation")
    w.set_defaults(fn=_cmd_view)

    b = sub.add_parser("bench", help="benchmarks, as ratios to baselines measured in the same run")
    b.add_argument("--quick", action="store_true", help="fewer repetitions")
    b.add_argument("--out", help="also write the results as JSON")
    b.add_argument("--suite", action="append", choices=["core", "strips", "cooperation", "humanoid", "envs"],
                   help="run only these suites (repeatable; default all)")
    b.set_defaults(fn=_cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    """Run ``opspace ARGV``; returns the exit code (2, with one line on stderr, for bad input)."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as e:  # argparse: --help (0) or a bad argument (2, its one-line error)
        return int(e.code or 0)
    try:
        return args.fn(args)
    except OpspaceError as e:
        print(f"opspace: error: {type(e).__name__}: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # a run writes what it simulated first (scenarios.run)
        print("opspace: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
