"""Self-contained HTML pages for finished runs: one ``report.html`` per run, one ``index.html``.

``report.html`` embeds its plots and poster thumbnail as base64 ``data:`` URIs and its CSS
inline; the only relative reference is the MP4 beside it (``<video src="video.mp4">``) and plain
links to the run's raw files.  Nothing is fetched from the network.

``meta.json`` (written by the scenario) is read as::

    {"scenario": "door_opening",            # module / CLI name
     "title": "Opening a door",             # optional, default: scenario name
     "description": "A paragraph ...",      # blank lines separate paragraphs
     "parameters": {"seed": 0, "duration_s": 8.0, ...},
     "plots": [plot specs, see opspace.report.plots],
     "key_metrics": ["max_ee_err_m", ...],  # optional: shown in index.html
     "video": {"camera": "overview", "fps": 30, "speed": 1.0, "max_seconds": null}}  # optional

``metrics.json`` is a flat dict of numbers / bools / strings; the unit of each is read from the
key's suffix (``_m`` → m, ``_rad`` → rad, ``_n`` → N, ``_nm`` → N·m, ``_s`` → s, ``_ms`` → ms,
``_deg`` → °, ``_m_s`` → m/s, ``_rad_s`` → rad/s, ``_hz`` → Hz, ``_pct`` → %, … see
:data:`UNIT_SUFFIXES`).
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
import re
import warnings
from collections.abc import Mapping
from pathlib import Path
from urllib.parse import quote

import numpy as np

from opspace.errors import ConfigError, OpspaceError

__all__ = [
    "UNIT_SUFFIXES",
    "unit_of",
    "format_value",
    "first_sentence",
    "read_meta",
    "read_metrics",
    "write_report",
    "write_index",
    "build_report",
    "video_options",
]

REPORT_NAME = "report.html"
INDEX_NAME = "index.html"

#: Key suffix → unit, longest suffix wins (``settle_time_s`` → s, ``peak_speed_m_s`` → m/s).
UNIT_SUFFIXES: dict[str, str] = {
    "_m": "m",
    "_mm": "mm",
    "_cm": "cm",
    "_m2": "m²",
    "_rad": "rad",
    "_deg": "°",
    "_n": "N",
    "_nm": "N·m",
    "_n_m": "N·m",
    "_s": "s",
    "_ms": "ms",
    "_us": "µs",
    "_hz": "Hz",
    "_kg": "kg",
    "_kg_m2": "kg·m²",
    "_j": "J",
    "_w": "W",
    "_m_s": "m/s",
    "_mps": "m/s",
    "_m_s2": "m/s²",
    "_rad_s": "rad/s",
    "_rad_s2": "rad/s²",
    "_deg_s": "°/s",
    "_n_s": "N·s",
    "_pct": "%",
    "_percent": "%",
}


def unit_of(key: str) -> str:
    """Unit of a metric from its key suffix (case-insensitive); ``""`` if none matches."""
    k = key.lower()
    best = ""
    for suffix in UNIT_SUFFIXES:
        if k.endswith(suffix) and len(suffix) > len(best) and len(k) > len(suffix):
            best = suffix
    return UNIT_SUFFIXES.get(best, "")


def format_value(v) -> str:
    """Text of a metric value: bools ``true``/``false``, ints as is, floats to 6 significant
    digits (``0.012345``, ``600``, ``1.5e-07``), NaN ``NaN``, None ``—``, others as JSON."""
    if v is None:
        return "—"
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        if math.isnan(v):
            return "NaN"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return f"{float(v):.6g}"
    if isinstance(v, str):
        return v
    return json.dumps(v, default=str)


# --------------------------------------------------------------------------------------------
# Reading a run folder
# --------------------------------------------------------------------------------------------


def _read_json(path: Path) -> dict:
    if not path.is_file():
        return {}
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path} is not valid JSON: {exc}") from exc
    if not isinstance(obj, dict):
        raise ConfigError(f"{path} must hold a JSON object, got {type(obj).__name__}")
    return obj


def read_meta(run_dir: str | os.PathLike) -> dict:
    """``meta.json`` of a run (``{}`` if absent), checked for the types the report needs."""
    meta = _read_json(Path(run_dir) / "meta.json")
    for key, typ in (("parameters", dict), ("plots", list), ("key_metrics", list), ("video", dict)):
        if key in meta and not isinstance(meta[key], typ):
            raise ConfigError(f"meta.json '{key}' must be a {typ.__name__}")
    return meta


def _flatten(d: Mapping, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, Mapping):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def read_metrics(run_dir: str | os.PathLike) -> dict:
    """``metrics.json`` of a run (``{}`` if absent); nested dicts are flattened to ``a.b`` keys."""
    return _flatten(_read_json(Path(run_dir) / "metrics.json"))


def _b64(path: Path) -> str:
    return base64.b64encode(path.read_bytes()).decode("ascii")


def _png_uri(path: Path) -> str:
    return "data:image/png;base64," + _b64(path)


#: words that end in a full stop inside a sentence ("the paper's Fig. 6", "e.g. a door")
_ABBREVIATIONS = ("fig", "figs", "eq", "eqs", "sec", "ref", "refs", "e.g", "i.e", "cf", "vs",
                  "al", "approx", "resp", "no")
_SENTENCE_END = re.compile(r"[.!?](?=\s+[\"'(“]?[A-Z])")


def first_sentence(text: str) -> str:
    """The first sentence of ``text``, ending with its full stop (or ! / ?): a ``.`` ends a
    sentence when whitespace and an upper-case letter follow and the word before it is not one
    of :data:`_ABBREVIATIONS` ("Fig. 6/7" and "e.g. Khatib" do not end one; "20 N. The" does);
    a text of one sentence is returned whole, with a full stop added if it has none."""
    text = " ".join(str(text).split())
    for m in _SENTENCE_END.finditer(text):
        word = re.search(r"([\w.]*)$", text[:m.start()]).group(1).lower()
        if m.group() == "." and word in _ABBREVIATIONS:
            continue
        return text[:m.end()]
    return text if not text or text[-1] in ".!?" else text + "."


def _paragraphs(text: str) -> str:
    parts = [p.strip() for p in str(text).split("\n\n") if p.strip()]
    return "\n".join(f"<p>{html.escape(p)}</p>" for p in parts)


def _title(meta: Mapping, run_dir: Path) -> str:
    return str(meta.get("title") or meta.get("scenario") or run_dir.resolve().name)


def _value_cell(v) -> str:
    text = html.escape(format_value(v))
    if isinstance(v, (bool, np.bool_)):
        cls = "pass" if v else "fail"
        mark = "✔" if v else "✘"
        return f'<td class="num {cls}">{mark} {text}</td>'
    cls = "num" if isinstance(v, (int, float, np.number)) else "str"
    return f'<td class="{cls}">{text}</td>'


def _log_summary(run_dir: Path) -> tuple[str, float | None]:
    """HTML table of the arrays of log.npz and the run's duration [s] (None if unknown)."""
    path = run_dir / "log.npz"
    if not path.is_file():
        return "", None
    try:
        with np.load(path, allow_pickle=False) as npz:
            rows, duration = [], None
            for k in npz.files:
                a = npz[k]
                rows.append(
                    f"<tr><td><code>{html.escape(k)}</code></td>"
                    f"<td>{html.escape(str(tuple(a.shape)))}</td><td>{a.dtype}</td></tr>"
                )
                if k == "time" and a.size:
                    duration = float(a.reshape(-1)[-1] - a.reshape(-1)[0])
    except Exception as exc:  # unreadable log: say so in the page
        return f"<p class='note'>log.npz unreadable: {html.escape(str(exc))}</p>", None
    table = (
        "<table class='small'><thead><tr><th>array</th><th>shape</th><th>dtype</th></tr></thead>"
        f"<tbody>{''.join(rows)}</tbody></table>"
    )
    return table, duration


# --------------------------------------------------------------------------------------------
# Page style (inline; no external CSS / JS)
# --------------------------------------------------------------------------------------------

_CSS = """
:root { --fg:#1d232b; --muted:#5b6673; --line:#dde2e8; --bg:#ffffff; --panel:#f6f8fa;
        --accent:#0072B2; --pass:#1a7f37; --fail:#cf222e; }
* { box-sizing: border-box; }
body { margin:0; font:15px/1.5 system-ui,-apple-system,"Segoe UI",Roboto,Helvetica,Arial,sans-serif;
       color:var(--fg); background:var(--bg); }
main { max-width: 1100px; margin: 0 auto; padding: 24px 28px 48px; }
header { border-bottom: 1px solid var(--line); margin-bottom: 18px; }
h1 { font-size: 26px; margin: 0 0 4px; }
h2 { font-size: 18px; margin: 28px 0 10px; padding-bottom: 4px; border-bottom: 1px solid var(--line); }
.sub { color: var(--muted); margin: 0 0 14px; font-size: 14px; }
code { font: 13px/1.4 ui-monospace,SFMono-Regular,Menlo,Consolas,monospace; }
table { border-collapse: collapse; font-size: 14px; }
th, td { text-align: left; padding: 4px 14px 4px 8px; border-bottom: 1px solid var(--line); }
th { background: var(--panel); font-weight: 600; }
td.num { font-variant-numeric: tabular-nums; text-align: right; white-space: nowrap; }
td.unit { color: var(--muted); }
td.pass { color: var(--pass); font-weight: 600; }
td.fail { color: var(--fail); font-weight: 600; }
table.small { font-size: 13px; }
.media video, .media img { max-width: 100%; border: 1px solid var(--line); border-radius: 6px;
                           background: #000; }
.plots { display: grid; grid-template-columns: repeat(auto-fill, minmax(480px, 1fr)); gap: 16px; }
figure { margin: 0; padding: 10px; border: 1px solid var(--line); border-radius: 6px; background: #fff; }
figure img { width: 100%; height: auto; display: block; }
figcaption { color: var(--muted); font-size: 13px; margin-top: 4px; }
.note { color: var(--muted); font-style: italic; }
.cards { display: grid; grid-template-columns: repeat(auto-fill, minmax(300px, 1fr)); gap: 18px; }
.card { border: 1px solid var(--line); border-radius: 8px; overflow: hidden; background: #fff; }
.card a { color: inherit; text-decoration: none; }
.card img { width: 100%; display: block; background: #000; aspect-ratio: 16 / 9; object-fit: cover; }
.card .body { padding: 10px 12px 12px; }
.card h3 { margin: 0 0 2px; font-size: 16px; color: var(--accent); }
.card p { margin: 4px 0 8px; font-size: 13px; color: var(--muted); }
.card table { font-size: 12.5px; width: 100%; }
.card td { padding: 3px 5px 3px 4px; }
.badge { display: inline-block; padding: 0 7px; border-radius: 10px; font-size: 12px; color: #fff; }
.badge.pass { background: var(--pass); } .badge.fail { background: var(--fail); }
a { color: var(--accent); }
"""


def _page(title: str, body: str) -> str:
    return (
        "<!DOCTYPE html>\n<html lang='en'>\n<head>\n<meta charset='utf-8'>\n"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>\n"
        f"<title>{html.escape(title)}</title>\n<style>{_CSS}</style>\n</head>\n"
        f"<body>\n<main>\n{body}\n</main>\n</body>\n</html>\n"
    )


# --------------------------------------------------------------------------------------------
# report.html
# --------------------------------------------------------------------------------------------


def _thumbnail(run_dir: Path, make: bool, camera=None) -> Path | None:
    from opspace.report.video import THUMBNAIL_NAME, render_frame

    path = run_dir / THUMBNAIL_NAME
    if path.is_file() or not make:
        return path if path.is_file() else None
    if not ((run_dir / "scene.xml").is_file() and (run_dir / "log.npz").is_file()):
        return None
    try:
        kw = {"camera": camera} if camera is not None else {}
        return render_frame(run_dir, path, at_time=_midpoint(run_dir), **kw)
    except Exception as exc:  # e.g. no OpenGL on this machine: report without a picture
        warnings.warn(f"no thumbnail for {run_dir}: {exc}", RuntimeWarning, stacklevel=3)
        return None


def _plot_files(run_dir: Path, meta: Mapping, make: bool) -> list[tuple[Path, str]]:
    """(png, caption) of the plots of meta.json (drawn if missing), then any other PNG."""
    from opspace.report.plots import plot_spec
    from opspace.report.video import THUMBNAIL_NAME, load_log

    out: list[tuple[Path, str]] = []
    log = None
    for spec in meta.get("plots", []):
        if not isinstance(spec, Mapping) or not isinstance(spec.get("file"), str):
            raise ConfigError(f"meta.json plot spec without a 'file': {spec!r}")
        path = run_dir / spec["file"]
        if not path.is_file() and make:
            log = load_log(run_dir) if log is None else log
            plot_spec(log, spec, run_dir)
        if path.is_file():
            out.append((path, str(spec.get("title") or path.stem)))
    known = {p.name for p, _ in out} | {THUMBNAIL_NAME}
    for path in sorted(run_dir.glob("*.png")):
        if path.name not in known:
            out.append((path, path.stem.replace("_", " ")))
    return out


def write_report(
    run_dir: str | os.PathLike, *, make_plots: bool = True, thumbnail: bool = True
) -> Path:
    """Write ``run_dir/report.html`` and return its path.

    The page shows the title and description of ``meta.json``, the video (``video.mp4`` beside
    the page, poster inline) or else the thumbnail, ``metrics.json`` as a table with units from
    the key suffixes, every plot PNG inline (plots of ``meta.json`` first, drawn now if missing
    and ``make_plots``; then any other PNG of the folder), the parameters, and the arrays of
    ``log.npz``.  ``thumbnail``: render ``thumbnail.png`` if it is missing (needs OpenGL; if
    rendering fails the page is written without it and a RuntimeWarning is issued).
    """
    from opspace.report.video import VIDEO_NAME

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ConfigError(f"run folder {run_dir} does not exist")
    meta = read_meta(run_dir)
    metrics = read_metrics(run_dir)
    title = _title(meta, run_dir)
    video_cfg = meta.get("video", {})
    thumb = _thumbnail(run_dir, thumbnail, video_cfg.get("camera"))
    plots = _plot_files(run_dir, meta, make_plots)
    log_table, duration = _log_summary(run_dir)

    sub = []
    if meta.get("scenario"):
        sub.append(f"scenario <code>{html.escape(str(meta['scenario']))}</code>")
    sub.append(f"run <code>{html.escape(run_dir.resolve().name)}</code>")
    if duration is not None:
        sub.append(f"{duration:.3g} s simulated")
    parts = [f"<header><h1>{html.escape(title)}</h1><p class='sub'>{' · '.join(sub)}</p></header>"]
    if meta.get("description"):
        parts.append(f"<section class='desc'>{_paragraphs(meta['description'])}</section>")

    videos = [run_dir / VIDEO_NAME] if (run_dir / VIDEO_NAME).is_file() else sorted(run_dir.glob("*.mp4"))
    if videos:
        poster = f" poster='{_png_uri(thumb)}'" if thumb else ""
        src = quote(videos[0].name)
        parts.append(
            "<h2>Replay</h2><div class='media'>"
            f"<video controls preload='metadata' playsinline{poster} src='{src}'>"
            f"<a href='{src}'>{html.escape(videos[0].name)}</a></video></div>"
        )
    elif thumb:
        parts.append(
            f"<h2>Final state</h2><div class='media'><img alt='final state' src='{_png_uri(thumb)}'></div>"
        )

    parts.append("<h2>Metrics</h2>")
    if metrics:
        rows = "".join(
            f"<tr><td><code>{html.escape(k)}</code></td>{_value_cell(v)}"
            f"<td class='unit'>{html.escape(unit_of(k))}</td></tr>"
            for k, v in metrics.items()
        )
        parts.append(
            "<table class='metrics'><thead><tr><th>metric</th><th>value</th><th>unit</th></tr>"
            f"</thead><tbody>{rows}</tbody></table>"
        )
    else:
        parts.append("<p class='note'>No metrics.json in this run.</p>")

    if plots:
        figs = "".join(
            f"<figure><img alt='{html.escape(cap, quote=True)}' src='{_png_uri(p)}'>"
            f"<figcaption>{html.escape(cap)}</figcaption></figure>"
            for p, cap in plots
        )
        parts.append(f"<h2>Plots</h2><div class='plots'>{figs}</div>")

    params = meta.get("parameters", {})
    if params:
        rows = "".join(
            f"<tr><td><code>{html.escape(str(k))}</code></td>{_value_cell(v)}</tr>"
            for k, v in _flatten(params).items()
        )
        parts.append(
            "<h2>Parameters</h2><table class='params'><thead><tr><th>parameter</th>"
            f"<th>value</th></tr></thead><tbody>{rows}</tbody></table>"
        )

    files = [n for n in ("scene.xml", "log.npz", "metrics.json", "meta.json") if (run_dir / n).is_file()]
    if files or log_table:
        links = " · ".join(f"<a href='{quote(n)}'>{n}</a>" for n in files)
        parts.append(
            f"<h2>Files</h2><p>{links}</p>"
            "<p class='note'>Replay in plain MuJoCo: load scene.xml, set qpos (and mocap_pos / "
            "mocap_quat) from log.npz step by step, mj_forward, render — or "
            f"<code>opspace replay {html.escape(run_dir.name)}</code>.</p>"
            + (f"<details><summary>log.npz arrays</summary>{log_table}</details>" if log_table else "")
        )

    out = run_dir / REPORT_NAME
    out.write_text(_page(title, "\n".join(parts)), encoding="utf-8")
    return out


# --------------------------------------------------------------------------------------------
# index.html
# --------------------------------------------------------------------------------------------

_VERDICT_KEYS = ("passed", "success", "ok")


def _key_metrics(meta: Mapping, metrics: Mapping, n: int = 4) -> list[str]:
    wanted = meta.get("key_metrics")
    if wanted:
        return [k for k in wanted if k in metrics]
    keys = [k for k, v in metrics.items() if isinstance(v, (int, float)) and k not in _VERDICT_KEYS]
    return keys[:n]


def write_index(runs_root: str | os.PathLike, out: str | os.PathLike | None = None) -> Path:
    """Write ``runs_root/index.html`` linking every ``report.html`` below ``runs_root``.

    Each run gets a card: thumbnail, title, the first sentence of its description
    (:func:`first_sentence`), a pass/fail badge
    if its metrics have ``passed``/``success``/``ok``, and its key metrics (``meta.json``
    ``key_metrics`` or the first four numeric ones).  Links and thumbnails are relative paths.
    """
    from opspace.report.video import THUMBNAIL_NAME

    root = Path(runs_root)
    if not root.is_dir():
        raise ConfigError(f"runs folder {root} does not exist")
    out = root / INDEX_NAME if out is None else Path(out)
    base = out.parent.resolve()
    cards = []
    for report in sorted(root.rglob(REPORT_NAME)):
        run_dir = report.parent
        try:
            meta, metrics = read_meta(run_dir), read_metrics(run_dir)
        except OpspaceError as exc:
            warnings.warn(f"skipping metadata of {run_dir}: {exc}", RuntimeWarning, stacklevel=2)
            meta, metrics = {}, {}
        href = quote(os.path.relpath(report.resolve(), base).replace(os.sep, "/"))
        thumb = run_dir / THUMBNAIL_NAME
        img = ""
        if thumb.is_file():
            src = quote(os.path.relpath(thumb.resolve(), base).replace(os.sep, "/"))
            img = f"<img alt='thumbnail' loading='lazy' src='{src}'>"
        desc = str(meta.get("description", "")).strip()
        first = first_sentence(desc) if desc else ""
        badge = ""
        for k in _VERDICT_KEYS:
            if isinstance(metrics.get(k), bool):
                cls = "pass" if metrics[k] else "fail"
                badge = f" <span class='badge {cls}'>{'pass' if metrics[k] else 'fail'}</span>"
                break
        rows = "".join(
            f"<tr><td><code>{html.escape(k)}</code></td>{_value_cell(metrics[k])}"
            f"<td class='unit'>{html.escape(unit_of(k))}</td></tr>"
            for k in _key_metrics(meta, metrics)
        )
        rel_name = run_dir.resolve().relative_to(root.resolve()).as_posix() if run_dir != root else "."
        cards.append(
            f"<div class='card'><a href='{href}'>{img}</a><div class='body'>"
            f"<h3><a href='{href}'>{html.escape(_title(meta, run_dir))}</a>{badge}</h3>"
            f"<p><code>{html.escape(rel_name)}</code></p><p>{html.escape(first)}</p>"
            f"<table>{rows}</table></div></div>"
        )
    body = (
        f"<header><h1>opspace runs</h1><p class='sub'>{len(cards)} run(s) in "
        f"<code>{html.escape(root.resolve().name)}</code></p></header>"
        + (f"<div class='cards'>{''.join(cards)}</div>" if cards else "<p class='note'>No reports yet.</p>")
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(_page("opspace runs", body), encoding="utf-8")
    return out


# --------------------------------------------------------------------------------------------
# All of it
# --------------------------------------------------------------------------------------------


def video_options(run_dir: str | os.PathLike, **overrides) -> dict:
    """Keyword arguments of :func:`opspace.report.video.render_video` for ``run_dir``: each of
    ``overrides`` that is not None, else ``meta.json["video"]``'s value, else left out (the
    function's default).  ConfigError for an unknown key of ``meta.json["video"]``."""
    cfg = dict(read_meta(run_dir).get("video", {}))
    unknown = set(cfg) - {"camera", "fps", "width", "height", "max_seconds", "speed"}
    if unknown:
        raise ConfigError(f"meta.json 'video' has unknown keys {sorted(unknown)}")
    kw = {k: (v if v is not None else cfg.get(k)) for k, v in {**cfg, **overrides}.items()}
    return {k: v for k, v in kw.items() if v is not None}


def build_report(
    run_dir: str | os.PathLike,
    *,
    video: bool = True,
    fps: int | None = None,
    width: int | None = None,
    height: int | None = None,
    camera=None,
    max_seconds: float | None = None,
    speed: float | None = None,
) -> Path:
    """Plots, thumbnail, video (if ``video``) and ``report.html`` of one run; returns the page.

    Arguments left at None take ``meta.json["video"]`` values, then the defaults of
    :func:`opspace.report.video.render_video` (25 fps, 640 × 360, the robots framed over the
    whole run, real time).  The thumbnail (the video's poster and the index card's picture) is
    the state halfway through the run, the robots framed as they are then.
    """
    from opspace.report.plots import make_plots
    from opspace.report.video import THUMBNAIL_NAME, render_frame, render_video

    run_dir = Path(run_dir)
    kw = video_options(run_dir, fps=fps, width=width, height=height, camera=camera,
                       max_seconds=max_seconds, speed=speed)
    make_plots(run_dir)
    size = {k: kw[k] for k in ("width", "height", "camera") if k in kw}
    render_frame(run_dir, run_dir / THUMBNAIL_NAME, at_time=_midpoint(run_dir), **size)
    if video:
        render_video(run_dir, **kw)
    return write_report(run_dir)


def _midpoint(run_dir: Path) -> float | None:
    """The time [s] halfway through the run's log (None if it has no time)."""
    from opspace.report.video import load_log

    t = load_log(run_dir, ("time",)).get("time")
    return None if t is None or not np.size(t) else float(0.5 * (t.reshape(-1)[0] + t.reshape(-1)[-1]))
