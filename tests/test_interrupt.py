"""Interrupted runs: Ctrl-C (KeyboardInterrupt) mid-run writes what was simulated so far with
``"status": "interrupted"``; a normal run says ``"completed"``; a run folder never holds an
earlier run's files as if they were this run's."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from opspace import scenarios
from opspace.errors import ConfigError
from opspace.scenarios import RunConfig


def _raise_at(monkeypatch, cls, n: int) -> None:
    """``cls.step`` raises KeyboardInterrupt on its ``n``-th call (counted over every instance),
    as Ctrl-C arriving during that step would."""
    inner, calls = cls.step, [0]

    def step(self):
        calls[0] += 1
        if calls[0] == n:
            raise KeyboardInterrupt
        return inner(self)

    monkeypatch.setattr(cls, step.__name__, step)


def _metrics(out: Path) -> dict:
    return json.loads((out / "metrics.json").read_text())


def test_interrupted_reach_writes_the_steps_done_and_says_so(tmp_path, monkeypatch):
    """A full 0.6 s run, then the same seed interrupted at step 301 in the same folder: the
    folder then holds 300 steps whose log is the first 300 steps of the full run (determinism),
    metrics of those 300 steps with status "interrupted", and none of the full run's files."""
    from opspace.scenarios.reach import ReachSession

    out = tmp_path / "reach"
    full = scenarios.run("reach", RunConfig(out=out, duration=0.6, progress=False, video=False,
                                             report=False))
    assert full["status"] == "completed" and _metrics(out)["status"] == "completed"
    full_log = dict(np.load(out / "log.npz"))
    (out / "note.txt").write_text("mine")  # not a run file: stays
    _raise_at(monkeypatch, ReachSession, 301)
    t0 = time.time_ns()
    with pytest.raises(KeyboardInterrupt):
        scenarios.run("reach", RunConfig(out=out, duration=0.6, progress=False, video=False))
    m = _metrics(out)
    assert m["status"] == "interrupted"
    assert m["duration_s"] == pytest.approx(0.300)
    log = dict(np.load(out / "log.npz"))
    assert len(log["time"]) == 300
    for k in ("time", "qpos", "qvel", "ctrl"):
        np.testing.assert_array_equal(log[k], full_log[k][:300], err_msg=k)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["parameters"]["duration_s"] == pytest.approx(0.300)
    assert (out / "note.txt").read_text() == "mine"
    # every file but note.txt was written by the interrupted run (none is left from the full one)
    left = [f.name for f in out.iterdir() if f.name != "note.txt" and f.stat().st_mtime_ns < t0]
    assert left == []
    assert {"scene.xml", "log.npz", "log.mcap", "meta.json", "report.html"} <= \
        {f.name for f in out.iterdir()}


def test_interruption_outside_the_servo_loop_leaves_a_status_only_folder(tmp_path, monkeypatch):
    """Ctrl-C before the servo loop (while building the scene): the earlier run's files are gone
    and metrics.json says "interrupted" (nothing else: nothing was simulated)."""
    from opspace.scenarios import reach

    out = tmp_path / "reach"
    scenarios.run("reach", RunConfig(out=out, duration=0.05, progress=False, report=False))

    def session(cfg):
        raise KeyboardInterrupt

    monkeypatch.setattr(reach, "session", session)
    with pytest.raises(KeyboardInterrupt):
        scenarios.run("reach", RunConfig(out=out, duration=0.05, progress=False, video=False))
    assert _metrics(out) == {"scenario": "reach", "status": "interrupted"}
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json"]


def test_a_run_that_fails_says_so(tmp_path):
    """A run that raises (here carry's own duration check) leaves status "failed", not
    "running" or an earlier run's metrics."""
    out = tmp_path / "carry"
    out.mkdir()
    (out / "metrics.json").write_text('{"status": "completed", "object_pos_rms_m": 0.001}')
    with pytest.raises(ConfigError, match="duration"):
        scenarios.run("carry", RunConfig(out=out, duration=0.3, progress=False, video=False))
    assert _metrics(out) == {"scenario": "carry", "status": "failed"}


def test_interrupted_carry_reports_the_variants_it_ran(tmp_path, monkeypatch):
    """carry runs its variants one after the other: Ctrl-C in the second one's step 151 stops
    it there (its metrics cover 0.15 s), the third does no step; the folder holds the headline
    (first) variant's full log and status "interrupted"."""
    from opspace.cooperation.runner import TeamSession

    out = tmp_path / "carry"
    opts = {"variants": "decentralized_100hz_10ms,decentralized_1000hz_0ms,centralized",
            "jobs": "1"}
    _raise_at(monkeypatch, TeamSession, 700 + 151)
    with pytest.raises(KeyboardInterrupt):
        scenarios.run("carry", RunConfig(out=out, duration=0.7, progress=False, report=False,
                                         options=opts))
    m = _metrics(out)
    assert m["status"] == "interrupted"
    assert m["duration_s"] == pytest.approx(0.7)
    assert len(np.load(out / "log.npz")["time"]) == 700
    assert set(m["variants"]) == set(opts["variants"].split(","))
    assert m["variants"]["decentralized_1000hz_0ms"]["duration_s"] == pytest.approx(0.150)
    assert m["variants"]["centralized"]["duration_s"] == 0.0


def _default_sigint():
    """In the child before it runs Python: SIGINT back to its default action, as at a terminal.
    A child inherits SIGINT ignored from a parent that ignores it, and Python then installs no
    KeyboardInterrupt handler: a non-interactive shell (job control off) starts a ``cmd &``
    with SIGINT and SIGQUIT ignored, as POSIX asks (``bash -c 'python3 -c "import signal;
    print(signal.getsignal(signal.SIGINT))" & wait'`` prints 1, SIG_IGN; with ``set -m`` the
    default handler).  So ``make test`` run as such a background job ran this child to
    completion after the signal, on one fresh-clone CI run."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_on_the_command_line(tmp_path):
    """``opspace run reach`` sent SIGINT once its servo loop runs (its progress bar shows) exits
    130 with the steps done written and status "interrupted" (a real signal, a real process)."""
    out = tmp_path / "r"
    p = subprocess.Popen([sys.executable, "-m", "opspace.cli", "run", "reach", "--out", str(out),
                          "--duration", "60", "--no-video"], stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, preexec_fn=_default_sigint)
    err = bytearray()

    def read():
        while chunk := os.read(p.stderr.fileno(), 256):
            err.extend(chunk)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    deadline = time.monotonic() + 120
    while b"step" not in err and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)  # the bar appears after 1 s of stepping
    p.send_signal(signal.SIGINT)
    p.wait(timeout=120)
    reader.join(timeout=10)
    assert p.returncode == 130, err.decode(errors="replace")[-2000:]
    assert b"Traceback" not in err
    m = _metrics(out)
    assert m["status"] == "interrupted"
    n = len(np.load(out / "log.npz")["time"])
    assert 0 < n < 60000 and m["duration_s"] == pytest.approx(n * 0.001)
