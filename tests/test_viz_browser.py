"""The viewer in a real browser: Debian's Chromium, headless, driven by Playwright.

The live test opens the server's page, waits until the browser's own scene
graph holds the flange where ``robot.fkine`` puts it (so the WebSocket has
delivered), and compares screenshots: an empty scene, the arm at q1, the arm at
q2. "Where the arm is" comes from projecting forward-kinematics points
through the browser's camera. The static test loads the exported page with
all network access refused.

Needs: ``apt-get install -y chromium`` and the ``playwright`` Python package
(its own browser download is not used).
"""
from __future__ import annotations

import io
import shutil

import numpy as np
import pytest

from conftest import require_tool
from test_lab_e2e import CHROMIUM_ARGS
from umirobot_edu import UMIRobot
from umirobot_edu.viz.drawing import ROOT, set_property
from umirobot_edu.viz.viewer import Viewer

VIEWPORT = {"width": 800, "height": 600}
Q1 = np.array([0.0, 0.3, 0.4, 0.0, 0.3])
Q2 = np.array([1.2, -0.4, 0.9, 0.5, -0.6])
ARM_NODE = ["meshcat", "umirobot", "arm"]
CHANGED = 40  # grey levels: a pixel "differs" beyond this (rendering noise is far below)


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def browser():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        sync_playwright = None
    require_tool(_chromium() is not None and sync_playwright is not None, "Chromium and Python Playwright",
                 "apt-get install -y chromium && pip install playwright")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=_chromium(), args=CHROMIUM_ARGS)
        yield b
        b.close()


def _pixels(page) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB")).astype(int)


def _settle(page) -> None:
    """Let meshcat render the current scene: two animation frames."""
    page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")


def _wait_for_flange(page, q, timeout_ms: float = 20000) -> None:
    """Wait until the browser's scene graph has frame 5 at fkine(q): the WebSocket delivered."""
    t = UMIRobot().fkine(q).translation.tolist()
    page.wait_for_function(
        """([path, t]) => {
            const p = viewer.scene_tree.find(path).object.position;
            return Math.abs(p.x - t[0]) < 1e-6 && Math.abs(p.y - t[1]) < 1e-6 && Math.abs(p.z - t[2]) < 1e-6;
        }""",
        arg=[ARM_NODE + ["f5"], t], timeout=timeout_ms,
    )
    _settle(page)


def _set_arm_visible(page, viewer: Viewer, visible: bool) -> None:
    viewer.sink.send([set_property(f"{ROOT}/arm", "visible", visible)])
    page.wait_for_function("([path, v]) => viewer.scene_tree.find(path).object.visible === v",
                           arg=[ARM_NODE, visible], timeout=20000)
    _settle(page)


def _ndc(page, points) -> np.ndarray:
    """Normalised device coordinates (-1..1 across the view, y up) of base-frame points, by the browser's camera."""
    return np.array(page.evaluate(
        """(points) => points.map(([x, y, z]) => {
            const v = viewer.camera.position.clone();
            v.set(x, y, z);
            // our subtree's world matrix: meshcat's z-up world in three.js' y-up scene, shifted to the view's centre
            v.applyMatrix4(viewer.scene_tree.find(["meshcat", "umirobot"]).object.matrixWorld);
            v.project(viewer.camera);
            return [v.x, v.y];
        })""",
        [list(map(float, p)) for p in points],
    ))


def _screen_points(page, q) -> np.ndarray:
    """Pixel coordinates of the arm's joint origins and flange at q, through the browser's camera."""
    frames = UMIRobot().frames(q)
    points = [frames[i][:3, 3].tolist() for i in (2, 4, 5)]
    points.append((frames[5] @ np.array([0.0, -0.06, 0.0, 1.0]))[:3].tolist())  # between the fingers
    ndc = _ndc(page, points)
    return np.column_stack([(ndc[:, 0] + 1) / 2 * VIEWPORT["width"], (1 - ndc[:, 1]) / 2 * VIEWPORT["height"]])


def _changed(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(a - b).max(axis=2) > CHANGED


def _changed_near(mask: np.ndarray, xy, radius: int = 12) -> bool:
    x, y = int(round(xy[0])), int(round(xy[1]))
    window = mask[max(0, y - radius): y + radius + 1, max(0, x - radius): x + radius + 1]
    return bool(window.any())


def test_live_view_draws_the_arm_and_moves_it(browser):
    with Viewer(new_server=True, mode="local") as viewer:
        page = browser.new_page(viewport=VIEWPORT)
        try:
            page.goto(viewer.web_url)
            page.wait_for_function("viewer.connection && viewer.connection.readyState === 1", timeout=20000)
            assert viewer.n_browsers() == 1
            viewer.show(Q1, gripper=0.5)
            _wait_for_flange(page, Q1)
            _set_arm_visible(page, viewer, False)
            empty = _pixels(page)
            _set_arm_visible(page, viewer, True)
            at_q1 = _pixels(page)
            viewer.show(Q2, gripper=-0.5)
            _wait_for_flange(page, Q2)
            at_q2 = _pixels(page)

            drawn = _changed(empty, at_q1)
            assert drawn.mean() > 0.005, "the arm covers almost no pixels"
            for xy in _screen_points(page, Q1):
                assert _changed_near(drawn, xy), f"nothing drawn near the arm's point at {xy}"
            moved = _changed(at_q1, at_q2)
            assert moved.mean() > 0.003, "the picture did not change when q changed"
            for xy in _screen_points(page, Q2)[2:]:  # the flange and the fingers went somewhere new
                assert _changed_near(moved, xy), f"nothing changed where the arm moved to ({xy})"
            for xy in _screen_points(page, Q1)[2:]:  # ... and left where they were
                assert _changed_near(moved, xy), f"nothing changed where the arm moved from ({xy})"
        finally:
            page.close()


#: the panel's viewer in a JupyterLab cell on a laptop: the cell's width, the viewer's 480 px
PANEL_VIEWPORT = {"width": 900, "height": 480}
#: poses a student drives the arm through over the table (degrees): each must stay in the view
OVER_THE_TABLE_DEG = {"home": [0, 0, 0, 0, 0], "turned left": [45, 0, 0, 0, 0], "turned right": [-45, 0, 0, 0, 0],
                      "reaching down": [0, 20, -30, 0, 40], "folded up": [0, -60, 90, 0, 90],
                      "stretched up": [0, -60, 0, 0, 0]}


def _arm_points(q) -> list:
    """The arm's outline at q (base frame): the base's foot on the table, every DH origin, between the fingers."""
    from umirobot_edu.viz import scene

    frames = UMIRobot().frames(q)
    return ([[0.0, 0.0, scene.TABLE_TOP_Z]] + [F[:3, 3] for F in frames]
            + [(frames[5] @ np.array([0.0, -0.06, 0.0, 1.0]))[:3]])


def test_the_view_is_framed_on_the_arm(browser):
    """Issue 28: the panel's viewer showed the arm small (a fifth of the view's height at q = 0)."""
    from hub_support import robot_fraction

    with Viewer(new_server=True, mode="local") as viewer:
        page = browser.new_page(viewport=PANEL_VIEWPORT)
        try:
            page.goto(viewer.web_url)
            page.wait_for_function("viewer.connection && viewer.connection.readyState === 1", timeout=20000)
            home = np.zeros(5)
            viewer.show(home)
            _wait_for_flange(page, home)
            at_home = _ndc(page, _arm_points(home))
            orange = robot_fraction(_pixels(page))
            outside = {name: round(float(np.abs(_ndc(page, _arm_points(np.deg2rad(q)))).max()), 2)
                       for name, q in OVER_THE_TABLE_DEG.items()}
        finally:
            page.close()
    height_share = float(np.ptp(at_home[:, 1])) / 2
    print(f"\narm at q = 0: {100 * height_share:.0f} % of the view's height, printed parts "
          f"{100 * orange:.1f} % of its pixels; furthest point per pose (|ndc|, 1 = the edge): {outside}")
    assert height_share > 0.30, f"the arm at q = 0 spans only {100 * height_share:.0f} % of the view's height"
    assert abs(float(at_home[:, 0].mean())) < 0.3 and abs(float(at_home[:, 1].mean())) < 0.3, "the arm is off centre"
    assert all(v < 0.95 for v in outside.values()), f"a pose over the table leaves the view: {outside}"


def test_static_page_renders_offline(browser):
    with Viewer(new_server=True, mode="static") as viewer:
        viewer.add_table()
        viewer.show(Q2, gripper=0.0)
        with_arm = viewer.static_html()
        viewer.sink.send([set_property(f"{ROOT}/arm", "visible", False)])
        without_arm = viewer.static_html()

    shots = []
    for html in (without_arm, with_arm):
        page = browser.new_page(viewport=VIEWPORT)
        requests = []
        page.on("request", lambda r: requests.append(r.url))
        page.route("**/*", lambda route: route.abort())  # no network at all
        try:
            page.set_content(html)
            page.wait_for_function("typeof viewer !== 'undefined'", timeout=20000)
            page.wait_for_function("([path, v]) => viewer.scene_tree.find(path).object.visible === v",
                                   arg=[ARM_NODE, html is with_arm], timeout=20000)
            if html is with_arm:
                _wait_for_flange(page, Q2)
            _settle(page)
            shots.append(_pixels(page))
            points = _screen_points(page, Q2)
        finally:
            page.close()
        assert all(u.startswith("data:") for u in requests), f"the static page fetched {requests}"
    drawn = _changed(shots[0], shots[1])
    assert drawn.mean() > 0.005
    for xy in points:
        assert _changed_near(drawn, xy), f"the static page shows nothing near the arm's point {xy}"


def test_play_animates_the_arm_in_the_browser(browser):
    with Viewer(new_server=True, mode="local") as viewer:
        page = browser.new_page(viewport=VIEWPORT)
        try:
            page.goto(viewer.web_url)
            page.wait_for_function("viewer.connection && viewer.connection.readyState === 1", timeout=20000)
            viewer.show(Q1)
            _wait_for_flange(page, Q1)
            viewer.play(np.array([Q1, (Q1 + Q2) / 2, Q2]), fps=10)
            _wait_for_flange(page, Q2)  # the animation ends on its last keyframe
            viewer.show(np.zeros(5))  # and a finished animation does not pin the arm
            _wait_for_flange(page, np.zeros(5))
        finally:
            page.close()


def _start_prefix_proxy(upstream_port: int, prefix: str):
    """A path-stripping reverse proxy like jupyter-server-proxy: ``{prefix}proxy/{port}/x`` -> ``/x``."""
    import asyncio
    import threading

    import tornado.httpclient
    import tornado.httpserver
    import tornado.netutil
    import tornado.web
    import tornado.websocket

    upstream = f"127.0.0.1:{upstream_port}"

    class Http(tornado.web.RequestHandler):
        async def get(self, rest):
            resp = await tornado.httpclient.AsyncHTTPClient().fetch(f"http://{upstream}/{rest}", raise_error=False)
            self.set_status(resp.code)
            if resp.headers.get("Content-Type"):
                self.set_header("Content-Type", resp.headers["Content-Type"])
            self.write(resp.body or b"")

    class Ws(tornado.websocket.WebSocketHandler):
        async def open(self):
            self.up = await tornado.websocket.websocket_connect(f"ws://{upstream}/")
            asyncio.ensure_future(self.pump())

        async def pump(self):
            while True:
                msg = await self.up.read_message()
                if msg is None:
                    self.close()
                    return
                await self.write_message(msg, binary=isinstance(msg, bytes))

        def on_message(self, message):
            self.up.write_message(message, binary=isinstance(message, bytes))

        def on_close(self):
            if getattr(self, "up", None) is not None:
                self.up.close()

    base = f"{prefix}proxy/{upstream_port}/"
    loop = asyncio.new_event_loop()
    ready = threading.Event()
    box = {}

    def run():
        asyncio.set_event_loop(loop)
        app = tornado.web.Application([(base, Ws), (base + "(.*)", Http)])
        sockets = tornado.netutil.bind_sockets(0, "127.0.0.1")
        tornado.httpserver.HTTPServer(app).add_sockets(sockets)
        box["port"] = sockets[0].getsockname()[1]
        ready.set()
        loop.run_forever()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    ready.wait(10)

    def stop():
        loop.call_soon_threadsafe(loop.stop)
        thread.join(10)

    return box["port"], stop


def test_proxy_mode_page_works_behind_a_path_prefix(browser, monkeypatch):
    monkeypatch.setenv("JUPYTERHUB_SERVICE_PREFIX", "/user/ada/")
    with Viewer(new_server=True, mode="proxy") as viewer:
        port, stop = _start_prefix_proxy(viewer.sink.port, "/user/ada/")
        page = browser.new_page(viewport=VIEWPORT)
        try:
            assert viewer.url == f"/user/ada/proxy/{viewer.sink.port}/viewer/"
            page.goto(f"http://127.0.0.1:{port}{viewer.url}")
            page.wait_for_function("viewer.connection && viewer.connection.readyState === 1", timeout=20000)
            assert viewer.n_browsers() == 1
            viewer.show(Q2)
            _wait_for_flange(page, Q2)
        finally:
            page.close()
            stop()
