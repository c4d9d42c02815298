"""The live view over the widget channel (umirobot_edu/ui/widget_view.py).

Without a browser: the live pose crosses as frames, one comm message with one
binary buffer each (the transforms that changed, umirobot_edu/viz/frames.py),
at most max_fps a second (counted on a simulated clock); other drawing is
meshcat's own wire format (the msgpack bytes the meshcat server puts on its
WebSocket, checked against the lowered commands the same Viewer hands a
CommandLog); a view that appears late gets the whole scene and the latest
matrices; meshcat's bundle crosses once per page, never as widget state;
what a front end sends that is not a view's hello is dropped with a log line;
and the transport is the default on JupyterHub.

In a real browser: JupyterLab with Debian's Chromium (Playwright, the fixture
of tests/test_lab_e2e.py), a notebook that opens the widget view on a "hub"
(``JUPYTERHUB_SERVICE_PREFIX`` set in the kernel) shows robot pixels inside
the widget's canvas, and they change after ``viewer.show(q)``.
"""
from __future__ import annotations

import io

import nbformat
import numpy as np
import pytest
import umsgpack
from test_lab_e2e import CHROMIUM, CHROMIUM_ARGS, DEADLINE_S, lab  # noqa: F401  (lab is a fixture)

from umirobot_edu.ui.widget_view import MeshcatWidget, WidgetSink, widget_viewer
from umirobot_edu.viz import frames, notebook
from umirobot_edu.viz.frames import FrameBook
from umirobot_edu.viz.drawing import ROOT, set_property
from umirobot_edu.viz.sink import CommandLog, ViewerError
from umirobot_edu.viz.viewer import Viewer

Q1 = [0.0, 0.3, 0.4, 0.0, 0.3]
Q2 = [1.2, -0.4, 0.9, 0.5, -0.6]


class Wire:
    """Captures what the sink's widget sends (content, buffers) instead of a kernel comm."""

    def __init__(self, sink: WidgetSink):
        self.messages: list[tuple[dict, list[bytes]]] = []
        sink.widget.send = lambda content, buffers=None: self.messages.append((content, list(buffers or [])))


def _unpack(buffers) -> list[dict]:
    return [umsgpack.unpackb(b) for b in buffers]


def _no_uuids(x):
    """meshcat gives every geometry and material a fresh uuid: compare without them."""
    if isinstance(x, dict):
        return {k: _no_uuids(v) for k, v in x.items() if k not in ("uuid", "geometry", "material")
                or not isinstance(v, str)}
    if isinstance(x, list):
        return [_no_uuids(v) for v in x]
    return x


def _frame_transforms(buffer: bytes, book: FrameBook) -> dict[str, np.ndarray]:
    """path -> 4x4 of a frame's transforms (the names from ``book``, which learns the frame's)."""
    f = frames.decode(buffer)
    book.record(f)
    return {book.paths[i]: m.reshape(4, 4).T.astype(float) for i, m in zip(f.ids.tolist(), f.matrices)}


def test_a_frame_is_one_message_of_one_buffer_and_other_drawing_is_meshcat_wire_bytes():
    sink, log = WidgetSink(), CommandLog()
    wire = Wire(sink)
    with Viewer(sink=sink) as v, Viewer(sink=log) as ref:
        assert v.mode == "widget" and v.url is None
        wire.messages.clear()
        log.commands.clear()
        for viewer in (v, ref):
            viewer.show(Q1, gripper=0.3)
            viewer.set_target_ghost(Q2)  # sends the pending frame first, then its own batch
        assert [m[0]["type"] for m in wire.messages] == ["frame", "batch"]
        (_, frame_buffers), (_, batch) = wire.messages
        assert len(frame_buffers) == 1
        moved = _frame_transforms(frame_buffers[0], FrameBook())
        expected = {c["path"]: np.array(c["matrix"]).reshape(4, 4).T for c in log.commands[:7]}
        assert moved.keys() == expected.keys()  # the 5 moving DH frames and the 2 fingers
        for path, T in expected.items():
            np.testing.assert_allclose(moved[path], T, atol=1e-6)  # float32 on the wire
        # other drawing: meshcat's own bytes, msgpack of the lowered dict, as viz/server.py frames them
        assert _no_uuids(_unpack(batch)) == _no_uuids(umsgpack.unpackb(umsgpack.packb(log.commands[7:])))
        assert {d["type"] for d in _unpack(batch)} >= {"set_transform", "set_object", "set_property"}


class SimClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_a_moving_arm_sends_at_most_max_fps_small_frames_and_nothing_at_rest():
    clock = SimClock()
    sink = WidgetSink()
    wire = Wire(sink)
    v = Viewer(sink=sink, clock=clock, max_fps=30)
    wire.messages.clear()
    for k in range(84 * 5):  # 5 simulated seconds at 84 Hz
        clock.t += 1 / 84
        v.show(np.array(Q2) * np.sin(k / 40), gripper=0.5 * np.cos(k / 30))
    kinds = [m[0]["type"] for m in wire.messages]
    assert set(kinds) == {"frame"} and len(kinds) <= 30 * 5 + 1 and sink.frames_sent == len(kinds)
    sizes = [len(b) for _, buffers in wire.messages for b in buffers]
    assert len(sizes) == len(kinds)  # one buffer per message
    # 16-byte header, 7 ids and 7 float32 4x4 matrices; the first frame also names the 7 nodes
    assert max(sizes[1:]) <= FRAME_BOUND_BYTES and sizes[1] == 16 + 7 * (4 + 64), sizes[:3]
    clock.t += 1.0
    v.poll_frame()  # the trailing frame: the last pose
    wire.messages.clear()
    for _ in range(200):  # at rest
        clock.t += 1 / 84
        v.show(v.q, gripper=v.gripper)
        v.poll_frame()
    assert wire.messages == []
    v.close()


#: the bound a frame of the moving arm stays under (it is 16 + 7 x 68 = 492 bytes)
FRAME_BOUND_BYTES = 600


def test_a_late_view_gets_the_whole_scene_and_only_it():
    sink = WidgetSink()
    wire = Wire(sink)
    v = Viewer(sink=sink)
    v.show(Q1)
    v.flush()
    v.sink.send([set_property(f"{ROOT}/arm", "visible", False)])
    wire.messages.clear()
    sink._on_message(sink.widget, {"type": "hello", "id": "view-1"}, [])
    (content, buffers), = wire.messages
    assert content == {"type": "scene", "to": "view-1"}
    scene = _unpack(buffers[:-1])
    paths = {d["path"] for d in scene if d["type"] == "set_object"}
    assert any(p.startswith(f"{ROOT}/arm/f5/finger_l") for p in paths), sorted(paths)
    # the latest transform of frame 5 comes in the scene's last buffer: one frame naming every moving node
    latest = _frame_transforms(buffers[-1], FrameBook())
    expected = v.robot.frames(np.array(Q1))[5]
    assert np.allclose(latest[f"{ROOT}/arm/f5"], expected, atol=1e-6) and len(latest) == 7
    scene = _unpack(buffers[:-1])
    assert {"type": "set_property", "path": f"{ROOT}/arm", "property": "visible", "value": False} in scene
    # a deleted branch is not replayed
    v.clear_trail()
    v.sink.send([notebook_delete(f"{ROOT}/arm")])
    wire.messages.clear()
    sink._on_message(sink.widget, {"type": "hello", "id": "view-2"}, [])
    assert not [d for d in _unpack(wire.messages[0][1][:-1]) if d["path"].startswith(f"{ROOT}/arm")]
    assert frames.decode(wire.messages[0][1][-1]).ids.size == 0  # nor its latest matrices
    v.close()


def test_what_a_front_end_sends_that_is_not_a_hello_is_dropped_with_a_log_line(caplog):
    sink = WidgetSink()
    wire = Wire(sink)
    v = Viewer(sink=sink)
    wire.messages.clear()
    bad = [({"type": "nonsense"}, []), ("not a dict", []), ({"type": "hello", "id": "x" * 10_000}, []),
           ({"type": "hello", "id": "v", "junk": "y" * 100_000}, []), ({"type": "hello", "id": "v"}, [b"\0" * 10]),
           ({"type": "hello", "id": 7}, [])]
    with caplog.at_level("WARNING", logger="umirobot_edu.ui.widget_view"):
        for content, buffers in bad:
            sink._on_message(sink.widget, content, buffers)
    assert wire.messages == [] and sink.front_end_messages_dropped == len(bad)
    assert sum("dropped a malformed or oversized message" in r.message for r in caplog.records) == len(bad)
    sink._on_message(sink.widget, {"type": "hello", "id": "view-ok", "page": "p"}, [])  # the view keeps working
    assert [m[0] for m in wire.messages] == [{"type": "scene", "to": "view-ok"}]
    v.close()


def notebook_delete(path: str):
    from umirobot_edu.viz.drawing import delete

    return delete(path)


def test_closed_sink_refuses_and_static_page_inlines_meshcat():
    v = widget_viewer(height=300)
    assert isinstance(v.sink, WidgetSink) and v.sink.widget.height == 300
    page = v.static_html()
    assert "MeshCat.Viewer" in page and "handle_command_bytearray" in page and "http" not in page.split("<script>")[0]
    assert 'class="umirobot-viewer"' in v._repr_html_() and "widget" in v._repr_html_()
    v.close()
    with pytest.raises(ViewerError, match="closed"):
        v.sink.send([set_property(f"{ROOT}/arm", "visible", True)])
    with pytest.raises(ValueError, match="height"):
        WidgetSink(height=10)
    with pytest.raises(ValueError, match="sink"):
        widget_viewer(sink=CommandLog())


def test_meshcats_bundle_crosses_once_per_page_and_is_never_widget_state():
    import json

    import meshcat
    from pathlib import Path

    esm = str(MeshcatWidget._esm)  # our glue: ui/static/widget_view.js after the frame decoder of viz/frames.py
    assert "umirobotDecodeFrame" in esm and "handle_command_bytearray" in esm and len(esm) < 20_000
    shipped = (Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js").read_bytes()
    sinks = [WidgetSink(), WidgetSink()]
    for sink in sinks:  # what a saved notebook keeps of each viewer: a few kB, not meshcat's 853 kB
        state = sink.widget.get_state()
        assert len(json.dumps(state, default=str)) < 30_000, sorted(state)
    wires = [Wire(sink) for sink in sinks]
    sinks[0]._on_message(sinks[0].widget, {"type": "hello", "id": "a", "page": "page-1", "bundle": True}, [])
    (bundle, buffers), scene = wires[0].messages
    assert bundle == {"type": "bundle", "page": "page-1"} and buffers == [shipped] and scene[0]["type"] == "scene"
    # another view of the same page (it has the bundle now, or is loading it): the scene only
    sinks[0]._on_message(sinks[0].widget, {"type": "hello", "id": "b", "page": "page-1", "bundle": True}, [])
    sinks[1]._on_message(sinks[1].widget, {"type": "hello", "id": "c", "page": "page-1", "bundle": False}, [])
    assert [m[0]["type"] for m in wires[0].messages[2:] + wires[1].messages] == ["scene", "scene"]
    assert sinks[0].bundles_sent == 1 and sinks[1].bundles_sent == 0


def test_widget_is_the_default_on_a_hub(monkeypatch):
    for var in ("UMIROBOT_VIEWER_MODE", "COLAB_RELEASE_TAG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("JUPYTERHUB_SERVICE_PREFIX", "/user/ada/")
    assert notebook.widget_available() and notebook.detect_mode() == "widget"
    with Viewer() as v:
        assert v.mode == "widget" and isinstance(v.sink, WidgetSink)
    assert notebook.detect_mode(widget_ok=False) in ("proxy", "static")  # a Viewer with its own server
    with pytest.raises(ValueError, match="widget"):
        Viewer(mode="widget", new_server=True)
    monkeypatch.delenv("JUPYTERHUB_SERVICE_PREFIX")
    assert notebook.detect_mode() == "local"  # on a laptop the server stays the default: it is faster
    monkeypatch.setenv("UMIROBOT_VIEWER_MODE", "widget")
    assert notebook.detect_mode() == "widget"


def test_the_transport_is_found_through_the_entry_point(monkeypatch):
    monkeypatch.setattr(notebook, "_transports", {})
    factory = notebook.transport("widget")  # loads umirobot_edu.ui.widget_view via the package metadata
    assert isinstance(factory(height=200), WidgetSink)
    with pytest.raises(ValueError, match="widget"):
        notebook.register_transport("carrier-pigeon", factory)


# -- in JupyterLab, in Chromium ----------------------------------------------------------------------
SETUP = """\
import os
os.environ["JUPYTERHUB_SERVICE_PREFIX"] = "/user/e2e/"   # as on a hub: the widget view is the default
from umirobot_edu.viz.viewer import Viewer
from umirobot_edu.viz.drawing import ROOT, set_property
viewer = Viewer()
assert viewer.mode == "widget", viewer.mode
viewer.show(%r, gripper=0.5)
viewer
""" % (Q1,)
CELLS = [SETUP,
         'viewer.sink.send([set_property(f"{ROOT}/arm", "visible", False)])',
         'viewer.sink.send([set_property(f"{ROOT}/arm", "visible", True)])',
         f"viewer.show({Q2!r}, gripper=-0.5)"]
VIEW = ".umirobot-widget-view"


def _canvas(page) -> np.ndarray:
    from PIL import Image

    page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
    shot = page.locator(f"{VIEW} canvas").first.screenshot()
    return np.asarray(Image.open(io.BytesIO(shot)).convert("RGB")).astype(int)


def _run_cell(page, index: int, commands_before: int) -> int:
    page.evaluate(
        """(i) => { const nb = window.jupyterapp.shell.currentWidget;
                    nb.content.activeCellIndex = i;
                    return window.jupyterapp.commands.execute('notebook:run-cell'); }""", index)
    page.wait_for_function(f"() => Number(document.querySelector('{VIEW}').dataset.commands) > {commands_before}")
    return int(page.evaluate(f"() => Number(document.querySelector('{VIEW}').dataset.commands)"))


def test_widget_view_draws_and_moves_the_arm_in_jupyterlab(lab, tmp_path):
    from playwright.sync_api import sync_playwright  # checked by the fixture

    url, token, nbdir, note_children = lab
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell(src) for src in CELLS]
    nb.metadata["kernelspec"] = {"name": "umirobot-e2e", "display_name": "umirobot e2e", "language": "python"}
    nbformat.write(nb, nbdir / "widget_view.ipynb")
    shot = tmp_path / "failure.png"
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 1000})
            page.set_default_timeout(DEADLINE_S * 1000)
            try:
                page.goto(f"{url}/lab/tree/widget_view.ipynb?token={token}")
                page.wait_for_function(
                    """() => {
                        const w = window.jupyterapp && window.jupyterapp.shell.currentWidget;
                        const k = w && w.sessionContext && w.sessionContext.session && w.sessionContext.session.kernel;
                        return k && k.connectionStatus === 'connected' && k.status === 'idle';
                    }""")
                note_children()
                page.evaluate("""() => { const nb = window.jupyterapp.shell.currentWidget;
                                         nb.content.activeCellIndex = 0;
                                         return window.jupyterapp.commands.execute('notebook:run-cell'); }""")
                page.locator(f"{VIEW}[data-ready='1'] canvas").wait_for()
                n = int(page.evaluate(f"() => Number(document.querySelector('{VIEW}').dataset.commands)"))
                assert n > 50  # the whole scene arrived over the comm (no server, no port)
                page.wait_for_timeout(300)
                at_q1 = _canvas(page)
                n = _run_cell(page, 1, n)  # hide the arm: what is left is the stage
                empty = _canvas(page)
                n = _run_cell(page, 2, n)
                shown = _canvas(page)
                n = _run_cell(page, 3, n)
                at_q2 = _canvas(page)
                page.screenshot(path=str(tmp_path / "widget_view.png"))
            except Exception as exc:
                page.screenshot(path=str(shot))
                raise AssertionError(f"the browser test failed ({exc}); screenshot of the page: {shot}") from exc
        finally:
            browser.close()
    changed = lambda a, b: np.abs(a - b).max(axis=2) > 40  # noqa: E731 - grey levels beyond rendering noise
    assert at_q1.shape[0] > 200 and at_q1.shape[1] > 200, at_q1.shape
    arm = changed(empty, at_q1)
    assert arm.mean() > 0.005, "the arm covers almost no pixels of the widget's canvas"
    assert not changed(at_q1, shown).mean() > 0.001, "showing the arm again did not restore the same picture"
    assert changed(shown, at_q2).mean() > 0.003, "the picture did not change after viewer.show(q)"
