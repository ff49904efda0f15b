"""Replay a finished run in plain MuJoCo: MP4 video and still frames.

A run folder holds ``scene.xml`` (the exact MJCF simulated) and ``log.npz`` with at least
``time`` (T,) [s], ``qpos`` (T, nq) and ``qvel`` (T, nv) of that model at every step, and
optionally ``mocap_pos`` (T, nmocap, 3) [m] / ``mocap_quat`` (T, nmocap, 4) [w, x, y, z] for
moving obstacles.  Nothing is re-simulated: for each video frame time
``t_k = time[0] + k · speed / fps`` the logged state nearest in time is written into an
``MjData``, ``mj_forward`` recomputes the geometry, and ``mujoco.Renderer`` draws it offscreen.

Headless rendering
------------------
No display is needed.  MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` when ``mujoco`` is
first imported, so this module sets ``MUJOCO_GL=egl`` (and ``PYOPENGL_PLATFORM=egl``) *if they
are unset* before importing mujoco.  If some other module imported mujoco earlier with no
``MUJOCO_GL`` (MuJoCo then defaults to GLFW, which needs a display) and there is no display,
the renderer is switched to the EGL context with a warning.  To choose yourself, export
``MUJOCO_GL`` (``egl``, ``osmesa`` or ``glfw``) before starting Python.

Cost
----
Without a GPU, EGL is Mesa's software rasteriser (llvmpipe): a frame's cost is the shadow map
(``<quality shadowsize>``, 4096² by default: the scene's whole depth pass again) and
multisampling (``offsamples``, 4×) far more than the picture.  Videos are drawn with
:data:`VIDEO_SHADOW_SIZE` and :data:`VIDEO_MULTISAMPLES` at :data:`VIDEO_SIZE` and
:data:`VIDEO_FPS` — about 40 ms of one core a frame here against 120 ms at the scene's quality
and 640 × 480; the thumbnail (one frame) keeps the scene's quality.  :mod:`opspace.report.pool`
renders several videos at once, one process each.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ["MUJOCO_GL"].lower() == "egl":
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import math  # noqa: E402
import warnings  # noqa: E402
from collections.abc import Mapping  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from opspace.errors import ConfigError, FrameNotFoundError, ModelLoadError, StateError  # noqa: E402

__all__ = [
    "RunLog",
    "load_run",
    "default_camera",
    "frame_indices",
    "Replayer",
    "render_frame",
    "render_video",
    "video_frames",
]

VIDEO_NAME = "video.mp4"
THUMBNAIL_NAME = "thumbnail.png"
#: frames per second of wall time and (width, height) [px] of a run's video: a 16:9 picture the
#: report page shows at its own size, and motion at 25 fps is smooth for robots moving < 1 m/s
VIDEO_FPS = 25
VIDEO_SIZE = (640, 360)
#: shadow map size [px] and multisamples of video frames (see "Cost" above; the scenes' own are
#: 4096 and 4: at 640 × 360 a 2048² map still draws crisp shadows, multisampling is not worth
#: twice the time of a frame)
VIDEO_SHADOW_SIZE = 2048
VIDEO_MULTISAMPLES = 0

# --------------------------------------------------------------------------------------------
# Loading a run folder
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RunLog:
    """The replayable part of a run: model of ``scene.xml`` and the logged state arrays.

    ``time`` (T,) [s]; ``qpos`` (T, nq); ``qvel`` (T, nv) or None; ``mocap_pos`` (T, nmocap, 3)
    [m] or None; ``mocap_quat`` (T, nmocap, 4) [w, x, y, z] or None.
    """

    model: mujoco.MjModel
    time: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray | None
    mocap_pos: np.ndarray | None
    mocap_quat: np.ndarray | None

    @property
    def n_steps(self) -> int:
        return int(self.time.shape[0])


def load_model(run_dir: str | os.PathLike) -> mujoco.MjModel:
    """Load ``run_dir/scene.xml``; raise ModelLoadError naming the file if it is absent/bad."""
    scene = Path(run_dir) / "scene.xml"
    if not scene.is_file():
        raise ModelLoadError(f"run folder {Path(run_dir)} has no scene.xml")
    try:
        return mujoco.MjModel.from_xml_path(str(scene))
    except Exception as exc:  # mujoco raises ValueError with the parser message
        raise ModelLoadError(f"cannot load {scene}: {exc}") from exc


def load_log(run_dir: str | os.PathLike, keys=None) -> dict[str, np.ndarray]:
    """Read the arrays of ``run_dir/log.npz`` into a dict (no pickles): every one, or those of
    ``keys`` that it has."""
    path = Path(run_dir) / "log.npz"
    if not path.is_file():
        raise ConfigError(f"run folder {Path(run_dir)} has no log.npz")
    try:
        with np.load(path, allow_pickle=False) as npz:
            return {k: npz[k] for k in npz.files if keys is None or k in keys}
    except Exception as exc:
        raise StateError(f"cannot read {path}: {exc}") from exc


#: the arrays of log.npz that a replay reads
STATE_KEYS = ("time", "qpos", "qvel", "mocap_pos", "mocap_quat")


def _checked(log: Mapping[str, np.ndarray], key: str, shape: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(log[key], dtype=np.float64)
    if a.shape != shape:
        raise StateError(f"log.npz['{key}'] must have shape {shape}, got {a.shape}")
    bad = ~np.isfinite(a)
    if bad.any():
        step = int(np.flatnonzero(bad.reshape(shape[0], -1).any(axis=1))[0])
        raise StateError(f"log.npz['{key}'] has non-finite entries (first at step {step})")
    return a


def load_run(run_dir: str | os.PathLike, source: str = "auto") -> RunLog:
    """Load ``scene.xml`` and the state arrays of ``log.npz`` (``source="npz"``) or of
    ``log.mcap`` (``"mcap"``: :func:`opspace.report.mcap.read_state`), checking every shape;
    ``"auto"`` takes log.npz if there is one, else log.mcap.

    Raises ModelLoadError (scene), ConfigError (missing log, bad source) or StateError (bad
    arrays).
    """
    if source not in ("auto", "npz", "mcap"):
        raise ConfigError(f"source must be 'auto', 'npz' or 'mcap', got {source!r}")
    model = load_model(run_dir)
    if source == "auto":
        source = "npz" if (Path(run_dir) / "log.npz").is_file() else "mcap"
    if source == "mcap":
        from opspace.report.mcap import MCAP_NAME, read_state

        log = read_state(Path(run_dir) / MCAP_NAME, model)
    else:
        log = load_log(run_dir, STATE_KEYS)
    for key in ("time", "qpos"):
        if key not in log:
            raise StateError(f"log.npz has no '{key}' array (has: {sorted(log)})")
    time = np.asarray(log["time"], dtype=np.float64).reshape(-1)
    T = time.shape[0]
    if T == 0:
        raise StateError("log.npz['time'] is empty")
    if not np.all(np.isfinite(time)):
        raise StateError("log.npz['time'] has non-finite entries")
    if T > 1 and np.any(np.diff(time) < 0):
        raise StateError("log.npz['time'] is not non-decreasing")
    qpos = _checked(log, "qpos", (T, model.nq))
    qvel = _checked(log, "qvel", (T, model.nv)) if "qvel" in log else None
    mocap_pos = mocap_quat = None
    if "mocap_pos" in log:
        mocap_pos = _checked(log, "mocap_pos", (T, model.nmocap, 3))
    if "mocap_quat" in log:
        mocap_quat = _checked(log, "mocap_quat", (T, model.nmocap, 4))
    return RunLog(model, time, qpos, qvel, mocap_pos, mocap_quat)


# --------------------------------------------------------------------------------------------
# Frame times
# --------------------------------------------------------------------------------------------


def frame_indices(
    time: np.ndarray, fps: float, max_seconds: float | None = None, speed: float = 1.0
) -> np.ndarray:
    """Log indices shown by a video at ``fps`` frames/s of wall time.

    Frame ``k`` shows run time ``t_k = time[0] + k · speed / fps`` for
    ``k = 0 … floor(D · fps / speed)``, ``D = min(time[-1] − time[0], max_seconds)`` [s]; each
    frame takes the logged step nearest to ``t_k``.  So a 1.0 s run at 30 fps has 31 frames.
    """
    if not (fps > 0 and math.isfinite(fps)):
        raise ConfigError(f"fps must be a positive finite number, got {fps}")
    if not (speed > 0 and math.isfinite(speed)):
        raise ConfigError(f"speed must be a positive finite number, got {speed}")
    if max_seconds is not None and not max_seconds >= 0:
        raise ConfigError(f"max_seconds must be >= 0, got {max_seconds}")
    time = np.asarray(time, dtype=np.float64).reshape(-1)
    duration = float(time[-1] - time[0])
    if max_seconds is not None:
        duration = min(duration, float(max_seconds))
    n = int(math.floor(duration * fps / speed + 1e-9)) + 1
    t = time[0] + np.arange(n) * (speed / fps)
    idx = np.clip(np.searchsorted(time, t), 1, max(len(time) - 1, 1))
    if len(time) == 1:
        return np.zeros(n, dtype=int)
    left = idx - 1
    nearer_left = (t - time[left]) <= (time[idx] - t)
    return np.where(nearer_left, left, idx).astype(int)


# --------------------------------------------------------------------------------------------
# Camera
# --------------------------------------------------------------------------------------------

CameraSpec = None | str | int | Mapping | mujoco.MjvCamera
#: how much wider than the robots' bounding spheres the ``"robots"`` camera frames
ROBOTS_MARGIN = 1.25


def _moving_geoms(model: mujoco.MjModel, robots_only: bool = False) -> np.ndarray:
    """Geoms on bodies that move: not welded to the world, or mocap (moving obstacles).
    ``robots_only``: the robots' geoms only (bodies that move and are not mocap), if any."""
    body = model.geom_bodyid
    weld = model.body_weldid[body]
    mocap = model.body_mocapid[weld] >= 0
    solid = model.geom_type != mujoco.mjtGeom.mjGEOM_PLANE
    if robots_only:
        robots = np.flatnonzero((weld != 0) & ~mocap & solid)
        if robots.size:
            return robots
    return np.flatnonzero(((weld != 0) | mocap) & solid)


def default_camera(
    model: mujoco.MjModel,
    run: RunLog | None = None,
    aspect: float = 4 / 3,
    samples: int = 40,
    margin: float = 1.08,
    *,
    steps=None,
    robots_only: bool = False,
) -> mujoco.MjvCamera:
    """A free camera that keeps every moving body (robots, mocap obstacles) in view all run long.

    Direction: the scene's own ``<visual><global azimuth elevation/>`` [deg] (camera forward
    ``f = (cos e cos a, cos e sin a, sin e)``).  Over ``samples`` logged states (or the log steps
    ``steps``) it collects the bounding spheres (``geom_xpos``, ``geom_rbound``) of the moving
    geoms (``robots_only``: of the robots', the moving bodies that are not mocap, if there are
    any); it looks at the centre
    of their bounding box and backs off to the smallest distance at which every sphere lies inside
    the view frustum: for a sphere at ``(x, y, z)`` in camera axes (z along ``f``) and radius
    ``r``, ``d ≥ (|y| + r / cos θ_v) / tan θ_v − z`` with ``θ_v = fovy / 2``, and the same with
    ``|x|`` and ``θ_h``, ``tan θ_h = aspect · tan θ_v``; then ``d`` is scaled by ``margin``.
    With nothing moving it frames the static geoms, or ``model.stat`` if there are none.
    """
    if not (aspect > 0 and math.isfinite(aspect)):
        raise ConfigError(f"aspect must be a positive finite number, got {aspect}")
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    az = math.radians(float(model.vis.global_.azimuth))
    el = math.radians(float(model.vis.global_.elevation))
    cam.azimuth = math.degrees(az)
    cam.elevation = math.degrees(el)
    forward = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    up = np.array([-math.sin(el) * math.cos(az), -math.sin(el) * math.sin(az), math.cos(el)])
    right = np.cross(forward, up)

    geoms = _moving_geoms(model, robots_only)
    if geoms.size == 0:
        geoms = np.flatnonzero(model.geom_type != mujoco.mjtGeom.mjGEOM_PLANE)
    if geoms.size == 0:
        cam.lookat[:] = model.stat.center
        half = math.radians(float(model.vis.global_.fovy)) / 2
        cam.distance = margin * max(float(model.stat.extent), 0.05) / math.sin(half)
        return cam
    data = mujoco.MjData(model)
    if run is None:
        steps = [0]
    elif steps is None:
        steps = np.unique(np.linspace(0, run.n_steps - 1, samples).astype(int))
    else:
        steps = [int(k) % run.n_steps for k in np.atleast_1d(steps)]
    centers, radii = [], []
    for k in steps:
        if run is not None:
            _set_state(model, data, run, int(k))
        mujoco.mj_kinematics(model, data)
        centers.append(data.geom_xpos[geoms].copy())
        radii.append(model.geom_rbound[geoms])
    c = np.concatenate(centers)
    r = np.maximum(np.concatenate(radii), 1e-3)
    lookat = 0.5 * ((c - r[:, None]).min(axis=0) + (c + r[:, None]).max(axis=0))
    rel = c - lookat
    x, y, z = rel @ right, rel @ up, rel @ forward
    tv = math.tan(math.radians(float(model.vis.global_.fovy)) / 2)
    th = aspect * tv
    need_v = (np.abs(y) + r * math.sqrt(1 + tv * tv)) / tv - z  # 1/cos θ = sqrt(1 + tan² θ)
    need_h = (np.abs(x) + r * math.sqrt(1 + th * th)) / th - z
    need_front = r - z + 0.05  # every sphere in front of the camera
    d = float(max(need_v.max(), need_h.max(), need_front.max(), 0.1))
    cam.lookat[:] = lookat
    cam.distance = margin * d
    return cam


def _world_camera(model: mujoco.MjModel) -> int | None:
    """Id of the first camera fixed in the world body, or None."""
    for i in range(model.ncam):
        if model.cam_bodyid[i] == 0:
            return i
    return None


def resolve_camera(
    model: mujoco.MjModel, camera: CameraSpec, run: RunLog | None = None, aspect: float = 4 / 3,
    steps=None,
) -> mujoco.MjvCamera | int:
    """Turn a camera spec into what ``Renderer.update_scene`` takes.

    ``None``: the scene's first world-fixed camera if it has one, else :func:`default_camera`.
    ``str``: a named camera (FrameNotFoundError if absent); ``"free"`` forces the automatic one
    (every moving body, all run long); ``"robots"`` frames the robots (:func:`default_camera`
    with ``robots_only``) at the log steps ``steps`` (default: all run long) a little wider
    (margin 1.25: what is around them shows).
    ``int``: a camera id.  ``Mapping``: the automatic free camera with any of ``lookat``,
    ``distance`` [m], ``azimuth`` / ``elevation`` [deg] overridden.  An ``MjvCamera`` is used as is.
    """
    if camera is None:
        cid = _world_camera(model)
        return cid if cid is not None else default_camera(model, run, aspect)
    if isinstance(camera, mujoco.MjvCamera):
        return camera
    if isinstance(camera, str):
        if camera == "free":
            return default_camera(model, run, aspect)
        if camera == "robots":
            return default_camera(model, run, aspect, margin=ROBOTS_MARGIN, steps=steps,
                                  robots_only=True)
        cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cid < 0:
            names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
            raise FrameNotFoundError(f"camera '{camera}' not in scene (cameras: {names})")
        return cid
    if isinstance(camera, (int, np.integer)) and not isinstance(camera, bool):
        if not 0 <= int(camera) < model.ncam:
            raise FrameNotFoundError(f"camera id {camera} out of range (scene has {model.ncam})")
        return int(camera)
    if isinstance(camera, Mapping):
        unknown = set(camera) - {"lookat", "distance", "azimuth", "elevation"}
        if unknown:
            raise ConfigError(f"camera dict has unknown keys {sorted(unknown)}")
        cam = default_camera(model, run, aspect)
        if "lookat" in camera:
            look = np.asarray(camera["lookat"], dtype=float)
            if look.shape != (3,) or not np.all(np.isfinite(look)):
                raise ConfigError(f"camera lookat must be 3 finite numbers, got {camera['lookat']}")
            cam.lookat[:] = look
        for key in ("distance", "azimuth", "elevation"):
            if key in camera:
                v = float(camera[key])
                if not math.isfinite(v) or (key == "distance" and v <= 0):
                    raise ConfigError(f"camera {key} must be finite (distance > 0), got {v}")
                setattr(cam, key, v)
        return cam
    raise ConfigError(f"camera must be None, a name, an id, a dict or MjvCamera; got {camera!r}")


# --------------------------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------------------------


def _set_state(model: mujoco.MjModel, data: mujoco.MjData, run: RunLog, k: int) -> None:
    data.time = run.time[k]
    data.qpos[:] = run.qpos[k]
    if run.qvel is not None:
        data.qvel[:] = run.qvel[k]
    if run.mocap_pos is not None:
        data.mocap_pos[:] = run.mocap_pos[k]
    if run.mocap_quat is not None:
        data.mocap_quat[:] = run.mocap_quat[k]


def even_size(width: int, height: int) -> tuple[int, int]:
    for name, v in (("width", width), ("height", height)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 16:
            raise ConfigError(f"{name} must be an integer >= 16 pixels, got {v!r}")
    return int(width) & ~1, int(height) & ~1


def ensure_headless_context() -> None:
    """If mujoco chose GLFW (MUJOCO_GL unset at import) but there is no display, use EGL."""
    try:
        from mujoco.rendering.classic import gl_context
    except ImportError:  # pragma: no cover - other mujoco layouts
        return
    ctx = getattr(gl_context, "GLContext", None)
    has_display = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if ctx is not None and ctx.__module__.startswith("mujoco.glfw") and not has_display:
        try:
            from mujoco.egl import GLContext as EGLContext
        except Exception as exc:  # pragma: no cover - depends on the machine
            raise ConfigError(
                "mujoco was imported with the GLFW backend and there is no display; "
                "set MUJOCO_GL=egl (or osmesa) before importing mujoco"
            ) from exc
        warnings.warn(
            "mujoco was imported before MUJOCO_GL was set and there is no display; "
            "rendering with EGL instead of GLFW",
            RuntimeWarning,
            stacklevel=3,
        )
        gl_context.GLContext = EGLContext


class Replayer:
    """Draws logged states of a run offscreen.  Use as a context manager (frees the GL context).

    ``frame(k)`` returns the (height, width, 3) uint8 RGB image of log step ``k``.
    ``shadow_size`` [px] / ``multisamples``: the rendering quality (None: the scene's own);
    ``steps``: the log steps the ``"robots"`` camera frames (see :func:`resolve_camera`).
    """

    def __init__(
        self,
        run: RunLog,
        width: int = 640,
        height: int = 480,
        camera: CameraSpec = None,
        *,
        shadow_size: int | None = None,
        multisamples: int | None = None,
        steps=None,
    ) -> None:
        self.run = run
        self.width, self.height = even_size(width, height)
        model = run.model
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), self.width)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), self.height)
        for name, v, lo in (("shadow_size", shadow_size, 0), ("multisamples", multisamples, 0)):
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, np.integer))
                                  or v < lo):
                raise ConfigError(f"{name} must be an integer >= {lo}, got {v!r}")
        if shadow_size is not None:
            model.vis.quality.shadowsize = int(shadow_size)
        if multisamples is not None:
            model.vis.quality.offsamples = int(multisamples)
        self.data = mujoco.MjData(model)
        self.camera = resolve_camera(model, camera, run, self.width / self.height, steps)
        ensure_headless_context()
        self.renderer = mujoco.Renderer(model, height=self.height, width=self.width)

    def frame(self, k: int) -> np.ndarray:
        if not -self.run.n_steps <= k < self.run.n_steps:
            raise ConfigError(f"step index {k} out of range for a log of {self.run.n_steps} steps")
        _set_state(self.run.model, self.data, self.run, int(k) % self.run.n_steps)
        mujoco.mj_forward(self.run.model, self.data)
        self.renderer.update_scene(self.data, camera=self.camera)
        return self.renderer.render().copy()

    def close(self) -> None:
        self.renderer.close()

    def __enter__(self) -> Replayer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _write_png(path: Path, image: np.ndarray) -> None:
    import imageio.v3 as iio

    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, image, extension=".png")


def render_frame(
    run_dir: str | os.PathLike,
    out: str | os.PathLike | None = None,
    index: int | None = None,
    at_time: float | None = None,
    width: int = VIDEO_SIZE[0],
    height: int = VIDEO_SIZE[1],
    camera: CameraSpec = "robots",
) -> Path:
    """Render one logged state of a run to a PNG (the report thumbnail by default).

    The step is ``index`` (negative counts from the end), or the step nearest ``at_time`` [s],
    or the last step.  ``camera`` (see :func:`resolve_camera`): by default the robots, framed as
    they are at that step.  ``out`` defaults to ``run_dir/thumbnail.png``.  The scene's own
    rendering quality.  Returns the PNG path.
    """
    run = load_run(run_dir)
    if index is not None and at_time is not None:
        raise ConfigError("give index or at_time, not both")
    if at_time is not None:
        k = int(np.argmin(np.abs(run.time - float(at_time))))
    else:
        k = -1 if index is None else int(index)
    out = Path(run_dir) / THUMBNAIL_NAME if out is None else Path(out)
    if not -run.n_steps <= k < run.n_steps:
        raise ConfigError(f"step index {k} out of range for a log of {run.n_steps} steps")
    with Replayer(run, width, height, camera, steps=[k]) as rep:
        image = rep.frame(k)
    _write_png(out, image)
    return out


def video_frames(run_dir: str | os.PathLike, fps: float = VIDEO_FPS,
                 max_seconds: float | None = None, speed: float = 1.0) -> int:
    """How many frames :func:`render_video` writes for ``run_dir`` (reads only ``time``)."""
    time = load_log(run_dir, ("time",)).get("time")
    if time is None or np.size(time) == 0:
        raise StateError(f"{Path(run_dir) / 'log.npz'} has no 'time' array")
    return len(frame_indices(time, fps, max_seconds, speed))


def render_video(
    run_dir: str | os.PathLike,
    out: str | os.PathLike | None = None,
    fps: int = VIDEO_FPS,
    width: int = VIDEO_SIZE[0],
    height: int = VIDEO_SIZE[1],
    camera: CameraSpec = "robots",
    max_seconds: float | None = None,
    speed: float = 1.0,
    source: str = "auto",
    progress=None,
) -> Path:
    """Replay ``run_dir`` (scene.xml + log.npz) into an H.264 MP4 (yuv420p); nothing re-simulated.

    Frames as in :func:`frame_indices` (``speed`` > 1 plays faster than real time;
    ``max_seconds`` [s of run time] cuts the video).  ``width``/``height`` [px] are rounded down
    to even numbers (yuv420p needs them).  ``camera``: see :func:`resolve_camera` (by default the
    robots, framed over the whole run).  Drawn with the scene's shadow map but at most
    :data:`VIDEO_SHADOW_SIZE`, and :data:`VIDEO_MULTISAMPLES`.  ``out`` defaults to
    ``run_dir/video.mp4``.  ``source``: the log to replay (see :func:`load_run`).
    ``progress``: called with 1 after each frame written.
    Returns the MP4 path.
    """
    import imageio_ffmpeg

    run = load_run(run_dir, source)
    idx = frame_indices(run.time, fps, max_seconds, speed)
    out = Path(run_dir) / VIDEO_NAME if out is None else Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.stem + ".part" + out.suffix)
    shadow = min(int(run.model.vis.quality.shadowsize), VIDEO_SHADOW_SIZE)
    with Replayer(run, width, height, camera, shadow_size=shadow,
                  multisamples=VIDEO_MULTISAMPLES, steps=idx) as rep:
        writer = imageio_ffmpeg.write_frames(
            str(tmp),
            size=(rep.width, rep.height),
            fps=fps,
            codec="libx264",
            pix_fmt_in="rgb24",
            pix_fmt_out="yuv420p",
            quality=None,
            macro_block_size=1,
            output_params=["-crf", "20", "-preset", "fast", "-movflags", "+faststart"],
            ffmpeg_log_level="error",
        )
        writer.send(None)  # start ffmpeg
        try:
            for k in idx:
                writer.send(np.ascontiguousarray(rep.frame(int(k))))
                if progress is not None:
                    progress(1)
        except BaseException:
            writer.close()
            tmp.unlink(missing_ok=True)
            raise
        writer.close()
    tmp.replace(out)
    return out
