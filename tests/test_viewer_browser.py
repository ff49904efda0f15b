"""The browser viewer and the report pages in a real headless Chromium (no mocks).

Needs Debian's ``chromium`` (``apt-get install chromium``) and the ``playwright`` Python package
(its own browser is never downloaded: ``executable_path=/usr/bin/chromium``).  Without them the
tests skip, naming what to install — unless ``CI`` is set, where they fail.

``opspace view avoid`` is started once in a subprocess on a free port (and ``opspace view DIR``
once for the replay); the page is checked as a person would: the canvas renders both platforms
(non-blank screenshot with each robot's colour), the clock runs, pause / step work, and dragging
platform 2 through the server API that the transform gizmo uses — the
``TransformControlsUpdateMessage`` the browser sends while a gizmo is dragged — bends the elastic
strip (its configurations, as the session reports them in the status panel).  A recording is
saved and its static HTML embed renders offline.  Report and index pages load with every image.
"""

from __future__ import annotations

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
REPORTED = ("reach", "avoid")  # short runs whose report pages and index are loaded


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

    def __init__(self, target: str, cwd: Path, *extra: str, timeout: float = 90.0):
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


def _wait_text(page, pattern: str, timeout: float = 60.0) -> re.Match:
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
    from io import BytesIO

    from PIL import Image

    box = page.locator(CANVAS).first.bounding_box(timeout=60_000)
    # a page screenshot clipped to the canvas: no "element stable" wait (the scene animates)
    png = page.screenshot(clip=box, timeout=90_000, animations="allow")
    return np.asarray(Image.open(BytesIO(png)).convert("RGB"), dtype=int)


def _assert_renders(page, colors=None, timeout=60.0) -> np.ndarray:
    """Screenshots of the canvas until it is non-blank and shows each of ``colors`` (name → RGB;
    default platform 1's); returns the last."""
    colors = colors or {"robot platform1": ROBOT1_RGB}
    end = time.time() + timeout
    info = ""
    while True:
        img = _canvas_pixels(page)
        flat = img.reshape(-1, 3)
        distinct = len(np.unique(flat[:: max(1, len(flat) // 20000)], axis=0))
        near = {k: int((np.linalg.norm(flat - c, axis=1) < 60).sum()) for k, c in colors.items()}
        info = f"std {flat.std():.1f}, {distinct} colours, pixels near {near}"
        if flat.std() > 8 and distinct > 50 and min(near.values()) > 150:
            return img
        if time.time() > end:
            raise AssertionError(f"the canvas does not show the scene: {info}")
        time.sleep(2.0)


def _open(browser, url: str):
    page = browser.new_page()
    page.goto(url, timeout=60_000)
    page.wait_for_selector(CANVAS, timeout=60_000)
    return page


def _click(page, name: str) -> None:
    page.get_by_role("button", name=name).click(timeout=90_000, no_wait_after=True)


def _sim_time(page) -> float:
    return float(_wait_text(page, r"t = (\d+\.\d+) s").group(1))


def _pause(page) -> None:
    if re.search(r"· playing", _text(page)):
        _click(page, "Pause")
    _wait_text(page, r"· paused")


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
    _assert_renders(page, {"robot platform1": ROBOT1_RGB, "robot platform2": ROBOT2_RGB})
    end = time.time() + 30
    while _sim_time(page) <= t0 + 0.2:
        assert time.time() < end, "simulated time does not advance"
        time.sleep(0.5)
    # translucent bubbles are costly for a software renderer: hide them (display only; the
    # strip and its status are unchanged) so the page stays responsive for the next tests
    _open_folder(page, "Show", page.get_by_role("checkbox", name="Bubbles (tunnel)"))
    page.get_by_role("checkbox", name="Bubbles (tunnel)").uncheck(timeout=90_000)


def test_dragging_platform2_deforms_the_strip(avoid_page, avoid_server):
    page = avoid_page
    _pause(page)
    _click(page, "Reset scenario")
    _wait_text(page, r"t = 0\.000 s")
    n0, dev0 = _strip(page)
    assert n0 > 10 and dev0 < 1e-3, (n0, dev0)  # the plan: a straight line
    # platform 2 dragged beside platform 1's path, 2.6 m ahead of it: through the gizmo's API
    goal = np.array([0.0, -0.7, 0.6])
    avoid_server.move_gizmo("platform2", goal)
    end = time.time() + 30
    while True:  # the session reports the dragged goal it follows
        m = _wait_text(page, r"platform2 dragged: going to " + _VEC2, timeout=30)
        if np.allclose([float(m.group(1)), float(m.group(2))], goal[:2], atol=1e-3):
            break
        assert time.time() < end, f"platform 2 not sent to {goal}: {m.group(0)}"
        time.sleep(0.3)
    p2_0 = _vec(_wait_text(page, r"platform2 \(obstacle\) at " + _VEC))
    _click(page, "Play")
    # left to its script, the strip stays straight until t = 1.5 s
    # (tests/test_viewer.py::test_avoid_session_drag_*); dragged, the strip bends
    end = time.time() + 90
    while True:
        t, dev = _sim_time(page), _strip(page)[1]
        if dev > 0.1:
            break
        assert time.time() < end and t < 1.5, f"the strip did not bend: {dev:.4f} m at t = {t} s"
        time.sleep(0.2)
    assert t < 1.5, t
    p2 = _vec(_wait_text(page, r"platform2 \(obstacle\) at " + _VEC))
    # on its way to where it was dragged
    assert np.linalg.norm(p2[:2] - goal[:2]) < np.linalg.norm(p2_0[:2] - goal[:2]) - 0.1, p2
    _pause(page)


def test_pause_and_step_controls(avoid_page):
    page = avoid_page
    _pause(page)
    for label, span in (("100 ms", 0.1), ("10 ms", 0.01)):
        ta = _sim_time(page)
        _click(page, label)
        end = time.time() + 30
        while abs(_sim_time(page) - ta - span) > 0.0015:
            assert time.time() < end, f"{label} did not advance {span} s from {ta}"
            time.sleep(0.3)
    _click(page, "Play")
    _wait_text(page, r"· playing")


def test_live_recording_saves_viser_and_a_playable_html(browser, avoid_page, avoid_server):
    page = avoid_page
    _sim_time(page)
    page.get_by_text("Record / export").click(timeout=90_000, no_wait_after=True)
    _click(page, "Start recording (.viser)")
    _wait_text(page, r"Recording…")
    time.sleep(2.0)
    _pause(page)  # paused, the server and this page idle: the CPU goes to the embed below
    _click(page, "Stop recording and save")
    _wait_text(page, r"Saved .*\.viser", timeout=60)
    page.goto("about:blank")  # the live page's last use: stop its rendering
    out = avoid_server.cwd / "runs" / "view-avoid"
    vis = sorted(out.glob("avoid-*.viser"))
    htmls = sorted(out.glob("avoid-*.html"))
    assert vis and htmls, f"nothing saved in {out}"
    assert vis[-1].stat().st_size > 1000
    page = browser.new_page()
    try:  # the static HTML embed plays offline, from a file:// URL
        page.goto(htmls[-1].resolve().as_uri(), timeout=60_000)
        page.wait_for_selector(CANVAS, timeout=60_000)
        _assert_renders(page)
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
        _assert_renders(page)
        meta = json.loads((small_run / "reach" / "meta.json").read_text())
        assert meta["scenario"] in _text(page)
    finally:
        if page is not None:
            page.close()
        srv.close()


def test_missing_browser_message_names_the_package(monkeypatch):
    monkeypatch.setattr(sys.modules[__name__], "CHROMIUM", "/nonexistent/chromium")
    assert "apt-get install chromium" in (_missing() or "")


