"""Videos of several run folders rendered at once, one worker process each, with one progress bar.

``opspace demo`` simulates the scenarios one after another in its own process; each finished run
folder goes to a :class:`VideoPool`, whose workers replay it into ``video.mp4`` (and rewrite its
``report.html`` to show it) while the next scenario simulates::

    with VideoPool(workers=2, expected_frames=5000) as pool:
        for name in names:
            run(name)                    # the run folder, without its video
            pool.submit(root / name)
    # leaving the block waits for every video

While a simulation runs, it and the workers share the cores (its wall-clock real-time factor
drops; ``realtime_factor_cpu``, its thread's CPU time, does not); once the simulations are done
the workers have both cores.  (Lowering the workers' priority would keep the simulation's wall
clock, but on a machine shared with other work it starves the videos.)  Each worker draws with a
single-threaded llvmpipe (``LP_NUM_THREADS=1``): the processes, not the rasteriser's threads,
share the cores.  Workers are started with ``spawn`` (a fork would inherit the parent's OpenGL
state).

The bar counts frames of every video submitted or announced (``expected_frames``, replaced by
the exact count of each video as it is submitted) and shows the rate and the time left.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import threading
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path

from tqdm import tqdm

from opspace.errors import ConfigError

__all__ = ["VideoPool"]

_progress = None  # in a worker: the queue its frame counts go to


def _init_worker(progress) -> None:
    global _progress
    _progress = progress
    os.environ.setdefault("LP_NUM_THREADS", "1")  # read when the first GL context is made


def _render(run_dir: str, kw: dict) -> str:
    """In a worker: ``video.mp4`` of ``run_dir`` (frames counted into the progress queue in
    batches), then its ``report.html`` again, now with the video."""
    from opspace.report.html import write_report
    from opspace.report.video import render_video

    pending = 0

    def count(n: int) -> None:
        nonlocal pending
        pending += n
        if pending >= 10:
            _progress.put(pending)
            pending = 0

    path = render_video(run_dir, progress=count, **kw)
    if pending:
        _progress.put(pending)
    write_report(run_dir)
    return str(path)


class VideoPool:
    """Render the videos of run folders in ``workers`` processes (see the module docstring).

    ``expected_frames``: frames of the videos not yet submitted (for the bar's total and time
    left; 0 if unknown).  ``progress``: show the bar.  :meth:`submit` returns the video's future;
    :meth:`close` (or leaving the ``with`` block) waits for all and re-raises a worker's error.
    """

    def __init__(self, workers: int = 2, *, expected_frames: int = 0, progress: bool = True):
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ConfigError(f"workers must be an integer >= 1, got {workers!r}")
        ctx = mp.get_context("spawn")
        self._queue = ctx.Queue()
        self._pool = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker,
                                         initargs=(self._queue,))
        self._expected = max(0, int(expected_frames))
        self._exact = 0
        self.frames_done = 0  # frames the workers have written, over every video
        self.futures: list[Future] = []
        self.bar = tqdm(total=self._expected, desc="videos", unit="frame", disable=not progress,
                        mininterval=0.5, dynamic_ncols=True)
        self._stop = threading.Event()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        while not self._stop.is_set() or not self._queue.empty():
            try:
                n = self._queue.get(timeout=0.2)
            except queue.Empty:
                continue
            self.frames_done += n
            self.bar.update(n)

    def submit(self, run_dir, *, announced: int = 0, **overrides) -> Future:
        """Render ``run_dir``'s video (options: :func:`opspace.report.html.video_options`);
        ``announced``: the frames this video had in ``expected_frames``, now replaced by its
        exact count."""
        from opspace.report.html import video_options
        from opspace.report.video import video_frames

        kw = video_options(run_dir, **overrides)
        n = video_frames(run_dir, **{k: kw[k] for k in ("fps", "max_seconds", "speed") if k in kw})
        self._expected = max(0, self._expected - int(announced))
        self._exact += n
        self.bar.total = self._exact + self._expected
        self.bar.refresh()
        fut = self._pool.submit(_render, str(Path(run_dir)), kw)
        self.futures.append(fut)
        return fut

    def close(self) -> list[Path]:
        """Wait for every video; returns their paths (a worker's exception is raised here)."""
        try:
            paths = [Path(f.result()) for f in self.futures]
        finally:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._stop.set()
            self._reader.join(5)
            self._queue.close()
            self._queue.join_thread()
            self.bar.close()
        return paths

    def __enter__(self) -> VideoPool:
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is not None:  # the caller failed (or Ctrl-C): drop the videos not started
            for f in self.futures:
                f.cancel()
            self.futures = [f for f in self.futures if not f.cancelled()]
        self.close()
