"""``opspace`` command line: list, run, replay, demo, bench."""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from opspace.errors import ConfigError, OpspaceError


def _cmd_list(args) -> int:
    from opspace import scenarios

    for name in scenarios.names():
        mod = scenarios.get(name)
        first = re.split(r"\.\s+(?=[A-Z])", mod.DESCRIPTION.strip(), maxsplit=1)[0].rstrip(".")
        print(f"{name:<14} {first}.")
    return 0


def _cmd_run(args) -> int:
    from opspace import scenarios

    out = Path(args.out) if args.out else Path("runs") / args.scenario
    options = dict(kv.split("=", 1) for kv in args.option or [])
    if args.bus is not None:  # --bus X is -o bus=X (the cooperation scenarios' option)
        if options.get("bus", args.bus) != args.bus:
            raise ConfigError(f"--bus {args.bus} contradicts -o bus={options['bus']}")
        options["bus"] = args.bus
    cfg = scenarios.RunConfig(out=out, seed=args.seed, duration=args.duration,
                              progress=not args.quiet, video=not args.no_video, options=options)
    metrics = scenarios.run(args.scenario, cfg)
    print(json.dumps(metrics, indent=2, sort_keys=True))
    print(f"report: {(out / 'report.html').resolve()}")
    return 0


def _cmd_replay(args) -> int:
    from opspace.report import render_video

    path = render_video(Path(args.dir), out=args.out)
    print(f"video: {path.resolve()}")
    return 0


def _cmd_demo(args) -> int:
    from opspace import scenarios
    from opspace.report import write_index

    root = Path(args.out)
    names = args.scenarios or scenarios.names()
    for name in names:
        print(f"== {name}", flush=True)
        cfg = scenarios.RunConfig(out=root / name, seed=args.seed, progress=True)
        scenarios.run(name, cfg)
    index = write_index(root)
    print(f"index: {index.resolve()}")
    return 0


def _cmd_eval(args) -> int:
    from opspace.strips.evaluation import main as eval_main

    return eval_main(args)


def _cmd_view(args) -> int:
    from opspace.viewer import main as view_main

    return view_main(args)


def _cmd_bench(args) -> int:
    from opspace.bench import SUITES
    from opspace.bench import main as bench_main

    return bench_main(quick=args.quick, out=args.out, suites=tuple(args.suite or SUITES))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="opspace", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    sub.add_parser("list", help="list the scenarios").set_defaults(fn=_cmd_list)

    r = sub.add_parser("run", help="run a scenario and write its run folder")
    r.add_argument("scenario")
    r.add_argument("--out", help="run folder (default runs/SCENARIO)")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--duration", type=float, help="simulated seconds (default: the scenario's)")
    r.add_argument("--option", "-o", action="append", metavar="KEY=VALUE",
                   help="scenario option, e.g. -o bus=zenoh")
    r.add_argument("--bus", choices=["inprocess", "zenoh"],
                   help="cooperation scenarios: the robots' bus (= -o bus=…); zenoh runs each "
                        "robot controller in its own process")
    r.add_argument("--no-video", action="store_true", help="skip the MP4")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(fn=_cmd_run)

    rp = sub.add_parser("replay", help="render a run folder's log.npz into a video (no simulation)")
    rp.add_argument("dir")
    rp.add_argument("--out", help="output MP4 (default DIR/video.mp4)")
    rp.set_defaults(fn=_cmd_replay)

    d = sub.add_parser("demo", help="run every scenario and write an index page")
    d.add_argument("--out", default="runs")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("scenarios", nargs="*")
    d.set_defaults(fn=_cmd_demo)

    e = sub.add_parser("eval", help="randomised evaluation of a scenario against baselines")
    e.add_argument("scenario")
    e.add_argument("--trials", type=int, default=20)
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--out", help="output folder (default runs/eval-SCENARIO)")
    e.add_argument("--methods", help="comma-separated subset of strip,plan,potential (default all)")
    e.set_defaults(fn=_cmd_eval)

    w = sub.add_parser("view", help="live browser viewer of a scenario, or replay of a run folder")
    w.add_argument("target", help="a scenario name or a run folder")
    w.add_argument("--host", default="127.0.0.1")
    w.add_argument("--port", type=int, default=8080)
    w.add_argument("--seed", type=int, default=0)
    w.add_argument("--duration", type=float, help="stop after this many simulated seconds")
    w.add_argument("--option", "-o", action="append", metavar="KEY=VALUE",
                   help="scenario option, e.g. -o task=manipulation")
    w.set_defaults(fn=_cmd_view)

    b = sub.add_parser("bench", help="benchmarks, as ratios to baselines measured in the same run")
    b.add_argument("--quick", action="store_true", help="fewer repetitions")
    b.add_argument("--out", help="also write the results as JSON")
    b.add_argument("--suite", action="append", choices=["core", "strips", "cooperation", "humanoid"],
                   help="run only these suites (repeatable; default all)")
    b.set_defaults(fn=_cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.fn(args)
    except OpspaceError as e:
        print(f"opspace: error: {type(e).__name__}: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
