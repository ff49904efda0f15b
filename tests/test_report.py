"""Tests of opspace.report: video replay, frames, plots, report.html, index.html.

Each run folder is built from a real MuJoCo simulation of a small inline pendulum (1 kHz).
"""

from __future__ import annotations

import base64
import io
import json
import math
import os
from html.parser import HTMLParser
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import imageio.v2 as imageio  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from opspace.errors import ConfigError, FrameNotFoundError, ModelLoadError, StateError  # noqa: E402
from opspace.report import (  # noqa: E402
    build_report,
    default_camera,
    format_value,
    frame_indices,
    load_run,
    make_plots,
    render_frame,
    render_video,
    unit_of,
    video_frames,
    write_index,
    write_report,
)
from opspace.report.video import resolve_camera  # noqa: E402

PENDULUM = """
<mujoco model="pendulum">
  <option timestep="0.001"/>
  <visual><global azimuth="90" elevation="-20"/><quality shadowsize="512"/></visual>
  <worldbody>
    <light pos="0 -1 3" dir="0 0.3 -1"/>
    <geom name="floor" type="plane" size="2 2 0.1" rgba="0.8 0.8 0.8 1"/>
    <CAMERA/>
    <body name="pole" pos="0 0 1">
      <joint name="hinge" type="hinge" axis="0 1 0" damping="0.02"/>
      <geom type="capsule" fromto="0 0 0 0 0 -0.6" size="0.04" rgba="0.8 0.2 0.2 1"/>
      <geom type="sphere" pos="0 0 -0.6" size="0.08" rgba="0.2 0.3 0.8 1"/>
    </body>
    <body name="obstacle" mocap="true" pos="0.7 0 0.3">
      <geom type="box" size="0.1 0.1 0.1" rgba="0.2 0.7 0.3 1" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator><motor joint="hinge"/></actuator>
</mujoco>
"""
SIDE_CAMERA = '<camera name="side" pos="0 -3 0.8" xyaxes="1 0 0 0 0.2 1"/>'
W, H, FPS = 160, 120, 30
STEPS = 500  # 0.5 s at 1 kHz

METRICS = {
    "max_ee_err_m": 0.012345,
    "settle_time_s": 0.25,
    "peak_torque_nm": 3.5,
    "passed": True,
    "n_steps": STEPS,
    "controller": "pd",
}


def make_run(
    run_dir: Path, *, moving: bool = True, mocap_moving: bool = True, camera: bool = True
) -> Path:
    """Simulate the pendulum and write a complete run folder (scene, log, metrics, meta)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    xml = PENDULUM.replace("<CAMERA/>", SIDE_CAMERA if camera else "")
    (run_dir / "scene.xml").write_text(xml)
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    d.qpos[0] = 1.2 if moving else 0.0
    T = STEPS
    log = {k: [] for k in ("time", "qpos", "qvel", "tau", "ee_err", "base_xy", "mocap_pos",
                           "mocap_quat")}
    for k in range(T):
        if mocap_moving:
            d.mocap_pos[0] = [0.7 - 1.2 * k / T, 0.0, 0.3]
        log["time"].append(d.time)
        log["qpos"].append(d.qpos.copy())
        log["qvel"].append(d.qvel.copy())
        log["mocap_pos"].append(d.mocap_pos.copy())
        log["mocap_quat"].append(d.mocap_quat.copy())
        d.ctrl[0] = 0.0
        log["tau"].append(d.ctrl.copy())
        log["ee_err"].append(abs(math.sin(d.qpos[0])) * 0.6)
        log["base_xy"].append([0.6 * math.sin(d.qpos[0]), -0.6 * math.cos(d.qpos[0])])
        if moving:
            mujoco.mj_step(m, d)
        else:
            d.time += m.opt.timestep
    arrays = {k: np.asarray(v, dtype=float) for k, v in log.items()}
    arrays["plan_xy"] = np.stack([np.linspace(0, 0.5, T), np.zeros(T)], axis=1)
    np.savez(run_dir / "log.npz", **arrays)
    (run_dir / "metrics.json").write_text(json.dumps(METRICS))
    meta = {
        "scenario": "pendulum",
        "title": "Swinging pendulum",
        "description": "A pendulum released from 1.2 rad swings under gravity.\n\n"
        "A mocap box slides past it.",
        "parameters": {"seed": 7, "duration_s": 0.5, "gains": {"kp": 100.0}},
        "plots": [
            {"file": "ee_error.png", "title": "Tip error", "ylabel": "error [mm]",
             "series": [{"key": "ee_err", "label": "|e|", "scale": 1000.0}], "hline": 100.0},
            {"file": "state.png", "title": "State", "ylabel": "rad, rad/s",
             "series": [{"key": "qpos", "column": 0, "label": "q"},
                        {"key": "qvel", "label": "q̇", "style": "--"}]},
            {"type": "xy", "file": "path.png", "title": "Tip path",
             "paths": [{"key": "plan_xy", "label": "planned", "style": "--"},
                       {"key": "base_xy", "label": "executed"}],
             "circles": [{"center": [0.3, -0.5], "radius": 0.1, "label": "obstacle"}]},
        ],
        "key_metrics": ["max_ee_err_m", "settle_time_s"],
    }
    (run_dir / "meta.json").write_text(json.dumps(meta))
    return run_dir


def decode(path: Path) -> list[np.ndarray]:
    with imageio.get_reader(str(path), "ffmpeg") as r:
        return [np.asarray(f) for f in r]


def render_direct(run_dir: Path, k: int, camera) -> np.ndarray:
    """Render step k of a run with plain MuJoCo, independent of opspace.report."""
    m = mujoco.MjModel.from_xml_path(str(run_dir / "scene.xml"))
    d = mujoco.MjData(m)
    with np.load(run_dir / "log.npz") as log:
        d.qpos[:] = log["qpos"][k]
        d.qvel[:] = log["qvel"][k]
        d.mocap_pos[:] = log["mocap_pos"][k]
        d.mocap_quat[:] = log["mocap_quat"][k]
    mujoco.mj_forward(m, d)
    with mujoco.Renderer(m, H, W) as r:
        r.update_scene(d, camera=camera)
        return r.render().copy()


class Tags(HTMLParser):
    def __init__(self):
        super().__init__()
        self.tags: list[tuple[str, dict]] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))

    def of(self, name):
        return [a for t, a in self.tags if t == name]


def parse(path: Path) -> Tags:
    p = Tags()
    p.feed(path.read_text(encoding="utf-8"))
    return p


def is_png(data: bytes) -> bool:
    return data[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("runs")
    make_run(root / "pendulum")
    make_run(root / "static", moving=False, mocap_moving=False)
    make_run(root / "mocap_only", moving=False, mocap_moving=True)
    make_run(root / "nocam", camera=False)
    return root


# ------------------------------------------------------------------------------ frame times


def test_frame_indices_count_and_nearest():
    t = np.arange(1001) * 1e-3  # 1.0 s at 1 kHz
    idx = frame_indices(t, 30)
    assert len(idx) == 31
    np.testing.assert_array_equal(idx, np.round(np.arange(31) / 30 * 1000).astype(int))
    assert len(frame_indices(t, 30, speed=2.0)) == 16
    assert len(frame_indices(t, 30, max_seconds=0.5)) == 16
    assert len(frame_indices(t[:1], 30)) == 1
    with pytest.raises(ConfigError):
        frame_indices(t, 0)


# ------------------------------------------------------------------------------ video


def test_video_decodes_to_expected_frames_and_moves(runs):
    run = runs / "pendulum"
    counted = []
    out = render_video(run, fps=FPS, width=W, height=H, progress=counted.append)
    assert out == run / "video.mp4" and out.stat().st_size > 0
    frames = decode(out)
    expected = math.floor((STEPS - 1) * 1e-3 * FPS + 1e-9) + 1
    assert expected == 15
    assert len(frames) == expected == sum(counted) == video_frames(run, fps=FPS)
    assert all(f.shape == (H, W, 3) for f in frames)
    diffs = [np.abs(frames[0].astype(int) - f.astype(int)).mean() for f in frames[1:]]
    assert max(diffs) > 2.0  # the pendulum swings: the picture changes


def test_video_pool_renders_each_run_as_render_video_does_and_counts_its_frames(runs, tmp_path):
    import shutil

    from opspace.report.pool import VideoPool

    dirs = []
    for name in ("pendulum", "nocam"):
        shutil.copytree(runs / name, tmp_path / name)
        (tmp_path / name / "video.mp4").unlink(missing_ok=True)
        write_report(tmp_path / name)  # as a scenario leaves it: a report without its video
        dirs.append(tmp_path / name)
    with VideoPool(2, expected_frames=40, progress=False) as pool:
        for d in dirs:
            pool.submit(d, announced=20, fps=FPS, width=W, height=H)
    assert pool.frames_done == sum(video_frames(d, fps=FPS) for d in dirs) == 30
    for d in dirs:
        here = render_video(d, tmp_path / f"{d.name}-here.mp4", fps=FPS, width=W, height=H)
        a, b = decode(d / "video.mp4"), decode(here)
        assert len(a) == len(b) == 15
        assert max(np.abs(x.astype(int) - y.astype(int)).mean() for x, y in zip(a, b, strict=True)) < 0.05
        (video,) = parse(d / "report.html").of("video")  # the report now shows it
        assert video["src"] == "video.mp4"


def test_static_log_gives_identical_frames(runs):
    frames = decode(render_video(runs / "static", fps=FPS, width=W, height=H))
    assert len(frames) == 15
    ref = frames[0].astype(int)
    for f in frames[1:]:
        # H.264 noise only: a few pixels (≤ 0.2 %, on the edges, which are not antialiased in
        # videos) may be off by more than 3 levels, the picture on average by < 0.05
        d = np.abs(f.astype(int) - ref)
        assert (d.max(-1) > 3).mean() <= 0.002 and d.mean() < 0.05


def test_mocap_is_replayed(runs):
    frames = decode(render_video(runs / "mocap_only", fps=FPS, width=W, height=H))
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 0.5


def test_odd_size_rounded_to_even_and_max_seconds(runs, tmp_path):
    out = render_video(runs / "pendulum", tmp_path / "v.mp4", fps=10, width=161, height=121,
                       max_seconds=0.2)
    frames = decode(out)
    assert len(frames) == 3 and frames[0].shape == (120, 160, 3)


# ------------------------------------------------------------------------------ frames


@pytest.mark.parametrize("k", [0, 137, STEPS - 1])
def test_rendered_frame_matches_direct_render(runs, tmp_path, k):
    run = runs / "pendulum"
    png = render_frame(run, tmp_path / f"f{k}.png", index=k, width=W, height=H, camera="side")
    img = imageio.imread(png)
    np.testing.assert_array_equal(img, render_direct(run, k, "side"))
    if k:
        assert not np.array_equal(img, render_direct(run, 0, "side"))


def _geom_ids(m, d, cam) -> np.ndarray:
    """(H, W) id of the geom each pixel shows (-1: none), from MuJoCo's segmentation render."""
    with mujoco.Renderer(m, H, W) as r:
        r.enable_segmentation_rendering()
        r.update_scene(d, camera=cam)
        seg = r.render()
    return np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)


def test_camera_none_is_the_scene_camera_and_the_default_frames_the_robot(runs, tmp_path):
    # camera=None: the scene's world camera
    img = imageio.imread(render_frame(runs / "pendulum", tmp_path / "a.png", index=50,
                                      width=W, height=H, camera=None))
    np.testing.assert_array_equal(img, render_direct(runs / "pendulum", 50, "side"))
    # the default ("robots"): the robot's geoms (the pole's; not the mocap box) all in view at
    # that step, none touching the border, and large: spanning > 45 % of the width or height
    run = load_run(runs / "pendulum")
    m = run.model
    robot = {g for g in range(m.ngeom) if m.body_mocapid[m.geom_bodyid[g]] < 0
             and m.geom_bodyid[g] != 0}
    assert len(robot) == 2
    for k in (0, 250, STEPS - 1):
        img = imageio.imread(render_frame(runs / "pendulum", tmp_path / f"r{k}.png", index=k,
                                          width=W, height=H))
        cam = resolve_camera(m, "robots", run, W / H, [k])
        d = mujoco.MjData(m)
        d.qpos[:] = run.qpos[k]
        d.mocap_pos[:] = run.mocap_pos[k]
        mujoco.mj_forward(m, d)
        with mujoco.Renderer(m, H, W) as r:  # the PNG is what this camera shows
            r.update_scene(d, camera=cam)
            np.testing.assert_array_equal(img, r.render())
        ids = _geom_ids(m, d, cam)
        border = set(np.concatenate([ids[0], ids[-1], ids[:, 0], ids[:, -1]]).tolist())
        assert set(np.unique(ids).tolist()) >= robot and not robot & border, k
        rr, cc = np.nonzero(np.isin(ids, list(robot)))
        assert np.ptp(rr) > 0.45 * H or np.ptp(cc) > 0.45 * W, (k, np.ptp(rr), np.ptp(cc))
    # no camera: the automatic free camera frames every moving geom at every step, tightly
    run = load_run(runs / "nocam")
    m = run.model
    cam = default_camera(m, run, aspect=W / H)
    moving = set(range(1, m.ngeom))  # geom 0 is the floor
    d = mujoco.MjData(m)
    seen, rows, cols = set(), [], []
    with mujoco.Renderer(m, H, W) as r:
        r.enable_segmentation_rendering()
        for k in range(0, STEPS, 25):
            d.qpos[:] = run.qpos[k]
            d.mocap_pos[:] = run.mocap_pos[k]
            mujoco.mj_forward(m, d)
            r.update_scene(d, camera=cam)
            seg = r.render()
            ids = np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)
            border = np.concatenate([ids[0], ids[-1], ids[:, 0], ids[:, -1]])
            assert not moving & set(border.tolist()), f"step {k}: a moving geom leaves the view"
            mask = np.isin(ids, list(moving))
            seen |= set(np.unique(ids[mask]).tolist())
            rr, cc = np.nonzero(mask)
            rows += [rr.min(), rr.max()]
            cols += [cc.min(), cc.max()]
    assert seen == moving
    assert (max(rows) - min(rows)) > 0.6 * H or (max(cols) - min(cols)) > 0.6 * W
    img = imageio.imread(render_frame(runs / "nocam", tmp_path / "b.png", width=W, height=H))
    assert img.shape == (H, W, 3) and img.std() > 5


def test_bad_inputs_raise_typed_errors(runs, tmp_path):
    with pytest.raises(FrameNotFoundError, match="nosuch"):
        render_frame(runs / "pendulum", tmp_path / "x.png", camera="nosuch")
    with pytest.raises(ModelLoadError, match="scene.xml"):
        render_video(tmp_path)
    bad = tmp_path / "bad"
    make_run(bad, moving=False, mocap_moving=False)
    with np.load(bad / "log.npz") as log:
        arrays = dict(log)
    arrays["qpos"] = arrays["qpos"][:, :0]
    np.savez(bad / "log.npz", **arrays)
    with pytest.raises(StateError, match="qpos"):
        render_video(bad)
    arrays["qpos"] = np.full((STEPS, 1), np.nan)
    np.savez(bad / "log.npz", **arrays)
    with pytest.raises(StateError, match="non-finite"):
        load_run(bad)


# ------------------------------------------------------------------------------ plots


def test_plots_from_specs(runs, tmp_path):
    files = make_plots(runs / "pendulum")
    assert [f.name for f in files] == ["ee_error.png", "state.png", "path.png"]
    for f in files:
        img = imageio.imread(f)
        assert is_png(f.read_bytes()) and img.shape[0] > 100 and img.shape[1] > 100
    with pytest.raises(ConfigError, match="nosuch"):
        make_plots(runs / "pendulum", [{"file": "x.png", "series": [{"key": "nosuch"}]}])
    with pytest.raises(ConfigError, match="column"):
        make_plots(runs / "pendulum",
                   [{"file": "x.png", "series": [{"key": "qpos", "column": 5}]}])
    with pytest.raises(ConfigError, match="type"):
        make_plots(runs / "pendulum", [{"type": "pie", "file": "x.png"}])


# ------------------------------------------------------------------------------ html


def test_units_and_formatting():
    assert unit_of("max_ee_err_m") == "m" and unit_of("settle_time_s") == "s"
    assert unit_of("peak_torque_nm") == "N·m" and unit_of("tip_speed_m_s") == "m/s"
    assert unit_of("max_force_n") == "N" and unit_of("angle_deg") == "°"
    assert unit_of("n_steps") == "" and unit_of("m") == ""
    assert format_value(0.012345) == "0.012345" and format_value(600.0) == "600"
    assert format_value(True) == "true" and format_value(float("nan")) == "NaN"


def test_report_is_self_contained(runs):
    run = runs / "pendulum"
    render_video(run, fps=FPS, width=W, height=H)
    page = write_report(run)
    assert page == run / "report.html"
    text = page.read_text(encoding="utf-8")
    for v in METRICS.values():
        assert f">{'✔ ' if v is True else ''}{format_value(v)}<" in text
    for k in METRICS:
        assert k in text
    assert "<td class='unit'>m</td>" in text and "<td class='unit'>N·m</td>" in text
    assert "Swinging pendulum" in text and "mocap box slides past" in text
    assert "gains.kp" in text and ">7<" in text
    assert "http://" not in text and "https://" not in text and "<link" not in text
    assert "<script" not in text
    tags = parse(page)
    imgs = tags.of("img")
    assert len(imgs) == 3  # one per plot spec; the thumbnail is the video poster
    for a in imgs:
        assert a["src"].startswith("data:image/png;base64,")
        data = base64.b64decode(a["src"].split(",", 1)[1], validate=True)
        assert is_png(data)
        assert imageio.imread(io.BytesIO(data)).ndim == 3
    (video,) = tags.of("video")
    assert (run / video["src"]).is_file()
    assert is_png(base64.b64decode(video["poster"].split(",", 1)[1]))


def test_index_links_resolve(runs):
    for name in ("static", "nocam"):
        build_report(runs / name, video=False, width=W, height=H)
    index = write_index(runs)
    tags = parse(index)
    refs = [a["href"] for a in tags.of("a")] + [a["src"] for a in tags.of("img")]
    assert refs
    for ref in refs:
        assert not ref.startswith(("http:", "https:", "data:"))
        assert (index.parent / ref).is_file(), ref
    linked = {(index.parent / a["href"]).resolve() for a in tags.of("a")}
    reports = {p.resolve() for p in runs.rglob("report.html")}
    assert reports and linked == reports
    text = index.read_text(encoding="utf-8")
    assert "0.012345" in text and "badge pass" in text
