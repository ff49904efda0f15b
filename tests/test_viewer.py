"""The viewer without a browser: live-session protocol, reach adapter, scene colours, the viser
app's pacing, recording and replay (a real viser server on a free port, no client)."""

from __future__ import annotations

import contextlib
import socket
import threading
import time

import mujoco
import numpy as np
import pytest

from opspace import robots
from opspace.errors import ConfigError, FrameNotFoundError
from opspace.sim import Plant
from opspace.viewer.live import LiveSession, StripVisual, Visuals, mocap_draggables
from opspace.viewer.scene import (
    OBSTACLE_COLOR,
    PERSON_COLOR,
    ROBOT_COLORS,
    body_roles,
    robot_prefixes,
)

viser = pytest.importorskip("viser", reason="the viewer needs viser (pip install viser==1.1.1)")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def room():
    return Plant(robots.platform_room(
        poses=[(-1.0, 0.0, 0.0), (1.0, 0.0, np.pi)],
        obstacles=[robots.Obstacle("obstacle1", (0.0, 1.0, 0.5))], people=[("person1", (0, -1))]))


# --------------------------------------------------------------------------------------------
# protocol
# --------------------------------------------------------------------------------------------


def test_default_draggables_are_the_mocap_obstacles_and_people(room):
    room.reset("home")
    d = {x.name: x for x in mocap_draggables(room.model, room.data)}
    assert set(d) == {"obstacle1", "person1"}
    assert d["obstacle1"].kind == "obstacle" and d["person1"].kind == "person"
    np.testing.assert_allclose(d["obstacle1"].position, [0.0, 1.0, 0.5])


def test_base_session_moves_a_mocap_obstacle_and_checks_input(room):
    room.reset("home")
    s = LiveSession(room, name="t")
    s.move_obstacle("obstacle1", [0.3, 0.2, 0.9])
    bid = room.body_id("obstacle1")
    np.testing.assert_allclose(room.data.xpos[bid], [0.3, 0.2, 0.9])  # kinematics updated
    with pytest.raises(FrameNotFoundError):
        s.move_obstacle("platform1/base", [0, 0, 0])
    with pytest.raises(ConfigError):
        s.move_obstacle("obstacle1", [0, np.nan, 0])
    with pytest.raises(NotImplementedError):
        s.step()
    with pytest.raises(ConfigError):
        LiveSession(room, name="bad", control_dt=0.0)


# --------------------------------------------------------------------------------------------
# reach adapter
# --------------------------------------------------------------------------------------------


def test_reach_session_tracks_the_scenario_line_then_the_dragged_goal():
    from opspace.scenarios import reach
    from opspace.viewer.sessions import ReachLive, live_factory

    assert live_factory("reach") is ReachLive
    s = ReachLive(None)
    for _ in range(300):
        s.step()
    assert s.time == pytest.approx(0.3)
    sig = s.signals()
    assert sig["ee_err_mm"] < 5.0 and 0 < sig["force_n"] < 500
    vis = s.visuals()
    assert {f.name for f in vis.frames} == {"effector", "target"}
    assert vis.arrows[0].vectors.shape == (1, 3)
    (goal,) = s.obstacles()
    assert goal.kind == "target"
    np.testing.assert_allclose(goal.position, s.x0 + reach.MOVE)
    # drag the goal: clipped into the room, then the target converges to it smoothly
    s.move_obstacle("goal", [9.0, 0.0, 3.0])
    assert s.goal[0] < 4.0 and s.goal[2] <= 1.6
    far = s.x0 + np.array([0.3, -0.3, -0.1])
    s.move_obstacle("goal", far)
    a_prev = s.ad.copy()
    jumps = []
    for _ in range(4000):
        s.step()
        jumps.append(np.linalg.norm(s.ad - a_prev))
        a_prev = s.ad.copy()
    assert np.linalg.norm(s.xd - far) < 0.01
    assert max(jumps) < 0.05  # continuous target acceleration (m/s² per ms)
    assert "effector at (" in s.status()


def test_live_factory_finds_module_live_and_rejects_unknown_targets():
    from opspace.scenarios import avoid
    from opspace.viewer.sessions import ADAPTERS, live_factory

    assert live_factory("avoid") is avoid.live  # the scenario module's own live()
    assert live_factory("avoid-person") is ADAPTERS["avoid-person"]
    with pytest.raises(ConfigError):
        live_factory("no-such-scenario")


# --------------------------------------------------------------------------------------------
# avoid live: the batch run's session, with a person dragging things
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def avoid_pair():
    """Two ``avoid`` sessions 3 s in: one left to its script, one with platform 2 dragged at
    t = 0 to (0, −0.7), beside platform 1's path; with each strip's largest deviation from the
    plan over t ∈ [0, 1.5] s, sampled every 50 ms (before the strip starts to meet the scripted
    platform 2 where it will be)."""
    from opspace.scenarios import RunConfig, avoid

    left, dragged = (avoid.live(RunConfig(out="unused")) for _ in range(2))
    dragged.move_obstacle("platform2", [0.0, -0.7, 0.6])
    dev = np.zeros(2)
    for k in range(60):
        for s in (left, dragged):
            for _ in range(50):
                s.step()
        if k < 30:
            dev = np.maximum(dev, [left.deviation(), dragged.deviation()])
    return left, dragged, tuple(dev)


def test_avoid_session_drag_bends_the_strip_where_the_script_does_not(avoid_pair):
    """Same scenario, same seed: the only difference is where platform 2 goes. Left to its
    script it waits at the wall until 1.33 s and is then still > 1.9 m from the path: the strip
    stays straight. Dragged, it heads for the path at 0.8 m/s and the strip, meeting it where it
    will be, bends away by more than platform 1's chassis half-width (0.35 m) — the difference
    of the two maxima, ~1 m, decided against 0.5 m."""
    _, dragged, (left_dev, dragged_dev) = avoid_pair
    assert left_dev < 1e-6  # platform 2 still > 1.9 m from the path: a straight strip
    assert dragged_dev - left_dev > 0.5
    # the strip's configurations are what the status reports and what is drawn
    vis = dragged.visuals()
    pts = dragged.s.kin.points(dragged.s.strip.Q)
    assert vis.strips[0].points.shape[1:] == pts.shape[1:]
    np.testing.assert_allclose(vis.strips[0].points[0], pts[0])
    np.testing.assert_allclose(vis.strips[0].points[-1], pts[-1])
    assert f"{dragged.s.strip.n} configurations" in dragged.status()


def test_avoid_session_perceives_platform2_where_it_was_dragged(avoid_pair):
    _, dragged, _ = avoid_pair
    s = dragged.s
    m, d = s.plant.model, s.plant.data
    base = d.xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "platform2/base")]
    assert np.linalg.norm(base[:2] - [0.0, -0.7]) < 0.05  # MuJoCo: it went there
    obs = s._perceive()  # the robot's sensing: platform 2's hull spheres first
    n2 = s.perception.hulls[0].n_spheres
    c = obs.sphere_centres[:n2]
    assert np.linalg.norm(c[:, :2].mean(axis=0) - base[:2]) < 0.35
    f = s.drags["platform2"]  # a follower: continuous pose, known velocity
    np.testing.assert_allclose(s.port2.q()[:2], f.x, atol=0.03)
    with pytest.raises(ConfigError):
        dragged.move_obstacle("platform2", [np.nan, 0.0, 0.0])
    with pytest.raises(FrameNotFoundError):
        dragged.move_obstacle("obstacle7", [0.0, 0.0, 0.5])


def test_dragged_person_speed_counts_in_speed_and_separation_monitoring():
    from opspace.scenarios import avoid_person
    from opspace.strips.scenario import DRAG_LIMITS, AvoidanceSession

    s = AvoidanceSession(avoid_person.spec(0), record=False)
    iso = s.executor.ssm.v_human
    s.drag("person1", [-1.0, 2.0, 0.0])  # far: the follower runs at its speed cap
    v_h, v_f = [], []
    for _ in range(900):
        s.step()
        v_h.append(s.executor.ssm.v_human)
        v_f.append(float(np.linalg.norm(s.drags["person1"].v)))
    v_h, v_f = np.array(v_h), np.array(v_f)
    assert v_f.max() == pytest.approx(DRAG_LIMITS["person"][0], rel=1e-6) and v_f.max() > iso
    np.testing.assert_allclose(v_h, np.maximum(iso, v_f), rtol=1e-12)  # max(ISO, measured)
    pid = s.plant.mocap_id("person1")
    assert s.plant.data.mocap_pos[pid][2] == pytest.approx(s.movers["person1"][2])  # on the floor


# --------------------------------------------------------------------------------------------
# scene
# --------------------------------------------------------------------------------------------


def test_colours_per_robot_person_and_obstacle(room):
    m = room.model
    assert robot_prefixes(m) == ["platform1/", "platform2/"]
    roles = body_roles(m)

    def role(name):
        return roles[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)]

    assert role("platform1/link3").color == ROBOT_COLORS[0]
    assert role("platform2/link3").color == ROBOT_COLORS[1]
    assert role("platform1/base").color == role("platform1/link6").color
    assert role("person1").color == PERSON_COLOR and role("person1").kind == "person"
    assert role("obstacle1").color == OBSTACLE_COLOR
    assert role("walls").kind == "static"
    assert len({PERSON_COLOR, OBSTACLE_COLOR, *ROBOT_COLORS[:2]}) == 4


class _Band(LiveSession):
    """Minimal session: a 3 × 2 strip that slides along x (m/s) as time goes."""

    def __init__(self, plant):
        super().__init__(plant, name="band", description="a test band", control_dt=0.002)

    def step(self):
        self.plant.step(2)

    def visuals(self):
        x = np.linspace(0, 1, 3)[:, None] + self.time
        pts = np.stack(np.broadcast_arrays(x, 0 * x + np.array([0.0, 0.5]), 0 * x + 1.0), -1)
        radii = np.full((3, 2), 0.2)
        radii[0, 0] = np.nan  # absent control point: skipped
        return Visuals(strips=[StripVisual("band", pts, radii, robot="platform1/")])

    def signals(self):
        return {"x": self.time}


def test_live_viewer_paces_draws_records_and_saves(tmp_path):
    from opspace.scenarios import RunConfig
    from opspace.viewer.app import LiveViewer

    def factory(cfg):
        p = Plant(robots.platform_room(poses=[(-1.0, 0.0, 0.0)]))
        p.model.opt.gravity[:] = 0.0
        p.reset("home")
        return _Band(p)

    v = LiveViewer(factory, RunConfig(out=tmp_path), port=_free_port(), duration=0.6,
                   out_dir=tmp_path, wait_for_client=False)
    try:
        th = threading.Thread(target=v.run, daemon=True)
        v.commands.put(("record", None, False))  # "stop" while not recording: nothing
        v.commands.put(("record", None, True))
        v.commands.put(("record", None, True))  # a second "start" (a late click): nothing
        th.start()
        t0 = time.perf_counter()
        while not v.duration_reached and time.perf_counter() - t0 < 30:
            time.sleep(0.05)
        wall = time.perf_counter() - t0
        assert v.duration_reached and v.session.time == pytest.approx(0.6, abs=0.003)
        assert wall > 0.45  # paced to real time, not as fast as possible
        assert v.behind >= 0.0
        names = set(v.layer._nodes)
        assert {"/visuals/strip/band/points", "/visuals/strip/band/bubbles",
                "/visuals/strip/band/tunnel", "/visuals/strip/band/configurations"} <= names
        v.commands.put(("record", None, False))  # stop and save
        v.commands.put(("snapshot", None))
        t0 = time.perf_counter()
        while len(v.saved) < 3 and time.perf_counter() - t0 < 30:
            time.sleep(0.05)
        kinds = sorted(p.suffix for p in v.saved)
        assert kinds == [".html", ".html", ".viser"], v.saved
        page = next(p for p in v.saved if p.suffix == ".html").read_text()
        assert "__VISER_EMBED_DATA__" in page
        assert "moved up to" in v.status_md.content and "centroid" in v.status_md.content
        # step and pause controls
        v.commands.put(("step", "10 ms"))
        time.sleep(0.3)
        assert v.session.time == pytest.approx(0.61, abs=0.003)
    finally:
        v.stop()
        th.join(10)


class _Slow(_Band):
    """A session that cannot keep real time on any computer: each 2 ms period busy-waits 6 ms of
    its thread's CPU time, so it simulates at most 1/3 of real time (less on a loaded machine)."""

    def step(self):
        end = time.thread_time() + 0.006
        while time.thread_time() < end:
            pass
        super().step()


def _band_viewer(tmp_path, session_cls, lines):
    from opspace.scenarios import RunConfig
    from opspace.viewer.app import LiveViewer

    def factory(cfg):
        p = Plant(robots.platform_room(poses=[(-1.0, 0.0, 0.0)]))
        p.model.opt.gravity[:] = 0.0
        p.reset("home")
        return session_cls(p)

    return LiveViewer(factory, RunConfig(out=tmp_path), port=_free_port(), out_dir=tmp_path,
                      log=lines.append)


@contextlib.contextmanager
def _connect(v, *, draws: bool = True):
    """What a browser does when it opens the viewer: a websocket connection and its camera
    (viser counts a client as connected at its first ``ViewerCameraMessage``), then, if
    ``draws``, an answer to every render request (a grey JPEG of the size asked).  Yields the
    list of the render requests received."""
    import imageio.v3 as iio
    import msgspec
    import zstandard
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    requests: list[dict] = []

    def answer(ws) -> None:  # viser's wire format: sizes, zstd msgpack, binary buffers
        try:
            while True:
                raw = ws.recv()
                size, csize = (int.from_bytes(raw[i:i + 8], "little") for i in (0, 8))
                inner = zstandard.ZstdDecompressor().decompress(raw[16:16 + csize],
                                                                max_output_size=size)
                for m in msgspec.msgpack.decode(inner)["messages"]:
                    if m.get("type") != "GetRenderRequestMessage":
                        continue
                    requests.append(m)
                    if draws:
                        img = np.full((m["height"], m["width"], 3), 128, np.uint8)
                        ws.send(msgspec.msgpack.encode({
                            "type": "GetRenderResponseMessage", "render_uuid": m["render_uuid"],
                            "payload": iio.imwrite("<bytes>", img, extension=".jpeg")}))
        except ConnectionClosed:
            return

    with connect(f"ws://127.0.0.1:{v.server.get_port()}",
                 subprotocols=[f"viser-v{viser.__version__}"], open_timeout=30) as ws:
        threading.Thread(target=answer, args=(ws,), daemon=True).start()
        ws.send(msgspec.msgpack.encode({
            "type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0],
            "position": [0.0, -5.0, 5.0], "fov": 0.9, "near": 0.01, "far": 100.0,
            "image_height": 480, "image_width": 640, "look_at": [0.0, 0.0, 0.0],
            "up_direction": [0.0, 0.0, 1.0]}))
        yield requests


def _wait(cond, what: str, timeout: float = 60.0) -> None:
    end = time.perf_counter() + timeout
    while not cond():
        assert time.perf_counter() < end, what
        time.sleep(0.05)


def test_live_viewer_starts_when_the_first_browser_connects(tmp_path):
    lines: list[str] = []
    v = _band_viewer(tmp_path, _Band, lines)
    th = threading.Thread(target=v.run, daemon=True)
    try:
        th.start()
        _wait(lambda: "waiting for a browser" in v.clock_md.content, "no 'waiting' status")
        time.sleep(1.0)  # serving, drawing, but no browser: nothing simulated
        assert v.session.time == 0.0 and not v.started and v.steps == 0
        with _connect(v) as requests:
            _wait(lambda: v.session.time > 0.2, "the simulation did not start on connect")
            assert len(requests) == 1, requests  # it asked the page for one frame, and got it
            assert v.started and any("a browser connected; the page drew the scene" in x
                                     for x in lines), lines
            # paced: never faster than real time (the catch-up allowance aside)
            _wait(lambda: v.realtime_ratio == v.realtime_ratio, "no real-time ratio measured")
            assert v.realtime_ratio <= 1.0 + 2 * 0.1 / 4.0, v.realtime_ratio
    finally:
        v.stop()
        th.join(10)


def test_live_viewer_waits_for_the_page_to_draw_or_for_its_timeout(tmp_path):
    """A page that connects but draws nothing (still loading): nothing is simulated until it
    draws or ``ready_timeout`` passes; then the simulation starts, and stdout says why."""
    lines: list[str] = []
    v = _band_viewer(tmp_path, _Band, lines)
    v.ready_timeout = 2.0
    th = threading.Thread(target=v.run, daemon=True)
    try:
        th.start()
        with _connect(v, draws=False) as requests:
            _wait(lambda: requests, "no render request")
            time.sleep(0.5)
            assert v.session.time == 0.0 and not v.started
            _wait(lambda: v.session.time > 0.1, "the simulation did not start after the timeout")
            assert any("did not draw a frame within 2 s" in x for x in lines), lines
    finally:
        v.stop()
        th.join(10)


def test_live_viewer_says_when_it_cannot_keep_real_time(tmp_path):
    import re

    lines: list[str] = []
    v = _band_viewer(tmp_path, _Slow, lines)
    th = threading.Thread(target=v.run, daemon=True)
    try:
        th.start()
        with _connect(v):
            _wait(lambda: any("NOT real time" in x for x in lines), "no 'NOT real time' line",
                  timeout=90)
            line = next(x for x in lines if "NOT real time" in x)
            ratio = float(re.search(r"NOT real time: (\d+\.\d+)× real time", line).group(1))
            # the measured ratio is what this session allows: at most a third of real time
            assert 0.0 < ratio <= 0.36, line
            assert "NOT real time" in v.realtime_md.content
            assert v.realtime_ratio <= 0.36 and not v.realtime_kept
    finally:
        v.stop()
        th.join(10)


def test_replay_viewer_plays_a_run_folder(tmp_path):
    from opspace import scenarios
    from opspace.viewer.app import ReplayViewer

    run = tmp_path / "reach"
    scenarios.run("reach", scenarios.RunConfig(out=run, duration=0.2, report=False, progress=False))
    v = ReplayViewer(run, port=_free_port())
    try:
        th = threading.Thread(target=v.run, daemon=True)
        th.start()
        v.commands.put(("seek", 0.1))
        time.sleep(0.5)
        assert 0 <= v.k < len(v.rlog.time)
        assert "of 0.199 s" in v.clock_md.content or "of 0.2" in v.clock_md.content
        assert v.scene.prefixes == ["platform1/"]
    finally:
        v.stop()
        th.join(10)


def test_start_picks_replay_for_a_folder_and_live_for_reach(tmp_path):
    from opspace import scenarios
    from opspace.viewer import start
    from opspace.viewer.app import LiveViewer, ReplayViewer

    run = tmp_path / "r"
    scenarios.run("reach", scenarios.RunConfig(out=run, duration=0.05, report=False, progress=False))
    v = start(str(run), port=_free_port())
    assert isinstance(v, ReplayViewer)
    v.close()
    v = start("reach", port=_free_port())
    assert isinstance(v, LiveViewer) and v.url.startswith("http://127.0.0.1:")
    v.close()


def test_clearance_probe_measures_robot_to_obstacle_distance(room):
    from opspace.viewer.app import ClearanceProbe

    room.reset("home")
    m = room.model
    probe = ClearanceProbe(m, body_roles(m), robot_prefixes(m))
    assert probe.plot_group().keys == ["viewer_clearance_platform1", "viewer_clearance_platform2"]
    d0 = probe.signals(room.data)["viewer_clearance_platform1"]
    assert 0.0 < d0 < 3.0
    # bring the obstacle next to platform1's chassis (half width 0.3 m in y, sphere r 0.2 m)
    LiveSession(room, name="t").move_obstacle("obstacle1", [-1.0, 0.6, 0.25])
    d1 = probe.signals(room.data)["viewer_clearance_platform1"]
    assert d1 == pytest.approx(0.1, abs=0.02) and d1 < d0


def test_robot_toggle_hides_exactly_that_robots_bodies(room):
    from opspace.viewer.scene import MjScene

    m = room.model
    server = viser.ViserServer(host="127.0.0.1", port=_free_port(), verbose=False)
    try:
        scene = MjScene(server, m)

        def bodies(prefix, visible):  # drawn bodies named prefix/... with that visibility
            return {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)
                    for b, node in scene._body_nodes.items()
                    if node.visible == visible
                    and (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or "").startswith(prefix)}

        p1 = bodies("platform1/", True)
        assert len(p1) >= 3 and not bodies("", False)
        scene.set_robot_visible("platform1/", False)
        assert bodies("platform1/", False) == p1 and not bodies("platform1/", True)
        assert not bodies("platform2/", False) and not bodies("person", False) \
            and not bodies("obstacle", False)
        scene.set_robot_visible("platform1/", True)
        assert bodies("platform1/", True) == p1 and not bodies("", False)
    finally:
        server.stop()


def test_visuals_layer_resends_only_visible_motion_and_keeps_overlays_between_redraws(room):
    """An overlay's array is resent when a point moved more than SEND_TOLERANCE, not below;
    ``overlays=False`` leaves the strip drawn as it was; a full draw without it removes it."""
    from opspace.viewer.scene import SEND_TOLERANCE, VisualsLayer, body_roles

    server = viser.ViserServer(host="127.0.0.1", port=_free_port(), verbose=False)
    try:
        layer = VisualsLayer(server, body_roles(room.model))
        P = np.random.default_rng(0).uniform(-1, 1, (3, 4, 3))

        def configurations(P):  # each configuration's control points joined in order
            return np.stack([P[:, :-1], P[:, 1:]], axis=2).reshape(-1, 2, 3)

        def strip(P):
            return Visuals(strips=[StripVisual("s", P, None, robot="platform1/")])

        name = "/visuals/strip/s/configurations"
        layer.draw(strip(P))
        h = layer._nodes[name][1]
        np.testing.assert_allclose(h.points, configurations(P), atol=1e-6)
        layer.draw(strip(P + 0.2 * SEND_TOLERANCE))  # invisible: not resent
        np.testing.assert_allclose(h.points, configurations(P), atol=1e-6)
        layer.draw(strip(P + 20 * SEND_TOLERANCE))  # 1 cm: resent
        np.testing.assert_allclose(h.points, configurations(P + 20 * SEND_TOLERANCE), atol=1e-6)
        layer.draw(Visuals(), overlays=False)  # a poses-only frame: the strip stays
        assert layer._nodes[name][1] is h and not h._impl.removed
        layer.draw(Visuals())
        assert name not in layer._nodes and h._impl.removed
    finally:
        server.stop()
