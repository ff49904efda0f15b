"""Does ``opspace view SCENARIO`` keep real time with a browser attached on one core?

The viewer (``opspace view``, a subprocess) and a headless Chromium showing its page both run on
one CPU core (``--core``); with ``--busy`` another process spins on every other core, as "another
job" would.  After ``--seconds`` of simulated time the viewer pauses (its ``--duration``) and
the page's own clock panel is read: simulated seconds played, wall seconds, their ratio
(``played_realtime``), and the viewer's real-time verdict over its last window (``Real time
kept`` / ``NOT real time``).  Prints one JSON line.

Load-independent figures (a loaded machine distorts the real-time ratio, not these): the
simulation thread's CPU seconds per simulated second (``sim_cpu_per_sim_s``, from the page's
"busy" figure), the viewer process's (every thread: simulation, viser's sending) and the browser
process tree's CPU seconds per wall second of play (``viewer_cpu_per_s``, ``browser_cpu_per_s``,
from ``/proc``, between the first poll that shows the simulation playing and the last), and the
browser's over 3 s after the viewer paused (``browser_cpu_per_s_paused``: nothing arriving).

    python benchmarks/bench_viewer.py --scenario avoid --seconds 20 --busy

Needs Debian's chromium and the playwright package (as the browser tests do).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time

CHROMIUM = os.environ.get("OPSPACE_CHROMIUM", "/usr/bin/chromium")
CHROME_ARGS = ["--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
               "--enable-unsafe-swiftshader", "--disable-dev-shm-usage"]
PLAYED = r"played: (\d+\.\d+) s simulated in (\d+\.\d+) s \((\d+\.\d+)× real time"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cpu_s(pid: int) -> float:
    """user + system CPU seconds of process ``pid`` (all its threads), from /proc."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _descendants(pid: int) -> list[int]:
    """Every live process whose ancestry includes ``pid`` (from /proc)."""
    parent = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    parent[int(d)] = int(f.read().rsplit(")", 1)[1].split()[1])
            except OSError:
                continue
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        kids = [c for c, pp in parent.items() if pp == p]
        out += kids
        todo += kids
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="avoid")
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds to play")
    ap.add_argument("--core", type=int, default=0, help="the core of the viewer and the browser")
    ap.add_argument("--busy", action="store_true", help="spin a process on every other core")
    args = ap.parse_args()

    from playwright.sync_api import sync_playwright

    others = sorted(os.sched_getaffinity(0) - {args.core})
    spinners = []
    if args.busy:
        for c in others:
            spin = f"import os\nos.sched_setaffinity(0, {{{c}}})\nwhile True: pass"
            p = subprocess.Popen([sys.executable, "-c", spin])
            spinners.append(p)
    os.sched_setaffinity(0, {args.core})  # the viewer and the browser inherit it
    port = _free_port()
    viewer = subprocess.Popen(
        [sys.executable, "-m", "opspace.cli", "view", args.scenario, "--port", str(port),
         "--duration", str(args.seconds)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    ready = threading.Event()

    def read():
        for line in viewer.stdout:
            lines.append(line)
            if line.startswith("opspace view:"):
                ready.set()
        ready.set()

    threading.Thread(target=read, daemon=True).start()
    try:
        if not ready.wait(300):
            raise SystemExit("the viewer did not start:\n" + "".join(lines[-20:]))
        with sync_playwright() as pw, tempfile.TemporaryDirectory() as profile:
            ctx = pw.chromium.launch_persistent_context(
                profile, executable_path=CHROMIUM, headless=True, args=CHROME_ARGS,
                viewport={"width": 1280, "height": 800})
            page = ctx.pages[0] if ctx.pages else ctx.new_page()
            page.goto(f"http://127.0.0.1:{port}/")
            end = time.time() + 30 * args.seconds + 120
            text = ""
            t0 = t1 = None  # (wall, browser CPU, viewer CPU) at the first / last poll of play

            def browser_cpu() -> float:
                return sum(_cpu_s(p) for p in _descendants(os.getpid()) if p != viewer.pid)

            while time.time() < end:
                text = page.inner_text("body", timeout=120_000)  # a page drawing its first frame
                sample = (time.perf_counter(), browser_cpu(), _cpu_s(viewer.pid))
                if t0 is None and re.search(r"t = (?!0\.000)\d+\.\d+ s\*?\*? · playing", text):
                    t0 = sample
                if "paused at --duration" in text or "finished" in text:
                    break
                t1 = sample
                time.sleep(1.0)
            # the page with nothing arriving (paused): what the browser spends on its own
            p0 = (time.perf_counter(), browser_cpu())
            time.sleep(3.0)
            idle = (browser_cpu() - p0[1]) / (time.perf_counter() - p0[0])
            ctx.close()
        m = re.search(PLAYED, text)
        verdict = re.search(r"(Real time kept|NOT real time)[^\n]*", text)
        busy = re.search(r"simulation thread busy (\d+) %", text)
        behind = re.search(r"behind real time by (\d+\.\d+) s", text)
        if t0 is None or t1 is None or t1[0] <= t0[0]:
            t0 = t1 = None
        span = t1[0] - t0[0] if t0 is not None else math.nan
        print(json.dumps({
            "scenario": args.scenario, "core": args.core, "busy_other_cores": bool(args.busy),
            "load_average_1min": os.getloadavg()[0],
            "simulated_s": float(m.group(1)) if m else None,
            "wall_s": float(m.group(2)) if m else None,
            "played_realtime": float(m.group(3)) if m else None,
            "verdict": verdict.group(0) if verdict else None,
            "behind_s": float(behind.group(1)) if behind else None,
            "sim_cpu_per_sim_s": (float(busy.group(1)) / 100 * float(m.group(2)) / float(m.group(1))
                                  if m and busy else None),
            "viewer_cpu_per_s": (t1[2] - t0[2]) / span if t0 is not None else None,
            "browser_cpu_per_s": (t1[1] - t0[1]) / span if t0 is not None else None,
            "browser_cpu_per_s_paused": idle,
            "stdout_not_real_time_lines": sum("NOT real time" in ln for ln in lines),
            "stdout": [ln.strip() for ln in lines if ln.startswith("opspace view:")]}))
        return 0 if m else 1
    finally:
        viewer.terminate()
        viewer.wait(15)
        for p in spinners:
            p.kill()


if __name__ == "__main__":
    sys.exit(main())
