"""From a finished run folder to things a person looks at: plots, video, HTML report, index.

A run folder (docs/architecture.md) holds ``scene.xml``, ``log.npz``, ``metrics.json`` and
``meta.json``.  This package reads only those files; it never re-simulates::

    from opspace.report import build_report, write_index
    build_report("runs/door")          # plots + thumbnail + video.mp4 + report.html
    write_index("runs")                # runs/index.html linking every report

Rendering needs no display: importing ``opspace`` (which this package does first) sets
``MUJOCO_GL=egl`` if it is unset; export ``MUJOCO_GL`` yourself to choose another backend.
"""

from __future__ import annotations

from opspace.report.html import (
    build_report,
    format_value,
    read_meta,
    read_metrics,
    unit_of,
    write_index,
    write_report,
)
from opspace.report.plots import make_plots, plot_spec, plot_timeseries, plot_xy
from opspace.report.video import (
    Replayer,
    default_camera,
    frame_indices,
    load_run,
    render_frame,
    render_video,
    video_frames,
)

__all__ = [
    "build_report",
    "write_report",
    "write_index",
    "read_meta",
    "read_metrics",
    "unit_of",
    "format_value",
    "make_plots",
    "plot_spec",
    "plot_timeseries",
    "plot_xy",
    "render_video",
    "render_frame",
    "video_frames",
    "Replayer",
    "default_camera",
    "frame_indices",
    "load_run",
]
