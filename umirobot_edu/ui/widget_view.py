"""The live view over the notebook's widget channel: no server process, no port.

::

    from umirobot_edu.ui import widget_viewer
    viewer = widget_viewer()      # a Viewer drawing into a WidgetSink
    viewer                        # meshcat's own viewer, inside the cell
    viewer.show([0, 0.5, -0.5, 0, 0.3])

:class:`WidgetSink` is a :class:`~umirobot_edu.viz.sink.CommandSink` whose
transport is an `anywidget <https://anywidget.dev>`_ widget. Its front end is
meshcat's own three.js viewer (``meshcat/viewer/dist/main.min.js``, read from
the installed meshcat package: nothing is downloaded). What crosses the
widget's comm:

* the live pose: at most ``max_fps`` frames a second, each **one** comm
  message with one binary buffer, the transforms that changed
  (:mod:`umirobot_edu.viz.frames`; the page only applies the matrices);
* other drawing (the scene's meshes, colours, ghosts): one message per call,
  binary buffers of meshcat's own msgpack commands, the bytes the meshcat
  server would put on its WebSocket (:mod:`umirobot_edu.viz.server`);
* meshcat's 853 kB bundle: once per page and kernel, in a message answering
  a view that has not got it (never a synced value: a saved notebook keeps
  only this module's few kB per viewer).

So the view is live wherever the notebook front end runs widgets
(JupyterLab, a JupyterHub server; Colab and VS Code are untested), and
nothing listens on a port another user could reach.

The sink keeps meshcat's scene tree and the latest matrices, like the server
does, so a view shown after drawing (or a second view, or a reloaded page)
first receives the whole scene, and :meth:`WidgetSink.scene_html` gives the
static page. A message from a front end that is not what a view sends
(malformed, oversized) is dropped with a log line.

Importing this module registers the ``"widget"`` transport with
:mod:`umirobot_edu.viz.notebook` (the package metadata also names it, so
``Viewer(mode="widget")`` finds it without importing ``ui`` first).
"""
from __future__ import annotations

import base64
import functools
import logging
import threading
from pathlib import Path
from typing import Any, Sequence

import anywidget
import traitlets
import umsgpack
from meshcat.servers.tree import SceneTree, find_node, walk

from umirobot_edu.viz import notebook
from umirobot_edu.viz.frames import FRAME_JS, FrameBook
from umirobot_edu.viz.sink import CommandSink, MeshcatCommand, ViewerError
from umirobot_edu.viz.viewer import Viewer

__all__ = ["MeshcatWidget", "WidgetSink", "widget_viewer", "meshcat_viewer_js"]

log = logging.getLogger(__name__)
STATIC = Path(__file__).with_name("static")
_COMMAND_TYPES = ("set_transform", "set_object", "delete", "set_property", "set_animation")
#: what a view sends is a few dozen bytes ("hello"): anything larger, or of another kind, is dropped
MAX_FRONT_END_MESSAGE_BYTES = 4096
#: after a display, the scene goes to every view this much later (the front end has made the model by then);
#: a view that says hello later gets it again, addressed to it
BROADCAST_DELAY_S = 0.5
_bundle_broadcast = threading.Event()  # this kernel has sent meshcat's bundle to every page once


def meshcat_viewer_js() -> str:
    """The source of meshcat's three.js viewer bundle, as shipped inside the installed meshcat wheel."""
    import meshcat

    path = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"
    if not path.is_file():
        raise ViewerError(f"meshcat's viewer bundle is missing ({path}); reinstall meshcat (pip install meshcat)")
    return path.read_text(encoding="utf-8")


@functools.lru_cache(maxsize=1)
def _meshcat_bundle() -> bytes:
    # read once per kernel, sent only to a page that has not got it
    return meshcat_viewer_js().encode("utf-8")


class MeshcatWidget(anywidget.AnyWidget):
    """The front end: meshcat's viewer in a cell. Fed by :class:`WidgetSink`, not used on its own.

    Its module is the frame decoder (:data:`~umirobot_edu.viz.frames.FRAME_JS`)
    and ``ui/static/widget_view.js``; meshcat's bundle is not part of its state.
    """

    _esm = FRAME_JS + (STATIC / "widget_view.js").read_text(encoding="utf-8")
    height = traitlets.Int(480).tag(sync=True)


class WidgetSink(CommandSink):
    """A command sink that draws in meshcat viewers inside the notebook, over the widget comm.

    Parameters
    ----------
    height : int
        Height of the view in pixels.
    """

    def __init__(self, height: int = 480):
        if int(height) < 50:
            raise ValueError(f"height must be at least 50 pixels, got {height}")
        self.widget = MeshcatWidget(height=int(height))
        self.widget.on_msg(self._on_message)
        self._tree = SceneTree()
        self._book = FrameBook()  # node ids and the latest matrices of what frames move
        self._pages_with_bundle: set[str] = set()
        # one lock over "update the tree, send the batch" and "send the scene": a new view never
        # misses a batch, whichever thread draws (Viewer.follow draws from its own thread)
        self._lock = threading.Lock()
        self._closed = False
        self.batches_sent = 0
        self.frames_sent = 0
        self.views_greeted = 0
        self.bundles_sent = 0
        self.front_end_messages_dropped = 0

    # -- the kernel -> browser direction -------------------------------------------------------
    def send(self, commands: Sequence[MeshcatCommand]) -> None:
        """Send ``commands`` as one comm message (one buffer per command), in order."""
        if not commands:
            return
        lowered = [c.lower() for c in commands]
        for d in lowered:
            if d.get("type") not in _COMMAND_TYPES:
                raise ViewerError(f"the widget view cannot carry a {d.get('type')!r} command; "
                                  f"expected one of {_COMMAND_TYPES}")
        packed = [umsgpack.packb(d) for d in lowered]
        with self._lock:
            if self._closed:
                raise ViewerError("this widget view is closed; create a new Viewer")
            for d, data in zip(lowered, packed):
                self._apply(d["type"], d["path"], data)
            self.widget.send({"type": "batch"}, buffers=packed)
            self.batches_sent += 1

    def send_frame(self, transforms, commands: Sequence[MeshcatCommand] = ()) -> None:
        """Send one frame as one comm message with one binary buffer (:mod:`umirobot_edu.viz.frames`)."""
        lowered = [c.lower() for c in commands]
        packed = [umsgpack.packb(d) for d in lowered]
        with self._lock:
            if self._closed:
                raise ViewerError("this widget view is closed; create a new Viewer")
            for d, data in zip(lowered, packed):
                self._apply(d["type"], d["path"], data, from_frame=True)
            self.widget.send({"type": "frame"}, buffers=[self._book.encode(transforms, packed)])
            self.frames_sent += 1

    def check(self) -> None:
        if self._closed:
            raise ViewerError("this widget view is closed; create a new Viewer")

    def _apply(self, kind: str, path_str: str, data: bytes, from_frame: bool = False) -> None:
        # the meshcat server's bookkeeping (viz/server.py), so a late view gets the same scene
        if kind in ("set_transform", "delete") and not from_frame:
            self._book.forget(path_str)  # newer than any frame's matrix for that subtree
        path = [p for p in path_str.split("/") if p]
        if kind == "delete":
            if not path:
                self._tree = SceneTree()
            else:
                find_node(self._tree, path[:-1]).pop(path[-1], None)
            return
        node = find_node(self._tree, path)
        if kind == "set_transform":
            node.transform = data
        elif kind == "set_object":
            node.object, node.properties = data, []
        elif kind == "set_property":
            node.properties.append(data)
        else:
            node.animation = data

    def scene_commands(self, latest: bool = True) -> list[bytes]:
        """The scene drawn so far, as the msgpack messages that redraw it (objects before their transforms).

        ``latest`` adds the frames' latest matrices as ``set_transform`` messages (a static page needs them;
        a view gets them as one frame instead).
        """
        out: list[bytes] = []
        for node in walk(self._tree):
            if node.object is not None:
                out.append(node.object)
            out += node.properties
            if node.transform is not None:
                out.append(node.transform)
            if node.animation is not None:
                out.append(node.animation)
        return out + (self._book.transform_messages() if latest else [])

    # -- the browser -> kernel direction --------------------------------------------------------
    def _on_message(self, _widget: Any, content: Any, buffers: list) -> None:
        """A view's "hello": send it meshcat's bundle if its page lacks it, then the scene. Anything else is dropped."""
        hello = self._hello(content, buffers)
        if hello is None:
            self.front_end_messages_dropped += 1
            log.warning("umirobot widget view: dropped a malformed or oversized message from a front end: %.200r",
                        content)
            return
        view, page, wants_bundle = hello
        with self._lock:
            if self._closed:
                return
            if wants_bundle and page not in self._pages_with_bundle:
                self._pages_with_bundle.add(page)
                self.widget.send({"type": "bundle", "page": page}, buffers=[_meshcat_bundle()])
                self.bundles_sent += 1
            # the scene, then one frame naming every moving node at its latest matrix
            self.widget.send({"type": "scene", "to": view},
                             buffers=self.scene_commands(latest=False) + [self._book.full()])
            self.views_greeted += 1

    @staticmethod
    def _hello(content: Any, buffers: list) -> tuple[str, str, bool] | None:
        """(view id, page id, wants the bundle) of a well-formed hello, else None."""
        if not isinstance(content, dict) or content.get("type") != "hello" or buffers:
            return None
        view, page = content.get("id", ""), content.get("page", "")
        if not (isinstance(view, str) and isinstance(page, str) and len(view) <= 64 and len(page) <= 64):
            return None
        if len(repr(content)) > MAX_FRONT_END_MESSAGE_BYTES:
            return None
        return view, page, bool(content.get("bundle", False))

    # -- the notebook ---------------------------------------------------------------------------
    def notebook_view(self) -> MeshcatWidget:
        """What the notebook displays: the widget (:mod:`umirobot_edu.viz.notebook` calls this).

        Also sends, shortly after, the scene to every view: the kernel answers a view's hello only
        between cells, and with Run All the next cell (a control loop) may already be running.
        """
        timer = threading.Timer(BROADCAST_DELAY_S, self._broadcast)
        timer.daemon = True
        timer.start()
        return self.widget

    def _broadcast(self) -> None:
        with self._lock:
            if self._closed:
                return
            if not _bundle_broadcast.is_set():  # once per kernel; a page that missed it asks in its hello
                _bundle_broadcast.set()
                self.widget.send({"type": "bundle", "page": "*"}, buffers=[_meshcat_bundle()])
                self.bundles_sent += 1
            self.widget.send({"type": "scene", "to": "*"}, buffers=self.scene_commands(latest=False) + [self._book.full()])

    def scene_html(self) -> str:
        """A self-contained HTML page of the scene drawn so far (meshcat's viewer inlined; works offline)."""
        with self._lock:
            messages = self.scene_commands(latest=True)
        feed = "\n".join(
            f'viewer.handle_command_bytearray(Uint8Array.from(atob("{base64.b64encode(m).decode()}"), c => c.charCodeAt(0)));'
            for m in messages)
        script = meshcat_viewer_js().replace("</script", "<\\/script")
        return ("<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>UMIRobot viewer</title>\n"
                "<style>body {margin: 0;} #meshcat-pane {width: 100vw; height: 100vh; overflow: hidden;}</style>\n"
                f"</head><body><div id=\"meshcat-pane\"></div>\n<script>{script}</script>\n"
                "<script>var viewer = new MeshCat.Viewer(document.getElementById(\"meshcat-pane\"));\n"
                f"{feed}\n</script></body></html>\n")

    # -- lifecycle --------------------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Close the widget (its views go blank); sending afterwards raises :class:`ViewerError`."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self.widget.close()


def widget_sink(height: int = 480) -> WidgetSink:
    """The ``"widget"`` transport's factory, as :func:`umirobot_edu.viz.notebook.transport` calls it."""
    return WidgetSink(height=height)


def widget_viewer(robot=None, **kwargs) -> Viewer:
    """A :class:`~umirobot_edu.viz.viewer.Viewer` drawing over the widget channel (``Viewer(mode="widget")``).

    Keyword arguments go to :class:`~umirobot_edu.viz.viewer.Viewer` (``height``, ``trail``, ...).
    """
    if "sink" in kwargs or kwargs.get("new_server"):
        raise ValueError("widget_viewer() makes its own sink: pass neither sink= nor new_server=True")
    return Viewer(robot, mode="widget", **kwargs)


notebook.register_transport("widget", widget_sink)
