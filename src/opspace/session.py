"""One shape for every scenario run: a :class:`Session` steps one servo period at a time.

Every scenario of :mod:`opspace.scenarios` builds one with ``scenarios.session(name, cfg)``
(the module's ``session(cfg)``); the batch run (``opspace run``: :func:`servo_loop` then
:func:`~opspace.scenarios._run.finish_run`), the live viewer (``opspace view``), the randomised
evaluation (``opspace eval``) and any outer loop (a Gymnasium environment, a parallel worker)
drive it the same way::

    s = scenarios.session("reach", RunConfig(out=..., seed=0))
    for _ in range(steps):
        s.step()                 # sense, control, apply torques, plant.step(): s.dt seconds
        sample = s.record()      # what this period logged (name → value, SI units)
    m = s.metrics()              # the run's metrics so far (those of metrics.json)

A session is a plain object; nothing registers it.  It owns its plant, controller and log, and
its clock: ``dt`` (s), the simulated time one :meth:`Session.step` advances (the plant's
timestep, 1 ms for every scenario here).  Determinism: the same scenario, options and seed give
the same samples.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Protocol, runtime_checkable

from tqdm import tqdm

__all__ = ["Session", "LoopTime", "servo_loop", "interruptible", "interrupted"]


@runtime_checkable
class Session(Protocol):
    """A scenario run, one servo period at a time (see the module docstring)."""

    dt: float
    """Simulated seconds one :meth:`step` advances (s)."""

    def step(self) -> None:
        """One servo period: move the world, read the robot's sensors, compute and apply its
        torques, log, then step the plant once."""

    def record(self) -> dict:
        """The sample the last :meth:`step` logged: channel name → value (float or array, SI
        units); empty before the first step."""

    def metrics(self) -> dict:
        """The run's metrics from its log so far (name → number, bool or str)."""


class LoopTime(float):
    """The wall time (s) of a servo loop, with ``cpu_s`` — the CPU time of the thread that ran
    it — and ``sim_s``, the simulated time it covered.

    ``sim_s / wall`` is the real-time factor; ``sim_s / cpu_s`` the real-time factor on one core,
    which a shared, loaded machine does not distort.  A float (the wall time), so it goes
    wherever a wall time went; :func:`~opspace.scenarios._run.finish_run` turns it into the
    ``realtime_factor`` metrics.
    """

    cpu_s: float
    sim_s: float

    def __new__(cls, wall_s: float, cpu_s: float, sim_s: float):
        t = super().__new__(cls, wall_s)
        t.cpu_s, t.sim_s = float(cpu_s), float(sim_s)
        return t

    def __reduce__(self):  # picklable (worker processes return their loop times)
        return LoopTime, (float(self), self.cpu_s, self.sim_s)


class _Run:
    """The state of an :func:`interruptible` block (one per process: Ctrl-C is one per process)."""

    armed = False
    interrupted = False


@contextmanager
def interruptible() -> Iterator[type[_Run]]:
    """A scenario run that Ctrl-C ends cleanly (:func:`opspace.scenarios.run` wraps each run in
    one): inside the block a KeyboardInterrupt during :func:`servo_loop` ends that loop after the
    steps done so far, later loops of the run do no step, and the run goes on to write what was
    simulated (``"status": "interrupted"`` in its metrics); on leaving the block the
    KeyboardInterrupt is raised again, so the caller still sees the interruption."""
    _Run.armed, _Run.interrupted = True, False
    try:
        yield _Run
    finally:
        was = _Run.interrupted
        _Run.armed = _Run.interrupted = False
    if was:
        raise KeyboardInterrupt


def interrupted() -> bool:
    """True when the current :func:`interruptible` run was interrupted (Ctrl-C)."""
    return _Run.interrupted


def servo_loop(session: Session, steps: int, *, progress: bool = True,
               label: str = "") -> LoopTime:
    """Step ``session`` ``steps`` times; returns the loop's wall, CPU and simulated time.

    A progress bar appears for loops lasting more than a second. Inside :func:`interruptible`, a
    KeyboardInterrupt stops the loop: its ``sim_s`` is then the time of the steps done."""
    t0, c0 = time.perf_counter(), time.thread_time()
    bar = tqdm(total=steps, desc=label, unit="step", delay=1.0, disable=not progress,
               mininterval=0.5, leave=False)
    chunk = max(1, steps // 200)
    step = session.step
    done = 0
    try:
        if not _Run.interrupted:
            for i in range(steps):
                step()
                done = i + 1
                if done % chunk == 0:
                    bar.update(chunk)
    except KeyboardInterrupt:
        if not _Run.armed:
            raise
        _Run.interrupted = True
    finally:
        bar.close()
    return LoopTime(time.perf_counter() - t0, time.thread_time() - c0, done * session.dt)
