"""The browser viewer (viser): a scenario live, or a finished run folder replayed.

:class:`LiveViewer` runs a :class:`~opspace.viewer.live.LiveSession` paced to real time (× the
speed slider) and shows how far behind real time it falls when the computer cannot keep up;
:class:`ReplayViewer` plays ``scene.xml`` + ``log.npz`` with a time slider.  Both draw the MJCF's
geoms (:mod:`opspace.viewer.scene`), the session's visuals (strips, bubbles, hulls, task frames,
forces), live plots, a description and colour legend, and can save what is shown as a viser
recording (``.viser``) and as a self-contained HTML page that plays it.

Threads: viser calls the GUI callbacks from its own threads; they only queue commands, which the
viewer's loop (the caller's thread) applies between control periods, so a session is only ever
touched by one thread.
"""

from __future__ import annotations

import base64
import math
import queue
import threading
import time
from collections import deque
from pathlib import Path

import mujoco
import numpy as np

from opspace.viewer.live import Draggable, LiveSession, PlotGroup, Spheres, StripVisual, Visuals
from opspace.viewer.scene import (
    CAMERA_FOV,
    OBSTACLE_COLOR,
    PERSON_COLOR,
    TARGET_COLOR,
    MjScene,
    VisualsLayer,
    default_camera,
    lighter,
    robot_color,
)

FPS = 30.0  # scene updates per second of wall time
#: s of wall time between redraws of the live viewer's overlays (strips, hull and bubble
#: spheres, polylines: many points, translucent); body poses, frames and arrows follow every frame
OVERLAY_PERIOD = 0.1
PLOT_PERIOD = 0.25  # s of wall time between plot refreshes
STATUS_PERIOD = 0.2  # s of wall time between status-text refreshes
MAX_CATCH_UP = 0.1  # s of lag the live loop may make up by running faster than real time
#: real time is "not kept" when, over the last REALTIME_WINDOW s of wall time spent playing, the
#: simulation advanced less than REALTIME_OK × speed × that time; said on stdout at most every
#: REALTIME_REPEAT s while it lasts, and once when real time is kept again
REALTIME_WINDOW, REALTIME_OK, REALTIME_REPEAT = 4.0, 0.9, 30.0
#: once not kept, real time is "kept again" only at this ratio (hysteresis: a ratio hovering at
#: 0.9 on a loaded machine does not flip the verdict every window)
REALTIME_AGAIN = 0.95
#: s of play after the start (or a reset) that the verdict leaves out: the page's first seconds
#: of play build its charts and first overlays; the totals ("played: …") include them
REALTIME_GRACE = 2.0
#: s the first browser gets to draw the scene before the simulation starts without it: its
#: page load, WebGL set-up and shader compilation are not simulation lag
READY_TIMEOUT = 60.0
PLOT_COLORS = ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#555555"]


def _viser():
    try:
        import viser
    except ImportError as exc:  # pragma: no cover - exercised only without the dependency
        raise ImportError("the browser viewer needs viser: pip install viser==1.1.1") from exc
    return viser


def _fmt_vec(p) -> str:
    return "(" + ", ".join(f"{float(x):.4f}" for x in np.asarray(p).reshape(-1)) + ")"


def embed_html(recording: bytes, *, dark_mode: bool = False) -> str:
    """A self-contained HTML page (viser's client with the recording inlined) that plays
    ``recording`` (bytes of a ``.viser`` file) in any browser, offline."""
    viser = _viser()
    client = Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"
    page = client.read_text(encoding="utf-8")
    data = base64.b64encode(recording).decode("ascii")
    inject = (f'<script>window.__VISER_EMBED_DATA__="{data}";'
              f"window.__VISER_EMBED_CONFIG__={{darkMode:{'true' if dark_mode else 'false'}}};"
              "</script>")
    head = page.index("</head>")
    return page[:head] + inject + page[head:]


def legend_html(scene: MjScene, extras: bool, *, frames: bool = True,
                internal: bool = True) -> str:
    """HTML of the colour legend for the scene's robots, people, obstacles and visuals
    (``extras``: strips and hulls drawn; ``frames``: task frames/targets; ``internal``: internal
    force arrows)."""

    def sw(c, text, style="border-radius:2px"):
        css = f"rgb({c[0]},{c[1]},{c[2]})"
        return (f"<div style='display:flex;align-items:center;gap:6px;margin:2px 0'>"
                f"<span style='display:inline-block;width:12px;height:12px;background:{css};"
                f"{style}'></span><span>{text}</span></div>")

    rows = []
    for p in scene.prefixes:
        rows.append(sw(robot_color(scene.roles, p), f"robot <b>{p.rstrip('/') or 'robot'}</b>"))
    kinds = {r.kind for r in scene.roles}
    if "person" in kinds:
        rows.append(sw(PERSON_COLOR, "person (a human obstacle)"))
    if "obstacle" in kinds:
        rows.append(sw(OBSTACLE_COLOR, "obstacle"))
    rows.append(sw((0, 170, 70), "arrows: forces (N)"))
    if internal:
        rows.append(sw((200, 0, 160), "arrows: internal forces"))
    if extras:
        own = robot_color(scene.roles, (scene.prefixes or [""])[0])
        rows.append(sw((0, 170, 200), "arrows: the strip's repulsion (N)"))
        rows.append(sw(lighter(own, 0.35), "translucent spheres: protective hulls / bubbles",
                       "border-radius:50%;opacity:0.6"))
        rows.append(sw(own, "strip: configurations (thin), tunnel (thick), current (bold), "
                            "base paths (line on the floor)"))
    if frames:
        rows.append(sw(TARGET_COLOR, "red dot + thin axes: task target; thick axes: task frame",
                       "border-radius:50%"))
    rows.append("<div style='color:#666;margin-top:4px'>Drag the arrows of a gizmo to move an "
                "obstacle, a person, platform 2 or a goal. Mouse: left-drag orbit, right-drag "
                "pan, wheel zoom.</div>")
    return "<div style='font-size:0.85em'>" + "".join(rows) + "</div>"


class RobotHulls:
    """Protective hulls (:func:`opspace.strips.protective_hull_from_mujoco`) of every robot."""

    def __init__(self, model: mujoco.MjModel, prefixes: list[str]):
        self.hulls = []
        try:
            from opspace.strips import protective_hull_from_mujoco
        except ImportError:  # pragma: no cover
            return
        for p in prefixes:
            try:
                self.hulls.append((p, protective_hull_from_mujoco(model, prefix=p or None)))
            except Exception:  # a robot the hull builder cannot cover: skip it
                continue

    def spheres(self, data: mujoco.MjData) -> list[Spheres]:
        out = []
        for p, h in self.hulls:
            ids = np.asarray(h.body_ids)
            c = h.world_centres(data.xpos[ids], data.xmat[ids].reshape(-1, 3, 3))
            out.append(Spheres(f"hull_{p.rstrip('/') or 'robot'}", c, np.asarray(h.radii),
                               robot=p, opacity=0.18))
        return out


class ClearanceProbe:
    """Clearance (m) of each robot to the obstacles and people of a scene, from the MJCF geoms
    (``mj_geomDistance``, capped at ``distmax``): the viewer's own clearance plot for sessions
    that do not plot one."""

    def __init__(self, model: mujoco.MjModel, roles, prefixes: list[str], distmax: float = 3.0):
        self.model, self.distmax = model, float(distmax)
        obst = [g for g in range(model.ngeom)
                if roles[model.geom_bodyid[g]].kind in ("obstacle", "person")]
        self.pairs: dict[str, list[tuple[int, int]]] = {}
        for p in prefixes:
            mine = [g for g in range(model.ngeom)
                    if roles[model.geom_bodyid[g]].kind == "robot"
                    and roles[model.geom_bodyid[g]].group == p
                    and (model.geom_contype[g] or model.geom_conaffinity[g])]
            if mine and obst:
                self.pairs[p] = [(a, b) for a in mine for b in obst]

    def plot_group(self) -> PlotGroup | None:
        if not self.pairs:
            return None
        keys = [f"viewer_clearance_{p.rstrip('/') or 'robot'}" for p in self.pairs]
        return PlotGroup("Clearance to obstacles and people", "m", keys,
                         [f"{p.rstrip('/') or 'robot'}" for p in self.pairs])

    def signals(self, data: mujoco.MjData) -> dict[str, float]:
        out = {}
        for p, pairs in self.pairs.items():
            d = min(mujoco.mj_geomDistance(self.model, data, a, b, self.distmax, None)
                    for a, b in pairs)
            out[f"viewer_clearance_{p.rstrip('/') or 'robot'}"] = float(d)
        return out


class LivePlots:
    """Rolling uPlot charts of session signals, one per :class:`PlotGroup`."""

    def __init__(self, gui, groups: list[PlotGroup]):
        self.groups = groups
        self.handles = []
        self.t: deque = deque()
        self.values: dict[str, deque] = {}
        self.window = max([g.window for g in groups] + [10.0])
        self._last = 0.0
        for g in groups:
            labels = g.labels or g.keys
            series = [{"label": "t (s)"}] + [
                {"label": lab, "stroke": PLOT_COLORS[i % len(PLOT_COLORS)], "width": 1.6}
                for i, lab in enumerate(labels)]
            data = tuple(np.zeros(2) for _ in range(len(g.keys) + 1))
            self.handles.append(gui.add_uplot(
                data=data, series=tuple(series), title=f"{g.title} ({g.unit})",
                scales={"x": {"time": False, "auto": True}, "y": {"auto": True}},
                aspect=1.6))
            for k in g.keys:
                self.values.setdefault(k, deque())

    def add(self, t: float, signals: dict[str, float]) -> None:
        if self.t and t < self.t[-1]:
            self.clear()
        self._dirty = True
        self.t.append(t)
        for k, dq in self.values.items():
            v = signals.get(k, math.nan)
            dq.append(float(v) if v is not None else math.nan)
        while self.t and self.t[0] < t - self.window:
            self.t.popleft()
            for dq in self.values.values():
                dq.popleft()

    def clear(self) -> None:
        self._dirty = True
        self.t.clear()
        for dq in self.values.values():
            dq.clear()

    _dirty = False  # samples added (or cleared) since the charts were last sent

    def refresh(self, force: bool = False) -> None:
        """Send the charts' data, at most every ``PLOT_PERIOD`` s and only when samples were
        added since (a paused viewer sends none)."""
        now = time.perf_counter()
        if not force and (now - self._last < PLOT_PERIOD or not self._dirty):
            return
        self._last, self._dirty = now, False
        if len(self.t) < 2:
            return
        t = np.asarray(self.t)
        for g, h in zip(self.groups, self.handles, strict=True):
            h.data = (t, *[np.asarray(self.values[k]) for k in g.keys])


# --------------------------------------------------------------------------------------------
# Common machinery
# --------------------------------------------------------------------------------------------


class _ViewerBase:
    """Server, MJCF scene, visuals, description/legend, display toggles, record/export."""

    def __init__(self, *, host: str, port: int, title: str, out_dir: Path):
        viser = _viser()
        self.server = viser.ViserServer(host=host, port=port, label=title, verbose=False)
        self.server.scene.set_up_direction("+z")
        # the side panel beside the canvas (not over it), so the camera frames the room
        self.server.gui.configure_theme(show_share_button=False)
        self.server.gui.main_panel.dock_right()
        self.title = title
        self.out_dir = Path(out_dir)
        self.commands: queue.SimpleQueue = queue.SimpleQueue()
        self.stop_event = threading.Event()
        self.scene: MjScene | None = None
        self.layer: VisualsLayer | None = None
        self.hulls: RobotHulls | None = None
        self.recorder = None
        self._rec_started = 0.0
        self._rec_frames = 0
        self.saved: list[Path] = []

    # ---- url
    @property
    def url(self) -> str:
        host = self.server.get_host()
        host = "127.0.0.1" if host in ("0.0.0.0", "") else host
        return f"http://{host}:{self.server.get_port()}/"

    # ---- scene
    def build_scene(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self.scene = MjScene(self.server, model)
        self.layer = VisualsLayer(self.server, self.scene.roles)
        self.hulls = RobotHulls(model, self.scene.prefixes)
        self.scene.update(data, force=True)
        pos, look = self.camera_pose(model, data)
        self.server.initial_camera.position = tuple(pos)
        self.server.initial_camera.look_at = tuple(look)
        self.server.initial_camera.up = (0.0, 0.0, 1.0)
        self.server.initial_camera.fov = math.radians(CAMERA_FOV)
        self._camera = (pos, look)

        @self.server.on_client_connect
        def _(client) -> None:
            client.camera.position = tuple(pos)
            client.camera.look_at = tuple(look)

    def camera_pose(self, model, data):
        """(position, look_at) of the camera: the whole floor, from the scene's azimuth."""
        return default_camera(self.scene, data, model)

    def reset_camera(self) -> None:
        pos, look = self._camera
        for client in self.server.get_clients().values():
            client.camera.position = tuple(pos)
            client.camera.look_at = tuple(look)

    # ---- gui
    def add_about(self, name: str, description: str, extras: bool, **legend) -> None:
        from opspace.report.html import first_sentence

        gui = self.server.gui
        gui.add_markdown(f"### {name}\n{first_sentence(description) if description else ''}")
        with gui.add_folder("What you see", expand_by_default=True):
            gui.add_html(legend_html(self.scene, extras, **legend))
        with gui.add_folder("About this scenario", expand_by_default=False):
            gui.add_markdown(description or "(no description)")

    def add_display_toggles(self, *, strips: bool) -> None:
        gui = self.server.gui
        with gui.add_folder("Show", expand_by_default=False):
            items = [("labels", "Labels", True), ("frames", "Task frames", True),
                     ("arrows", "Forces", True), ("lines", "Paths", True),
                     ("hulls", "Protective hulls (robot geoms)", False)]
            if strips:
                items[4:4] = [("strips", "Elastic strip", True), ("bubbles", "Bubbles (tunnel)", True)]
            # one per robot: hide a robot to see what it covers (and, in the browser tests, to
            # tell its pixels from the rest of the scene)
            items += [(f"robot:{p}", f"Robot {p.rstrip('/')}".rstrip(), True)
                      for p in self.scene.prefixes]
            self.toggles = {}
            for key, label, default in items:
                cb = gui.add_checkbox(label, default)
                self.toggles[key] = cb

                @cb.on_update
                def _(_ev, key=key, cb=cb) -> None:
                    self.commands.put(("show", key, bool(cb.value)))
            b = gui.add_button("Reset camera")
            b.on_click(lambda _ev: self.commands.put(("camera",)))

    def apply_show(self, key: str, value: bool) -> None:
        if key == "labels":
            self.scene.set_labels_visible(value)
        elif key == "hulls":
            self.show_hulls = value
        elif key.startswith("robot:"):
            self.scene.set_robot_visible(key.removeprefix("robot:"), value)
        elif key in self.layer.show:
            self.layer.show[key] = value

    show_hulls = False

    def add_record_gui(self) -> None:
        gui = self.server.gui
        with gui.add_folder("Record / export", expand_by_default=False):
            self.rec_button = gui.add_button("Start recording (.viser)", icon=None)
            self.rec_button.on_click(lambda ev: self.commands.put(  # start or stop, as it says
                ("record", ev.client, self.rec_button.label.startswith("Start"))))
            snap = gui.add_button("Save HTML snapshot")
            snap.on_click(lambda ev: self.commands.put(("snapshot", ev.client)))
            self.saved_md = gui.add_markdown("Recordings are saved beside the run: "
                                             f"`{self.out_dir}`")

    def _stamp(self) -> str:
        return time.strftime("%Y%m%d-%H%M%S")

    def toggle_recording(self, client=None, start: bool | None = None) -> list[Path]:
        """Start, or stop and save, a recording; returns the files written (on stop).
        ``start`` True (False): only start (stop); ``None``: either."""
        if start is not None and start != (self.recorder is None):
            return []
        if self.recorder is None:
            self.recorder = self.server.get_scene_serializer()
            self._rec_started = time.perf_counter()
            self._rec_frames = 0
            self.rec_button.label = "Stop recording and save"
            self.saved_md.content = "Recording… press **Stop** to save `.viser` + `.html`."
            return []
        rec, self.recorder = self.recorder, None
        self.rec_button.label = "Start recording (.viser)"
        data = rec.serialize()
        self.out_dir.mkdir(parents=True, exist_ok=True)
        stem = self.out_dir / f"{self.file_stem}-{self._stamp()}"
        viser_path = stem.with_suffix(".viser")
        html_path = stem.with_suffix(".html")
        viser_path.write_bytes(data)
        html_path.write_text(embed_html(data), encoding="utf-8")
        self.saved += [viser_path, html_path]
        self.saved_md.content = (f"Saved `{viser_path}` ({len(data) / 1e6:.1f} MB) and "
                                 f"`{html_path.name}` (open it in a browser: it plays offline).")
        if client is not None:
            try:
                client.send_file_download(html_path.name, html_path.read_bytes())
            except Exception:
                pass
        return [viser_path, html_path]

    def save_snapshot(self, client=None) -> Path:
        """Write the current scene as a self-contained HTML page; returns its path."""
        html = self.server.get_scene_serializer().as_html()
        self.out_dir.mkdir(parents=True, exist_ok=True)
        path = self.out_dir / f"{self.file_stem}-snapshot-{self._stamp()}.html"
        path.write_text(html, encoding="utf-8")
        self.saved.append(path)
        self.saved_md.content = f"Saved snapshot `{path}`."
        return path

    def record_frame(self, dt: float) -> None:
        if self.recorder is not None and dt > 0:
            self.recorder.insert_sleep(float(dt))
            self._rec_frames += 1

    file_stem = "view"

    # ---- drawing
    def draw(self, data: mujoco.MjData, vis: Visuals, *, overlays: bool = True) -> None:
        """Pose the bodies, draw the frames and arrows of ``vis`` and, if ``overlays``, its
        strips, spheres (and the hulls when shown) and polylines, in one atomic message group."""
        if self.show_hulls and overlays:
            vis.spheres = list(vis.spheres) + self.hulls.spheres(data)
        with self.server.atomic():
            self.scene.update(data)
            self.layer.draw(vis, overlays=overlays)

    def stop(self) -> None:
        self.stop_event.set()

    def close(self) -> None:
        try:
            self.server.stop()
        except Exception:
            pass


def strip_summary(strips: list[StripVisual], start: dict[str, np.ndarray]) -> list[str]:
    """Markdown lines: per strip its size, centroid and largest deformation since ``start``."""
    lines = []
    for s in strips:
        P = np.asarray(s.points, float)
        if P.ndim == 2:
            P = P[None]
        ok = np.all(np.isfinite(P), axis=-1)
        if not ok.any():
            continue
        c = P[ok].mean(axis=0)
        ref = start.setdefault(s.name, P.copy())
        dev = math.nan
        if ref.shape == P.shape:
            d = np.linalg.norm(P - ref, axis=-1)
            dev = float(np.nanmax(d)) if np.isfinite(d).any() else math.nan
        lines.append(f"strip `{s.name}`: {P.shape[0]} configurations × {P.shape[1]} control points"
                     f" · centroid {_fmt_vec(c)} m · moved up to {dev:.4f} m since start")
    return lines


# --------------------------------------------------------------------------------------------
# Live
# --------------------------------------------------------------------------------------------


class LiveViewer(_ViewerBase):
    """A live session in the browser, paced to real time × speed.

    Pacing: while playing, the simulation should be at ``t_anchor + speed · (wall − wall_anchor)``;
    each frame (``1/FPS`` s; twice that while behind) steps the session until it is there or 80 %
    of the frame is spent, then poses the bodies and draws frames and arrows; the overlays
    (strips, spheres, polylines) are redrawn every ``OVERLAY_PERIOD`` s, and an array is resent
    only when a point moved by more than ``scene.SEND_TOLERANCE``.  A lag of up to
    ``MAX_CATCH_UP`` is made up by stepping faster; beyond that the excess is given up (the
    motion never plays faster than the speed asked for) and added to the total shown as "behind
    real time by x s", beside the rate achieved over the last 0.5 s.
    Pausing, stepping or changing the speed re-anchors the clock without resetting the total.

    Real time: the ratio simulated / wall seconds over the last ``REALTIME_WINDOW`` s of play
    (÷ speed; the first ``REALTIME_GRACE`` s of play left out) is measured; below
    ``REALTIME_OK`` the side panel says so in a warning line and stdout gets one line
    (``opspace view: NOT real time: 0.62× …``), repeated every ``REALTIME_REPEAT`` s while it
    lasts, and one when real time is kept again (at ``REALTIME_AGAIN``).

    ``wait_for_client``: the simulation starts when the first browser has drawn the scene (a
    small render it returns; at most ``ready_timeout`` s after it connects; until then
    ``started`` is False and nothing is stepped), so what the person sees starts at t = 0 and the
    page's own start-up (loading, WebGL, shaders) is neither simulated through nor counted as
    lag.
    ``log``: where the stdout lines go.
    """

    def __init__(self, factory, cfg, *, host="127.0.0.1", port=8080, duration=None,
                 out_dir: Path | None = None, wait_for_client: bool = True, log=None):
        self.factory, self.cfg = factory, cfg
        self.session: LiveSession = factory(cfg)
        out_dir = out_dir or Path("runs") / f"view-{self.session.name}"
        super().__init__(host=host, port=port, title=f"opspace · {self.session.name}",
                         out_dir=out_dir)
        self.file_stem = self.session.name
        self.duration = duration
        self.playing = True
        self.speed = 1.0
        self.behind = 0.0  # s of wall time the simulation is behind real time, in total
        self.lost = 0.0  # part of it given up (not made up by running faster)
        self.rate = 1.0  # achieved sim seconds per wall second (EMA)
        self.steps = 0
        # while playing, in total: simulated s, wall s, and CPU s of the loop's thread
        self.played_sim = self.played_wall = self.played_cpu = 0.0
        self.started = not wait_for_client
        self.log = log or (lambda msg: print(msg, flush=True))
        self.realtime_ratio = math.nan  # sim / wall ÷ speed over the last REALTIME_WINDOW s
        self.realtime_kept = True
        self._window: deque = deque()  # (played wall s, played sim s) samples
        self._said = -math.inf  # perf_counter of the last "not real time" line
        self._anchor()
        self._dragging: dict[str, float] = {}
        self._strip_start: dict[str, np.ndarray] = {}
        self.gizmos: dict[str, object] = {}
        self._setup()

    def _anchor(self) -> None:
        self._wall0 = time.perf_counter()
        self._sim0 = self.session.time

    # ---- set-up
    def _setup(self) -> None:
        s = self.session
        self.build_scene(s.plant.model, s.plant.data)
        self.server.on_client_connect(self._when_drawn)
        vis = s.visuals()
        self.add_about(s.name, s.description, extras=bool(vis.strips or vis.spheres),
                       frames=bool(vis.frames), internal=any(a.kind == "internal"
                                                             for a in vis.arrows))
        gui = self.server.gui
        with gui.add_folder("Simulation", expand_by_default=True):
            self.play_button = gui.add_button("Pause")
            # the button says what it does; a click sends that, not "toggle", so a click the
            # loop has not applied yet and a second one (a lagging page) do the same
            self.play_button.on_click(lambda _ev: self.commands.put(
                ("play", self.play_button.label == "Play")))
            row = gui.add_button_group("Step", ["1 period", "10 ms", "100 ms"])
            row.on_click(lambda ev: self.commands.put(("step", ev.target.value)))
            self.speed_slider = gui.add_slider("Speed ×", 0.1, 4.0, 0.05, 1.0)
            self.speed_slider.on_update(lambda _ev: self.commands.put(
                ("speed", float(self.speed_slider.value))))
            reset = gui.add_button("Reset scenario")
            reset.on_click(lambda _ev: self.commands.put(("reset",)))
            self.clock_md = gui.add_markdown("t = 0.000 s")
            self.realtime_md = gui.add_markdown("")
        self.status_md = gui.add_markdown("")
        self.add_display_toggles(strips=bool(vis.strips))
        groups = list(s.plots)
        self.clearance = ClearanceProbe(s.plant.model, self.scene.roles, self.scene.prefixes)
        if not any("clearance" in k for g in groups for k in g.keys):
            extra = self.clearance.plot_group()
            if extra is not None:
                groups.append(extra)
        else:
            self.clearance.pairs = {}
        with gui.add_folder("Plots", expand_by_default=True):
            self.plots = LivePlots(gui, groups)
        self.add_record_gui()
        self._make_gizmos()

    def _make_gizmos(self) -> None:
        for h in self.gizmos.values():
            h.remove()
        self.gizmos = {}
        for d in self.session.obstacles():
            self._add_gizmo(d)

    def _add_gizmo(self, d: Draggable) -> None:
        name = f"/gizmos/{d.name}"
        h = self.server.scene.add_transform_controls(
            name, scale=d.size, disable_rotations=True, depth_test=False,
            position=tuple(float(x) for x in d.position), line_width=3.0)
        if d.kind == "target":
            self.server.scene.add_icosphere(f"{name}/marker", radius=0.035, color=TARGET_COLOR,
                                            opacity=0.6)
        if d.label or d.kind == "target":
            self.server.scene.add_label(f"{name}/label", d.label or d.name, position=(0, 0, 0.08),
                                        anchor="bottom-center", font_screen_scale=0.8)

        @h.on_update
        def _(ev, key=d.name) -> None:
            if ev.phase == "start":  # nothing moved yet
                self._dragging[key] = time.perf_counter()
                return
            if ev.phase == "end":
                self._dragging.pop(key, None)
            self.commands.put(("move", key, np.asarray(ev.target.position, float).copy()))

        self.gizmos[d.name] = h

    def _when_drawn(self, client) -> None:
        """A browser connected (viser: its first camera message): queue ``("connected", s,
        how)`` once the page has drawn the scene — a small render (``get_render``) returned, so
        the page has applied every scene message sent before it and compiled its shaders — or
        after :attr:`ready_timeout` s without an answer (``s``: seconds it took).  Waits in its own
        thread: viser's callback threads must not block."""

        def wait() -> None:
            t0 = time.perf_counter()
            try:
                client.get_render(48, 64, timeout=self.ready_timeout)
                how = "the page drew the scene"
            except TimeoutError:
                how = f"the page did not draw a frame within {self.ready_timeout:.0f} s"
            except Exception:  # it answered without a frame (capture failed), or it left
                if client.client_id not in self.server.get_clients():
                    return
                how = "the page answered"
            self.commands.put(("connected", time.perf_counter() - t0, how))

        threading.Thread(target=wait, daemon=True, name="opspace-view-ready").start()

    # ---- commands
    def _apply(self, cmd) -> None:
        kind = cmd[0]
        if kind == "connected":  # a browser has the scene: the first one starts the simulation
            if not self.started:
                self.started = True
                self._anchor()
                self.log(f"opspace view: a browser connected; {cmd[2]} {cmd[1]:.1f} s after it "
                         f"connected; simulating {self.session.name} in real time from now")
        elif kind == "play":  # ("play", True | False): play or pause
            if cmd[1] == self.playing:
                return
            self.playing = cmd[1]
            self.play_button.label = "Pause" if self.playing else "Play"
            self._anchor()
        elif kind == "step":
            self.playing = False
            self.play_button.label = "Play"
            span = {"1 period": 0.0, "10 ms": 0.01, "100 ms": 0.1}.get(cmd[1], 0.0)
            n = max(1, int(round(span / self.session.control_dt)))
            for _ in range(n):
                self.session.step()
                self.steps += 1
            self._anchor()
        elif kind == "speed":
            self.speed = max(0.05, float(cmd[1]))
            self._anchor()
        elif kind == "move":
            self.session.move_obstacle(cmd[1], cmd[2])
        elif kind == "reset":
            self.session.close()
            self.session = self.factory(self.cfg)
            self.played_sim = self.played_wall = self.played_cpu = 0.0
            self.plots.clear()
            self._strip_start.clear()
            self.layer.clear()
            self._make_gizmos()
            self._anchor()
            self.behind = self.lost = 0.0
            self._window.clear()
        elif kind == "show":
            self.apply_show(cmd[1], cmd[2])
        elif kind == "camera":
            self.reset_camera()
        elif kind == "record":
            self.toggle_recording(*cmd[1:])
        elif kind == "snapshot":
            self.save_snapshot(cmd[1])

    def _drain(self) -> int:
        """Apply the queued commands; returns how many."""
        n = 0
        while True:
            try:
                cmd = self.commands.get_nowait()
            except queue.Empty:
                return n
            n += 1
            try:
                self._apply(cmd)
            except Exception as exc:  # a bad command must not kill the viewer
                self.status_md.content = f"**error:** {type(exc).__name__}: {exc}"

    # ---- loop
    def _advance(self, frame_end: float) -> None:
        s = self.session
        if not self.started or not self.playing or s.done:
            return
        target = self._sim0 + self.speed * (time.perf_counter() - self._wall0)
        if self.duration is not None:
            target = min(target, float(self.duration))
        budget_end = time.perf_counter() + 0.8 * (frame_end - time.perf_counter())
        while s.time + 0.5 * s.control_dt < target and time.perf_counter() < budget_end:
            s.step()
            self.steps += 1
            if s.done:
                break
        lag = max(0.0, (target - s.time) / self.speed)  # wall seconds
        if lag > MAX_CATCH_UP:  # never fast-forward to catch up: drop the excess, count it
            self.lost += lag - MAX_CATCH_UP
            self._wall0 += lag - MAX_CATCH_UP
            lag = MAX_CATCH_UP
        self.behind = self.lost + lag
        if self.duration is not None and s.time >= float(self.duration) - 0.5 * s.control_dt:
            self.playing = False
            self.play_button.label = "Play"
            self.duration_reached = True

    duration_reached = False
    ready_timeout = READY_TIMEOUT

    def _sync_gizmos(self) -> None:
        now = time.time()  # gizmo update timestamps are time.time()
        for d in self.session.obstacles():
            h = self.gizmos.get(d.name)
            if h is None:
                self._add_gizmo(d)
                continue
            if d.name in self._dragging or now - h.update_timestamp < 0.5:
                continue
            if np.max(np.abs(np.asarray(h.position) - d.position)) > 1e-4:
                h.position = tuple(float(x) for x in d.position)

    def _status(self, vis: Visuals) -> None:
        s = self.session
        state = "playing" if self.playing else ("paused at --duration" if self.duration_reached
                                                else "paused")
        if s.done:
            state = "finished"
        if not self.started:
            state = "waiting for a browser to connect"
        overall = self.played_sim / self.played_wall if self.played_wall > 0 else math.nan
        cpu = self.played_cpu / self.played_wall if self.played_wall > 0 else math.nan
        clock = (
            f"**t = {s.time:.3f} s** · {state} · speed {self.speed:.2f}×  \n"
            f"running at {self.rate:.2f}× real time · behind real time by {self.behind:.3f} s"
            + (" (the computer is too slow for real time)"
               if self.playing and self.rate < 0.95 * self.speed and self.behind > 0.05 else "")
            + f"  \nplayed: {self.played_sim:.2f} s simulated in {self.played_wall:.2f} s "
            f"({overall:.2f}× real time; simulation thread busy {100 * cpu:.0f} %)")
        if clock != self.clock_md.content:  # send only what changed
            self.clock_md.content = clock
        lines = []
        if s.status():
            lines.append(s.status())
        lines += strip_summary(vis.strips, self._strip_start)
        for d in s.obstacles():
            lines.append(f"`{d.name}` ({d.kind}) at {_fmt_vec(d.position)} m")
        text = "  \n".join(lines)
        if text != self.status_md.content:
            self.status_md.content = text

    def _measure_realtime(self, now: float) -> None:
        """Update :attr:`realtime_ratio` over the last ``REALTIME_WINDOW`` s of play; say so
        (panel and stdout) when real time is not kept, and when it is kept again."""
        if self.played_wall < REALTIME_GRACE:
            return
        w = self._window
        w.append((self.played_wall, self.played_sim, self.played_cpu, self.speed))
        while len(w) > 2 and w[-1][0] - w[1][0] >= REALTIME_WINDOW:
            w.popleft()
        if any(x[3] != self.speed for x in w):  # the speed changed: measure from now on
            while len(w) > 1:
                w.popleft()
        wall = w[-1][0] - w[0][0]
        if wall < 0.75 * REALTIME_WINDOW:
            return
        self.realtime_ratio = (w[-1][1] - w[0][1]) / wall / self.speed
        busy = (w[-1][2] - w[0][2]) / wall
        ok = REALTIME_OK if self.realtime_kept else REALTIME_AGAIN
        kept = round(self.realtime_ratio, 2) >= ok  # as printed: "0.90×" is 0.9
        what = (f"{self.realtime_ratio:.2f}× real time over the last {wall:.0f} s of play "
                f"(speed {self.speed:.2f}×; simulation thread busy {100 * busy:.0f} %)")
        if kept:
            self._set_md(self.realtime_md, f"Real time kept: {what}.")
        else:
            self._set_md(self.realtime_md,
                         f"⚠️ **NOT real time**: {what}. This computer cannot simulate "
                         f"{self.session.name} as fast as real time now (too slow, or busy "
                         "with other work): the motion plays slower than it happens.")
        if not kept and (self.realtime_kept or now - self._said >= REALTIME_REPEAT):
            self.log(f"opspace view: NOT real time: {what}")
            self._said = now
        elif kept and not self.realtime_kept:
            self.log(f"opspace view: real time kept again: {what}")
        self.realtime_kept = kept

    @staticmethod
    def _set_md(handle, text: str) -> None:
        if handle.content != text:  # send only what changed
            handle.content = text

    def run(self) -> None:
        """Serve until :meth:`stop` (or Ctrl-C)."""
        next_frame = time.perf_counter()
        last_wall, last_sim = time.perf_counter(), self.session.time
        last_status = last_overlay = 0.0
        playing, w0, c0 = False, 0.0, 0.0
        vis = None
        self._anchor()
        try:
            while not self.stop_event.is_set():
                # draw less often while behind real time: the simulation gets the time
                period = 1.0 / (FPS if self.behind < 0.05 else FPS / 2)
                frame_end = next_frame + period
                w1, c1 = time.perf_counter(), time.thread_time()
                if playing:  # the last frame's wall and CPU time: simulating, drawing, waiting
                    self.played_wall += w1 - w0
                    self.played_cpu += c1 - c0
                w0, c0 = w1, c1
                changed = self._drain() > 0 or vis is None
                sim_before = self.session.time
                playing = self.started and self.playing and not self.session.done
                self._advance(frame_end)
                if changed or self.session.time != sim_before:  # else nothing to redraw
                    vis = self.session.visuals()
                    overlays = changed or time.perf_counter() - last_overlay >= OVERLAY_PERIOD
                    self.draw(self.session.plant.data, vis, overlays=overlays)
                    if overlays:
                        last_overlay = time.perf_counter()
                    self._sync_gizmos()
                now = time.perf_counter()
                if playing:
                    self.played_sim += self.session.time - sim_before
                    self._measure_realtime(now)
                if now - last_wall >= 0.5:
                    inst = (self.session.time - last_sim) / (now - last_wall)
                    self.rate = inst if self.playing else 0.0
                    last_wall, last_sim = now, self.session.time
                if self.session.time != sim_before or not self.plots.t:
                    sig = dict(self.session.signals())
                    if self.clearance.pairs:
                        sig.update(self.clearance.signals(self.session.plant.data))
                    self.plots.add(self.session.time, sig)
                    self.record_frame(self.session.time - sim_before)
                self.plots.refresh()
                if now - last_status >= STATUS_PERIOD:
                    self._status(vis)
                    last_status = now
                next_frame = frame_end
                delay = next_frame - time.perf_counter()
                if delay > 0:
                    self.stop_event.wait(delay)
                else:
                    next_frame = time.perf_counter()
        finally:
            self.session.close()
            self.close()


# --------------------------------------------------------------------------------------------
# Replay
# --------------------------------------------------------------------------------------------


def _timeseries(log: dict, spec: dict, idx: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """(label, values at ``idx``) of the series of a report plot spec (timeseries type)."""
    out = []
    for s in spec.get("series", []):
        key = s.get("key")
        if key not in log:
            continue
        a = np.asarray(log[key], float)
        if a.ndim > 1:
            col = s.get("column")
            if col is None:
                a = np.linalg.norm(a.reshape(a.shape[0], -1), axis=1)
            else:
                a = a.reshape(a.shape[0], -1)[:, int(col)]
        if a.shape[0] != len(log["time"]):
            continue
        out.append((str(s.get("label") or key), a[idx] * float(s.get("scale", 1.0))))
    return out


class ReplayViewer(_ViewerBase):
    """A finished run folder (``scene.xml`` + ``log.npz``) replayed with play / scrub / speed."""

    def __init__(self, run_dir, *, host="127.0.0.1", port=8080):
        from opspace.report import load_run, read_meta
        from opspace.report.video import load_log

        self.run_dir = Path(run_dir)
        self.rlog = load_run(self.run_dir)
        self.log = load_log(self.run_dir)
        self.meta = read_meta(self.run_dir)
        name = str(self.meta.get("title") or self.meta.get("scenario") or self.run_dir.name)
        super().__init__(host=host, port=port, title=f"opspace · replay {name}",
                         out_dir=self.run_dir)
        self.file_stem = f"replay-{self.run_dir.resolve().name}"
        self.name = name
        self.data = mujoco.MjData(self.rlog.model)
        self.k = 0
        self.playing = True
        self.speed = 1.0
        self.loop = True
        self._set_state(0)
        self.build_scene(self.rlog.model, self.data)
        has_strip = "strip_points" in self.log
        self.add_about(f"{name} (replay)", str(self.meta.get("description", "")), extras=has_strip)
        self._gui()
        self.add_display_toggles(strips=has_strip)
        self._plots()
        self.add_record_gui()

    @property
    def t0(self) -> float:
        return float(self.rlog.time[0])

    @property
    def t_end(self) -> float:
        return float(self.rlog.time[-1])

    def _gui(self) -> None:
        gui = self.server.gui
        with gui.add_folder("Replay", expand_by_default=True):
            self.play_button = gui.add_button("Pause")
            self.play_button.on_click(lambda _ev: self.commands.put(
                ("play", self.play_button.label == "Play")))  # as LiveViewer's
            span = max(self.t_end - self.t0, 1e-3)
            step = max(span / 2000.0, 1e-3)
            self.slider = gui.add_slider("Time (s)", 0.0, round(span, 3), round(step, 4), 0.0)

            @self.slider.on_update
            def _(ev) -> None:
                if ev.client is not None:  # a person moved it (the loop's own updates have none)
                    self.commands.put(("seek", float(self.slider.value)))

            self.speed_slider = gui.add_slider("Speed ×", 0.1, 4.0, 0.05, 1.0)
            self.speed_slider.on_update(lambda _ev: self.commands.put(
                ("speed", float(self.speed_slider.value))))
            self.loop_box = gui.add_checkbox("Loop", True)
            self.loop_box.on_update(lambda _ev: self.commands.put(("loop", bool(self.loop_box.value))))
            self.clock_md = gui.add_markdown("")
        metrics_path = self.run_dir / "metrics.json"
        if metrics_path.is_file():
            from opspace.report import format_value, read_metrics, unit_of

            rows = [f"| `{k}` | {format_value(v)} {unit_of(k)} |"
                    for k, v in sorted(read_metrics(self.run_dir).items())]
            with gui.add_folder("Metrics", expand_by_default=False):
                gui.add_markdown("| metric | value |\n|---|---|\n" + "\n".join(rows))
        report = self.run_dir / "report.html"
        if report.is_file():
            gui.add_markdown(f"Report: `{report.resolve()}`")

    def _plots(self) -> None:
        gui = self.server.gui
        T = len(self.rlog.time)
        idx = np.unique(np.linspace(0, T - 1, min(T, 1500)).astype(int))
        t = self.rlog.time[idx] - self.t0
        specs = [s for s in self.meta.get("plots", [])
                 if isinstance(s, dict) and s.get("type", "timeseries") == "timeseries"]
        with gui.add_folder("Plots", expand_by_default=True):
            for spec in specs[:4]:
                series = _timeseries(self.log, spec, idx)[:7]
                if not series:
                    continue
                cfg = [{"label": "t (s)"}] + [
                    {"label": lab, "stroke": PLOT_COLORS[i % len(PLOT_COLORS)], "width": 1.4}
                    for i, (lab, _) in enumerate(series)]
                title = str(spec.get("title", spec.get("file", "")))
                if spec.get("ylabel"):
                    title += f" — {spec['ylabel']}"
                gui.add_uplot(data=(t, *[v for _, v in series]), series=tuple(cfg), title=title,
                              scales={"x": {"time": False, "auto": True}}, aspect=1.6)

    def _set_state(self, k: int) -> None:
        m, d, r = self.rlog.model, self.data, self.rlog
        d.qpos[:] = r.qpos[k]
        if r.qvel is not None:
            d.qvel[:] = r.qvel[k]
        if r.mocap_pos is not None:
            d.mocap_pos[:] = r.mocap_pos[k]
        if r.mocap_quat is not None:
            d.mocap_quat[:] = r.mocap_quat[k]
        d.time = float(r.time[k])
        mujoco.mj_kinematics(m, d)

    def visuals(self, k: int) -> Visuals:
        vis = Visuals()
        if "strip_points" in self.log:
            pts = np.asarray(self.log["strip_points"][k], float)
            rad = np.asarray(self.log["strip_radii"][k], float) if "strip_radii" in self.log else None
            vis.strips.append(StripVisual("strip", pts, rad, robot=(self.scene.prefixes or [""])[0]))
        from opspace.viewer.live import FrameVisual

        for key, a in self.log.items():
            if key.endswith("_target") and np.ndim(a) == 2 and np.shape(a)[1] == 3 \
                    and len(a) == len(self.rlog.time):
                vis.frames.append(FrameVisual(key, np.asarray(a[k], float), kind="target",
                                              label=key, length=0.1))
        return vis

    def _apply(self, cmd) -> None:
        kind = cmd[0]
        if kind == "play":  # ("play", True | False): play or pause
            self.playing = cmd[1]
            if self.playing and self.k >= len(self.rlog.time) - 1:
                self.k = 0
            self.play_button.label = "Pause" if self.playing else "Play"
        elif kind == "seek":
            t = self.t0 + cmd[1]
            self.k = int(np.clip(np.searchsorted(self.rlog.time, t), 0, len(self.rlog.time) - 1))
            self.playing = False
            self.play_button.label = "Play"
        elif kind == "speed":
            self.speed = max(0.05, float(cmd[1]))
        elif kind == "loop":
            self.loop = bool(cmd[1])
        elif kind == "show":
            self.apply_show(cmd[1], cmd[2])
        elif kind == "camera":
            self.reset_camera()
        elif kind == "record":
            self.toggle_recording(*cmd[1:])
        elif kind == "snapshot":
            self.save_snapshot(cmd[1])

    def run(self) -> None:
        """Serve until :meth:`stop` (or Ctrl-C)."""
        period = 1.0 / FPS
        last = time.perf_counter()
        try:
            while not self.stop_event.is_set():
                while True:
                    try:
                        self._apply(self.commands.get_nowait())
                    except queue.Empty:
                        break
                now = time.perf_counter()
                dt_wall, last = now - last, now
                k_before = self.k
                if self.playing:
                    t = float(self.rlog.time[self.k]) + self.speed * dt_wall
                    if t > self.t_end:
                        if self.loop:
                            t = self.t0
                        else:
                            t = self.t_end
                            self.playing = False
                            self.play_button.label = "Play"
                    self.k = int(np.clip(np.searchsorted(self.rlog.time, t), 0,
                                         len(self.rlog.time) - 1))
                    self.slider.value = round(float(self.rlog.time[self.k]) - self.t0, 3)
                self._set_state(self.k)
                self.draw(self.data, self.visuals(self.k))
                if self.k != k_before:
                    self.record_frame(max(0.0, float(self.rlog.time[self.k] - self.rlog.time[k_before])))
                self.clock_md.content = (f"**t = {float(self.rlog.time[self.k]) - self.t0:.3f} s** of "
                                         f"{self.t_end - self.t0:.3f} s · step {self.k} · "
                                         f"{'playing' if self.playing else 'paused'}")
                self.stop_event.wait(max(0.0, period - (time.perf_counter() - now)))
        finally:
            self.close()



__all__ = ["LiveViewer", "ReplayViewer", "embed_html", "legend_html", "strip_summary"]
