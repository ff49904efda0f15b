"""Live browser viewer: ``opspace view SCENARIO`` (live) and ``opspace view DIR`` (replay).

``opspace view avoid`` starts a viser server on 127.0.0.1 (``--port``, default 8080; the URL is
printed) and runs the scenario live in the browser: the robots and obstacles of the MJCF, the
elastic strip's configurations with their translucent hull spheres and the tunnel, task frames
and force arrows, gizmos to drag platform 2, obstacles and people (or, in ``reach``, the effector
goal), play / pause / step / speed, live plots (task error, clearance, forces), and buttons that
save a ``.viser`` recording and a self-contained HTML page.  The simulation starts when the first
browser has drawn the scene (its page load and WebGL start-up are not counted as lag) and is
paced to real time; when the computer cannot keep up (simulated / wall seconds over the last 4 s
of play below 0.9, the first 2 s of play left out; kept again at 0.95) the side panel says so
in a warning line and stdout gets a line with the measured ratio; the panel also shows how far
behind real time it is and what it achieved since play started (simulated / wall seconds, how
busy the simulation thread was).
Live: ``reach``, ``avoid`` (``-o task=manipulation``: the obstacle variant), ``avoid-person``,
``avoid-many``.

``opspace view runs/reach`` replays a finished run folder (``scene.xml`` + ``log.npz``) with a
time slider; a scenario that has no live mode yet is simulated headless first, then replayed.

A scenario opts into live mode by defining ``live(cfg) -> LiveSession``: see
:mod:`opspace.viewer.live` for the protocol.  ``viser`` is imported only when a viewer starts.
"""

from __future__ import annotations

import signal
import sys
import threading
from pathlib import Path

from opspace.viewer.live import (
    Arrows,
    Draggable,
    FrameVisual,
    LiveSession,
    PlotGroup,
    Polyline,
    Spheres,
    StripVisual,
    Visuals,
)

__all__ = [
    "main",
    "serve",
    "start",
    "LiveSession",
    "Visuals",
    "StripVisual",
    "Spheres",
    "FrameVisual",
    "Arrows",
    "Polyline",
    "PlotGroup",
    "Draggable",
]


def start(target: str, *, host: str = "127.0.0.1", port: int = 8080, seed: int = 0,
          duration: float | None = None, out: str | Path | None = None,
          options: dict | None = None, log=print):
    """Build the viewer for ``target`` (scenario name, importable module, or run folder) and
    return it, serving but not yet running its loop (call ``.run()``; ``.stop()`` from another
    thread ends it).  ``options``: the scenario's ``-o KEY=VALUE`` switches."""
    from opspace.scenarios import RunConfig
    from opspace.viewer.app import LiveViewer, ReplayViewer
    from opspace.viewer.sessions import live_factory, scenario_module

    path = Path(target)
    if path.is_dir():
        return ReplayViewer(path, host=host, port=port)
    module = scenario_module(target)
    factory = live_factory(target, module)
    name = getattr(module, "NAME", target)
    out_dir = Path(out) if out else Path("runs") / f"view-{name}"
    if factory is None:
        cfg = RunConfig(out=out_dir, seed=seed, duration=duration, progress=True, video=False,
                        options=dict(options or {}))
        log(f"opspace view: {name} has no live mode yet; simulating it first "
            f"({duration or getattr(module, 'DURATION', '?')} s) into {out_dir}, then replaying it")
        module.run(cfg)
        return ReplayViewer(out_dir, host=host, port=port)
    cfg = RunConfig(out=out_dir, seed=seed, duration=duration, progress=False, video=False,
                    options=dict(options or {}))
    return LiveViewer(factory, cfg, host=host, port=port, duration=duration, out_dir=out_dir,
                      log=None if log is print else log)


def serve(target: str, **kwargs) -> int:
    """:func:`start` then run until Ctrl-C / SIGTERM; prints the URL first."""
    viewer = start(target, **kwargs)
    live = not hasattr(viewer, "rlog")
    print(f"opspace view: {'live:' if live else 'replay of'} {target} at {viewer.url}  "
          f"(Ctrl-C to stop){'; the simulation starts once a browser has drawn the scene' if live else ''}",
          flush=True)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *_: viewer.stop())
    try:
        viewer.run()
    except KeyboardInterrupt:
        pass
    return 0


def main(args) -> int:
    """Entry point of ``opspace view`` (args: target, host, port, seed, duration, option)."""
    options = dict(kv.split("=", 1) for kv in getattr(args, "option", None) or [])
    return serve(args.target, host=args.host, port=args.port, seed=args.seed,
                 duration=args.duration, out=getattr(args, "out", None), options=options)


if __name__ == "__main__":  # python -m opspace.viewer TARGET [PORT]
    import argparse

    p = argparse.ArgumentParser(prog="python -m opspace.viewer")
    p.add_argument("target")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8080)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float)
    sys.exit(main(p.parse_args()))
