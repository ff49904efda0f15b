"""The browser viewer and the report pages in a real headless Chromium (no mocks).

Needs Debian's ``chromium`` (``apt-get install chromium``) and the ``playwright`` Python package
(its own browser is never downloaded: ``executable_path=/usr/bin/chromium``).  Without them the
tests skip, naming what to install — unless ``CI`` is set, where they fail.

``opspace view avoid`` is started once in a subprocess on a free port (and ``opspace view DIR``
once for the replay); the page is checked as a person would: the canvas draws each platform
(paused, hiding a platform with its "Show" checkbox changes a region of its colour, and nothing
when it is not drawn), the clock runs and the canvas follows it, pause / step work, and dragging
platform 2 through the server API that the transform gizmo uses — the
``TransformControlsUpdateMessage`` the browser sends while a gizmo is dragged — bends the elastic
strip (its configurations, as the session reports them in the status panel).  A recording is
saved and its static HTML embed renders offline (the scene differs from the page's background
and shows each platform's colour).  Report and index pages load with every image.  The decisions
are also run on frames drawn here, where a blank canvas, a missing robot and a still scene must
fail them.
"""

from __future__ import annotations

import base64
import json
import os
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = os.environ.get("OPSPACE_CHROMIUM", "/usr/bin/chromium")
REPO = Path(__file__).resolve().parents[1]
CHROME_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
               "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
               "--disable-dev-shm-usage"]
VIEWPORT = {"width": 800, "height": 560}
ROBOT1_RGB = np.array([0, 114, 178])  # opspace.viewer.scene.ROBOT_COLORS[0]
ROBOT2_RGB = np.array([230, 159, 0])  # opspace.viewer.scene.ROBOT_COLORS[1]
CANVAS = "canvas[data-engine^=three]"  # the 3D view (the plots are canvases too)
# viser's client lowers its resolution while frames are slow (adaptive device pixel ratio), which
# would change the canvas between two frames of one comparison on a loaded machine: fixed by its
# fixedDpr URL parameter, at half resolution (a quarter of the software renderer's work)
FIXED_DPR = "?fixedDpr=0.5"
REPORTED = ("reach", "avoid")  # short runs whose report pages and index are loaded
# viser's "Software WebGL rendering detected" notification (viser/client/src/BrowserWarning.tsx,
# id webgl-software-rendering) would cover the top left of the view: hidden on every page
HIDE_WEBGL_NOTICE = """document.addEventListener("DOMContentLoaded", () => {
  const s = document.createElement("style");
  s.textContent = "#webgl-software-rendering { display: none !important; }";
  document.head.appendChild(s);
});"""


def _missing() -> str | None:
    need = []
    if not Path(CHROMIUM).exists():
        need.append("Debian's chromium (apt-get install chromium)")
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        need.append("playwright (pip install playwright==1.65.2; no browser download needed)")
    try:
        import viser  # noqa: F401
    except ImportError:
        need.append("viser (pip install viser==1.1.1)")
    return " and ".join(need) if need else None


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    missing = _missing()
    if missing:
        if os.environ.get("CI"):
            pytest.fail(f"CI is set but the browser tests cannot run: install {missing}")
        pytest.skip(f"browser tests need {missing}")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")), executable_path=CHROMIUM,
            headless=True, args=CHROME_ARGS, viewport=VIEWPORT)
        ctx.add_init_script(HIDE_WEBGL_NOTICE)
        try:
            yield ctx
        finally:
            ctx.close()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ViewServer:
    """``opspace view TARGET`` in a subprocess; ``url`` once it has printed its address."""

    def __init__(self, target: str, cwd: Path, *extra: str, timeout: float = 300.0):
        self.port = _free_port()
        env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"),
                   PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "opspace.cli", "view", target, "--port", str(self.port), *extra],
            cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        self._ready = threading.Event()
        threading.Thread(target=self._read, daemon=True).start()
        if not self._ready.wait(timeout):
            self.close()
            raise AssertionError("viewer did not start:\n" + "".join(self.lines[-40:]))
        self.url = f"http://127.0.0.1:{self.port}/"

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)
            if line.startswith("opspace view:"):
                self._ready.set()
        self._ready.set()

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)

    def move_gizmo(self, name: str, position) -> None:
        """What the browser sends while the gizmo ``/gizmos/<name>`` is dragged to ``position``."""
        import msgspec
        import viser
        from websockets.sync.client import connect

        path = f"/gizmos/{name}"
        msgs = [{"type": "TransformControlsDragStartMessage", "name": path, "owner": ""},
                {"type": "TransformControlsUpdateMessage", "name": path, "owner": "",
                 "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [float(x) for x in position]},
                {"type": "TransformControlsDragEndMessage", "name": path, "owner": ""}]
        with connect(f"ws://127.0.0.1:{self.port}", subprotocols=[f"viser-v{viser.__version__}"],
                     open_timeout=30) as ws:
            for m in msgs:
                ws.send(msgspec.msgpack.encode(m))
                time.sleep(0.05)
            time.sleep(0.5)


# --------------------------------------------------------------------------------------------
# page helpers
# --------------------------------------------------------------------------------------------

_VEC = r"\((-?\d+\.\d+), (-?\d+\.\d+), (-?\d+\.\d+)\)"
_VEC2 = r"\((-?\d+\.\d+), (-?\d+\.\d+)\)"


def _text(page) -> str:
    return page.inner_text("body")


def _wait_text(page, pattern: str, timeout: float = 120.0) -> re.Match:
    end = time.time() + timeout
    while time.time() < end:
        m = re.search(pattern, _text(page))
        if m:
            return m
        time.sleep(0.3)
    raise AssertionError(f"page never showed /{pattern}/; it shows:\n{_text(page)[:2000]}")


def _open_folder(page, title: str, inside, timeout: float = 90.0) -> None:
    """Click the GUI folder ``title`` until the locator ``inside`` shows: a click that lands while
    a software-rendered page is busy can be lost, and a second click would close the folder."""
    end = time.time() + timeout
    while not inside.is_visible():
        assert time.time() < end, f"folder {title!r} never opened"
        page.get_by_text(title, exact=True).click(timeout=timeout * 1e3, no_wait_after=True)
        try:
            inside.wait_for(state="visible", timeout=10_000)
        except Exception:  # noqa: BLE001 (Playwright's TimeoutError): click again
            pass


def _vec(m: re.Match, i: int = 1) -> np.ndarray:
    return np.array([float(m.group(i + k)) for k in range(3)])


def _wait_vec(page, pattern: str, ok, what: str, timeout: float = 60.0, i: int = 1) -> np.ndarray:
    """Poll the vector matched by ``pattern`` until ``ok(vector)``."""
    end = time.time() + timeout
    while True:
        v = _vec(_wait_text(page, pattern), i)
        if ok(v):
            return v
        if time.time() > end:
            raise AssertionError(f"{what}: last seen {v}")
        time.sleep(0.4)


def _canvas_pixels(page) -> np.ndarray:
    """The 3D canvas's last rendered frame (RGB, int), read from the page: viser's WebGL canvas
    keeps its drawing buffer (``preserveDrawingBuffer``), so no compositor screenshot is needed
    (those wait for a new frame of the whole page, seconds on a loaded machine) and nothing the
    page overlays (notifications, menus) is in it."""
    from io import BytesIO

    from PIL import Image

    url = page.locator(CANVAS).first.evaluate("c => c.toDataURL('image/png')", timeout=60_000)
    png = base64.b64decode(url.split(",", 1)[1])
    rgba = np.asarray(Image.open(BytesIO(png)).convert("RGBA"), dtype=float)
    # a transparent pixel shows the page behind it: composite over the page's white
    alpha = rgba[..., 3:] / 255.0
    return np.rint(rgba[..., :3] * alpha + 255.0 * (1.0 - alpha)).astype(int)


def _still_frame(page, timeout: float = 60.0) -> np.ndarray:
    """The canvas once two reads 1.2 s apart (longer than viser's 1 s render heartbeat) agree."""
    end = time.time() + timeout
    last = _canvas_pixels(page)
    while True:
        time.sleep(1.2)
        img = _canvas_pixels(page)
        if np.array_equal(img, last) or time.time() > end:
            return img
        last = img


def _frame_after(page, before: np.ndarray, timeout: float = 90.0) -> np.ndarray:
    """The canvas once it differs from ``before`` and holds still; after ``timeout`` whatever it
    shows (unchanged, if the change never came: the decision that follows then says so)."""
    end = time.time() + timeout
    while True:
        img = _canvas_pixels(page)
        if not np.array_equal(img, before):
            return _still_frame(page)
        if time.time() > end:
            return img
        time.sleep(0.3)


def _hue_sat(img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hue (deg) and HSV saturation of RGB pixels (..., 3).  Shading a colour (scaling it) keeps
    both, so every lit or shadowed part of a robot has its colour's hue."""
    x = np.asarray(img, float) / 255.0
    mx, mn = x.max(-1), x.min(-1)
    d = np.where(mx > mn, mx - mn, 1.0)
    r, g, b = np.moveaxis(x, -1, 0)
    h = np.where(mx == r, (g - b) / d % 6, np.where(mx == g, (b - r) / d + 2, (r - g) / d + 4))
    return 60.0 * h, np.where(mx > 0, (mx - mn) / np.maximum(mx, 1e-9), 0.0)


#: a pixel has a robot's colour when its saturation is > MIN_SAT and its hue within HUE_TOL of
#: the colour's (value > MIN_VALUE: black has no hue)
MIN_SAT, HUE_TOL, MIN_VALUE = 0.25, 15.0, 0.08


def _of_color(img: np.ndarray, rgb) -> np.ndarray:
    """Mask of the pixels of ``img`` (..., 3) that have the hue of ``rgb``."""
    h, s = _hue_sat(img)
    h0 = _hue_sat(np.asarray(rgb, float))[0]
    dh = np.abs((h - h0 + 180.0) % 360.0 - 180.0)
    return (s > MIN_SAT) & (np.asarray(img).max(-1) > 255 * MIN_VALUE) & (dh < HUE_TOL)


def _colourful(img: np.ndarray) -> np.ndarray:
    h, s = _hue_sat(img)
    return (s > MIN_SAT) & (np.asarray(img).max(-1) > 255 * MIN_VALUE)


#: a robot is drawn when hiding it changes at least MIN_ROBOT_PIXELS pixels of its hue, and
#: these are at least PURITY of the changed pixels that have any colour (the rest is its shadow,
#: dark or specular parts, its label).  Drawn (avoid at t = 0, half resolution), platform 1
#: changes ~1150 such pixels, platform 2 ~1700, all but a few % of the coloured ones; not
#: drawn, hiding it changes nothing: 0
MIN_ROBOT_PIXELS, PURITY = 100, 0.8


def _region(shown: np.ndarray, hidden: np.ndarray, rgb) -> dict[str, int]:
    """What hiding something changed between the frames ``shown`` and ``hidden``: changed
    pixels, the coloured ones among them and those of the hue of ``rgb`` (colours of ``shown``)."""
    changed = np.abs(shown - hidden).max(-1) > 8
    px = shown[changed]
    return {"changed": int(changed.sum()), "coloured": int(_colourful(px).sum()),
            "of_colour": int(_of_color(px, rgb).sum())}


def _drawn(region: dict[str, int]) -> bool:
    return (region["of_colour"] >= MIN_ROBOT_PIXELS
            and region["of_colour"] >= PURITY * region["coloured"])


def _check_robot(page, name: str, rgb, shown: np.ndarray) -> tuple[dict[str, int], np.ndarray]:
    """Hide the robot ``name`` (its "Show" checkbox), read the canvas, show it again.  Asserts
    it was drawn (:func:`_drawn`) and that showing it again restores ``shown`` (paused, the page
    draws the same frame again); returns the changed region and the frame without the robot."""
    box = page.get_by_role("checkbox", name=f"Robot {name}", exact=True)
    box.uncheck(timeout=90_000)
    hidden = _frame_after(page, shown)
    region = _region(shown, hidden, rgb)
    assert _drawn(region), f"robot {name} is not drawn: hiding it changed {region}"
    box.check(timeout=90_000)
    again = _region(shown, _frame_after(page, hidden), rgb)
    assert not _drawn(again), f"showing robot {name} again did not restore the frame: {again}"
    print(f"robot {name}: hiding it changed {region} (drawn needs of_colour >= "
          f"{MIN_ROBOT_PIXELS} and >= {PURITY} x coloured); shown again: {again}")
    return region, hidden


#: a recording's page (it plays, so no frame is still) shows the scene when at least
#: MIN_SCENE of its pixels differ from the page's background and MIN_ROBOT_PIXELS have each
#: robot's colour
MIN_SCENE = 0.2


def _scene(img: np.ndarray, background, colors: dict) -> tuple[float, dict[str, int]]:
    """(fraction of the pixels that differ from ``background``, pixels of each of ``colors``)."""
    scene = float((np.abs(img - np.asarray(background)).max(-1) > 8).mean())
    return scene, {k: int(_of_color(img, c).sum()) for k, c in colors.items()}


def _shows_scene(scene: float, counts: dict[str, int]) -> bool:
    return scene >= MIN_SCENE and min(counts.values()) >= MIN_ROBOT_PIXELS


def _assert_scene(page, colors: dict, timeout: float = 60.0) -> None:
    bg = page.evaluate("() => getComputedStyle(document.body).backgroundColor")
    bg_rgb = [int(x) for x in re.findall(r"\d+", bg)[:3]]
    end = time.time() + timeout
    while True:
        scene, counts = _scene(_canvas_pixels(page), bg_rgb, colors)
        if _shows_scene(scene, counts):
            print(f"recording: {scene:.2f} of the canvas differs from the background {bg} "
                  f"(needs {MIN_SCENE}); pixels of each robot's colour {counts} "
                  f"(needs {MIN_ROBOT_PIXELS})")
            return
        assert time.time() < end, (f"the canvas does not show the scene: {scene:.2f} differs "
                                   f"from the background {bg}, robots' colours {counts}")
        time.sleep(1.0)


def _open(browser, url: str):
    page = browser.new_page()
    page.goto(url + FIXED_DPR, timeout=120_000)
    page.wait_for_selector(CANVAS, timeout=120_000)
    return page


def _click(page, name: str) -> None:
    page.get_by_role("button", name=name).click(timeout=90_000, no_wait_after=True)


def _sim_time(page) -> float:
    return float(_wait_text(page, r"t = (\d+\.\d+) s").group(1))


def _press(page, name: str, shows: str, timeout: float = 150.0, again: float = 20.0) -> None:
    """Click the button ``name`` until the page shows /``shows``/ (now or after a click).  On a
    loaded machine a click can be lost (or come late): if nothing shows within ``again`` s and
    the button is still there, it is clicked again.  Only for buttons that say what they do
    (Play, Pause, Start/Stop recording: the viewer applies what the label said when clicked, so
    a late click and a second one do the same) or where a second click is harmless."""
    end = time.time() + timeout
    button = page.get_by_role("button", name=name, exact=True)
    while not re.search(shows, _text(page)):
        assert time.time() < end, f"page never showed /{shows}/ after {name!r}:\n{_text(page)[:2000]}"
        if button.is_visible():
            button.click(timeout=90_000, no_wait_after=True)
        try:
            _wait_text(page, shows, timeout=again)
        except AssertionError:
            pass


def _pause(page) -> None:
    _press(page, "Pause", r"· paused")


def _play(page) -> None:
    _press(page, "Play", r"· playing")


# --------------------------------------------------------------------------------------------
# live: avoid (one server and one page for the module)
# --------------------------------------------------------------------------------------------

#: the status line AvoidanceLive writes from its strip (opspace.viewer.sessions)
_PAT_STRIP = (r"elastic strip: (\d+) configurations · base path up to (\d+\.\d+) m from the "
              r"plan")


@pytest.fixture(scope="module")
def avoid_server(browser, tmp_path_factory):
    cwd = tmp_path_factory.mktemp("view-avoid")
    srv = ViewServer("avoid", cwd)
    srv.cwd = cwd
    yield srv
    srv.close()


@pytest.fixture(scope="module")
def avoid_page(browser, avoid_server):
    page = _open(browser, avoid_server.url)
    yield page
    page.close()


def _strip(page) -> tuple[int, float]:
    """(configurations, largest base deviation from the plan (m)) of the live strip."""
    m = _wait_text(page, _PAT_STRIP)
    return int(m.group(1)), float(m.group(2))


def test_live_avoid_renders_both_platforms_and_runs(avoid_page):
    page = avoid_page
    t0 = _sim_time(page)
    _wait_text(page, r"behind real time by (\d+\.\d+) s")
    _strip(page)
    end = time.time() + 120
    while _sim_time(page) <= t0 + 0.2:
        assert time.time() < end, "simulated time does not advance"
        time.sleep(0.5)
    # paused at t = 0 the page draws one frame, the same every run: each platform is drawn iff
    # hiding it changes a region of its colour
    _pause(page)
    # translucent bubbles are costly for a software renderer: hide them (display only; the
    # strip and its status are unchanged) so the page stays responsive for the next tests
    _open_folder(page, "Show", page.get_by_role("checkbox", name="Bubbles (tunnel)"))
    page.get_by_role("checkbox", name="Bubbles (tunnel)").uncheck(timeout=90_000)
    _press(page, "Reset scenario", r"t = 0\.000 s")
    shown = _still_frame(page)
    _check_robot(page, "platform1", ROBOT1_RGB, shown)
    _, without2 = _check_robot(page, "platform2", ROBOT2_RGB, shown)
    # what hiding platform 2 changed is not platform 1 (the hue test tells the robots apart)
    other = _region(shown, without2, ROBOT1_RGB)
    print(f"hiding platform 2, of platform 1's colour: {other}")
    assert not _drawn(other), other
    # played, the canvas follows the simulation: platform 1 (and its strip) move, 1 m by t = 2 s
    _play(page)
    end = time.time() + 120
    while _sim_time(page) < 2.0:
        assert time.time() < end, "simulated time does not advance after Play"
        time.sleep(0.3)
    _pause(page)
    later = _frame_after(page, shown)
    moved = _region(later, shown, ROBOT1_RGB)
    print(f"t = 0 -> {_sim_time(page):.3f} s: changed {moved}")
    assert moved["of_colour"] >= MIN_ROBOT_PIXELS, f"the canvas did not follow the simulation: {moved}"
    _play(page)


def test_dragging_platform2_deforms_the_strip(avoid_page, avoid_server):
    page = avoid_page
    _pause(page)
    _press(page, "Reset scenario", r"t = 0\.000 s")
    n0, dev0 = _strip(page)
    assert n0 > 10 and dev0 < 1e-3, (n0, dev0)  # the plan: a straight line
    # platform 2 dragged beside platform 1's path, 2.6 m ahead of it: through the gizmo's API
    goal = np.array([0.0, -0.7, 0.6])
    avoid_server.move_gizmo("platform2", goal)
    end = time.time() + 120
    while True:  # the session reports the dragged goal it follows
        m = _wait_text(page, r"platform2 dragged: going to " + _VEC2, timeout=120)
        if np.allclose([float(m.group(1)), float(m.group(2))], goal[:2], atol=1e-3):
            break
        assert time.time() < end, f"platform 2 not sent to {goal}: {m.group(0)}"
        time.sleep(0.3)
    p2_0 = _vec(_wait_text(page, r"platform2 \(obstacle\) at " + _VEC))
    # paused, 100 ms at a time to t = 1.2 s: the simulated times at which the strip is read do
    # not depend on how loaded the machine is. Left to its script the strip stays straight until
    # t = 1.5 s (tests/test_viewer.py::test_avoid_session_drag_*: deviation < 1e-6 m); dragged,
    # platform 2 heads for the path at 0.8 m/s and the strip, meeting it where it will be, bends
    # by ~1 m: the difference is decided against 0.5 m (more than the chassis half-width)
    devs = []
    for k in range(1, 13):
        _step_to(page, "100 ms", 0.1 * k)
        devs.append(_strip(page)[1])
    scripted = 1e-6  # the scripted strip's deviation bound over the same times (m)
    assert max(devs) - scripted > 0.5, f"the strip did not bend: {devs}"
    # platform 2 on its way to where it was dragged (0.8 m/s for ~1 s: ~0.6 m nearer)
    p2 = _vec(_wait_text(page, r"platform2 \(obstacle\) at " + _VEC))
    assert np.linalg.norm(p2[:2] - goal[:2]) < np.linalg.norm(p2_0[:2] - goal[:2]) - 0.3, (p2_0, p2)


def _step_to(page, label: str, t: float) -> None:
    """Click the step button ``label`` (paused) until the simulated time is ``t`` (s)."""
    clicked, end = time.time(), time.time() + 180
    _click(page, label)
    while abs((now := _sim_time(page)) - t) > 0.0015:
        assert time.time() < end and now < t + 0.0015, f"{label} did not reach {t} s: t = {now}"
        if time.time() > clicked + 40:  # nothing happened: the click was lost
            _click(page, label)
            clicked = time.time()
        time.sleep(0.3)


def test_pause_and_step_controls(avoid_page):
    page = avoid_page
    _pause(page)
    for label, span in (("100 ms", 0.1), ("10 ms", 0.01)):
        ta = _sim_time(page)
        _click(page, label)
        clicked, end = time.time(), time.time() + 180
        while abs((t := _sim_time(page)) - ta - span) > 0.0015:
            assert time.time() < end and t < ta + span + 0.0015, \
                f"{label} did not advance {span} s from {ta}: t = {t} s"
            if t == ta and time.time() > clicked + 40:  # nothing happened: the click was lost
                _click(page, label)
                clicked = time.time()
            time.sleep(0.3)
    _play(page)


def test_live_recording_saves_viser_and_a_playable_html(browser, avoid_page, avoid_server):
    page = avoid_page
    _sim_time(page)
    start = page.get_by_role("button", name="Start recording (.viser)", exact=True)
    _open_folder(page, "Record / export", start)
    _press(page, "Start recording (.viser)", r"Recording…")
    time.sleep(2.0)
    _pause(page)  # paused, the server and this page idle: the CPU goes to the embed below
    _press(page, "Stop recording and save", r"Saved .*\.viser")
    page.goto("about:blank")  # the live page's last use: stop its rendering
    out = avoid_server.cwd / "runs" / "view-avoid"
    vis = sorted(out.glob("avoid-*.viser"))
    htmls = sorted(out.glob("avoid-*.html"))
    assert vis and htmls, f"nothing saved in {out}"
    assert vis[-1].stat().st_size > 1000
    page = browser.new_page()
    try:  # the static HTML embed plays offline, from a file:// URL
        # full resolution: a recording plays (platform 2 may be small or far) and is read a
        # few times only, never compared frame to frame
        page.goto(htmls[-1].resolve().as_uri() + "?fixedDpr=1", timeout=120_000)
        page.wait_for_selector(CANVAS, timeout=120_000)
        _assert_scene(page, {"platform1": ROBOT1_RGB, "platform2": ROBOT2_RGB})
    finally:
        page.close()


# --------------------------------------------------------------------------------------------
# report pages and replay of a run folder
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    from opspace import scenarios
    from opspace.report import write_index

    root = tmp_path_factory.mktemp("runs")
    for name in REPORTED:  # as `make demo` (opspace demo) lays them out: runs/<scenario>/
        scenarios.run(name, scenarios.RunConfig(out=root / name, duration=0.3, video=False,
                                                progress=False))
    write_index(root)
    return root


def _check_images(page) -> None:
    """Every <img> of the page has loaded and decoded (lazy ones scrolled into view first)."""
    page.wait_for_load_state("load")
    imgs = page.locator("img")
    n = imgs.count()
    assert n, "page has no images"
    for i in range(n):
        imgs.nth(i).scroll_into_view_if_needed(timeout=30_000)
    try:
        page.wait_for_function(
            "() => [...document.images].every(e => e.complete && e.naturalWidth > 0)",
            timeout=30_000)
    except Exception:
        state = page.eval_on_selector_all(
            "img", "els => els.map(e => [e.getAttribute('src').slice(0, 60), e.complete, "
                   "e.naturalWidth])")
        raise AssertionError(f"images not loaded: {[s for s in state if not s[2]]}") from None


def test_report_and_index_pages_load_with_all_images(browser, small_run):
    page = browser.new_page()
    try:
        for name in REPORTED:
            page.goto((small_run / name / "report.html").resolve().as_uri())
            _check_images(page)
            assert name in page.title().lower() or name in _text(page).lower()
            if name == "avoid":  # the scenario's own plots (inline images)
                alts = page.eval_on_selector_all("img", "els => els.map(e => e.alt.toLowerCase())")
                assert any("paths" in x for x in alts) and any("clearance" in x for x in alts), alts
        page.goto((small_run / "index.html").resolve().as_uri())
        _check_images(page)
        links = page.eval_on_selector_all("a", "els => els.map(e => e.href)")
        reports = {Path(h.removeprefix("file://")).resolve() for h in links
                   if h.endswith("report.html")}
        assert reports == {(small_run / n / "report.html").resolve() for n in REPORTED}, links
    finally:
        page.close()


def test_replay_of_a_run_folder_renders(browser, small_run, tmp_path):
    srv = ViewServer(str(small_run / "reach"), tmp_path)
    page = None
    try:
        page = _open(browser, srv.url)
        _wait_text(page, r"t = \d+\.\d+ s\*?\*? of")
        _pause(page)
        _open_folder(page, "Show", page.get_by_role("checkbox", name="Robot platform1"))
        _check_robot(page, "platform1", ROBOT1_RGB, _still_frame(page))
        meta = json.loads((small_run / "reach" / "meta.json").read_text())
        assert meta["scenario"] in _text(page)
    finally:
        if page is not None:
            page.close()
        srv.close()


def test_missing_browser_message_names_the_package(monkeypatch):
    monkeypatch.setattr(sys.modules[__name__], "CHROMIUM", "/nonexistent/chromium")
    assert "apt-get install chromium" in (_missing() or "")


# --------------------------------------------------------------------------------------------
# the decisions above, on frames drawn here (no browser)
# --------------------------------------------------------------------------------------------


def _synthetic_frames():
    """A floor with platform 1 (a shaded blue block casting a grey shadow, 60 × 40 px) and
    platform 2 (a shaded orange block, 30 × 20 px): the frame and the frames without each."""
    h, w = 200, 300
    floor = np.broadcast_to(np.array([226, 224, 218]), (h, w, 3)).astype(int)
    shade = np.linspace(0.3, 0.9, 60)[None, :, None]  # lit to dark across the block

    def block(img, rgb, y, x, bh, bw):
        img = img.copy()
        img[y + bh:y + bh + 8, x + 6:x + bw + 6] = (150, 150, 146)  # shadow on the floor
        img[y:y + bh, x:x + bw] = np.rint(np.asarray(rgb) * shade[:, :bw]).astype(int)
        return img

    with1 = block(floor, ROBOT1_RGB, 40, 30, 40, 60)
    without2 = with1
    shown = block(with1, ROBOT2_RGB, 120, 200, 20, 30)
    without1 = block(floor, ROBOT2_RGB, 120, 200, 20, 30)
    return shown, without1, without2


def test_hue_and_saturation_match_colorsys():
    import colorsys

    rng = np.random.default_rng(3)
    px = rng.integers(0, 256, (500, 3))
    h, s = _hue_sat(px)
    ref = np.array([colorsys.rgb_to_hsv(*(c / 255.0)) for c in px])
    dh = np.abs((h - 360.0 * ref[:, 0] + 180.0) % 360.0 - 180.0)
    assert np.all(dh[ref[:, 1] > 0] < 1e-9) and np.allclose(s, ref[:, 1])
    # shading (scaling) a robot's colour keeps its hue: all of its shades are "of its colour"
    shades = np.rint(np.outer(np.linspace(0.3, 1.0, 30), ROBOT1_RGB)).astype(int)
    assert _of_color(shades, ROBOT1_RGB).all() and not _of_color(shades, ROBOT2_RGB).any()


def test_robot_decision_fails_for_a_blank_canvas_a_missing_robot_and_a_still_scene():
    shown, without1, without2 = _synthetic_frames()
    r1, r2 = _region(shown, without1, ROBOT1_RGB), _region(shown, without2, ROBOT2_RGB)
    assert _drawn(r1) and _drawn(r2), (r1, r2)
    assert r1["of_colour"] == 60 * 40 and r2["of_colour"] == 30 * 20  # the blocks, exactly
    blank = np.full_like(shown, 255)
    assert not _drawn(_region(blank, blank, ROBOT1_RGB))  # blank canvas: hiding changes nothing
    # a robot that is not drawn: hiding it leaves the frame as it is
    assert not _drawn(_region(without1, without1, ROBOT1_RGB))
    # hiding platform 2 changed something, but not of platform 1's colour
    assert not _drawn(_region(shown, without2, ROBOT1_RGB))
    # a robot a few pixels large is not "drawn"
    speck = without1.copy()
    speck[10:15, 10:15] = ROBOT1_RGB
    assert not _drawn(_region(speck, without1, ROBOT1_RGB))
    # the simulation does not advance: the frame after playing is the frame before
    assert _region(shown, shown.copy(), ROBOT1_RGB)["of_colour"] < MIN_ROBOT_PIXELS
    # a recording's page: the scene differs from the white background, blank does not
    colors = {"platform1": ROBOT1_RGB, "platform2": ROBOT2_RGB}
    assert _shows_scene(*_scene(shown, (255, 255, 255), colors))
    assert not _shows_scene(*_scene(blank, (255, 255, 255), colors))
    assert not _shows_scene(*_scene(without1, (255, 255, 255), colors))  # platform 1 missing

