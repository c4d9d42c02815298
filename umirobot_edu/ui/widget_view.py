"""The live view over the notebook's widget channel: no server process, no port.

::

    from umirobot_edu.ui import widget_viewer
    viewer = widget_viewer()      # a Viewer drawing into a WidgetSink
    viewer                        # meshcat's own viewer, inside the cell
    viewer.show([0, 0.5, -0.5, 0, 0.3])

:class:`WidgetSink` is a :class:`~umirobot_edu.viz.sink.CommandSink` whose
transport is an `anywidget <https://anywidget.dev>`_ widget. Its front end is
meshcat's own three.js viewer (``meshcat/viewer/dist/main.min.js``, read from
the installed meshcat package: nothing is downloaded), and each batch of
commands crosses the widget's comm as binary buffers, one msgpack message per
command: the bytes the meshcat server would put on its WebSocket
(:mod:`umirobot_edu.viz.server`). So the view is live wherever the notebook
front end runs widgets (JupyterLab, a JupyterHub server; Colab and VS Code
are untested), and nothing listens on a port another user could reach.

The sink keeps meshcat's scene tree, like the server does, so a view shown
after drawing (or a second view, or a reloaded page) first receives the whole
scene, and :meth:`WidgetSink.scene_html` gives the static page.

Importing this module registers the ``"widget"`` transport with
:mod:`umirobot_edu.viz.notebook` (the package metadata also names it, so
``Viewer(mode="widget")`` finds it without importing ``ui`` first).
"""
from __future__ import annotations

import base64
import threading
from pathlib import Path
from typing import Any, Sequence

import anywidget
import traitlets
import umsgpack
from meshcat.servers.tree import SceneTree, find_node, walk

from umirobot_edu.viz import notebook
from umirobot_edu.viz.sink import CommandSink, MeshcatCommand, ViewerError
from umirobot_edu.viz.viewer import Viewer

__all__ = ["MeshcatWidget", "WidgetSink", "widget_viewer", "meshcat_viewer_js"]

STATIC = Path(__file__).with_name("static")
_COMMAND_TYPES = ("set_transform", "set_object", "delete", "set_property", "set_animation")


def meshcat_viewer_js() -> str:
    """The source of meshcat's three.js viewer bundle, as shipped inside the installed meshcat wheel."""
    import meshcat

    path = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"
    if not path.is_file():
        raise ViewerError(f"meshcat's viewer bundle is missing ({path}); reinstall meshcat (pip install meshcat)")
    return path.read_text(encoding="utf-8")


class MeshcatWidget(anywidget.AnyWidget):
    """The front end: meshcat's viewer in a cell. Fed by :class:`WidgetSink`, not used on its own."""

    _esm = STATIC / "widget_view.js"
    _meshcat_js = traitlets.Unicode("").tag(sync=True)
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
        self.widget = MeshcatWidget(_meshcat_js=meshcat_viewer_js(), height=int(height))
        self.widget.on_msg(self._on_message)
        self._tree = SceneTree()
        # one lock over "update the tree, send the batch" and "send the scene": a new view never
        # misses a batch, whichever thread draws (Viewer.follow draws from its own thread)
        self._lock = threading.Lock()
        self._closed = False
        self.batches_sent = 0
        self.views_greeted = 0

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

    def _apply(self, kind: str, path_str: str, data: bytes) -> None:
        # the meshcat server's bookkeeping (viz/server.py), so a late view gets the same scene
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

    def scene_commands(self) -> list[bytes]:
        """The scene drawn so far, as the msgpack messages that redraw it (objects before their transforms)."""
        out: list[bytes] = []
        for node in walk(self._tree):
            if node.object is not None:
                out.append(node.object)
            out += node.properties
            if node.transform is not None:
                out.append(node.transform)
            if node.animation is not None:
                out.append(node.animation)
        return out

    # -- the browser -> kernel direction --------------------------------------------------------
    def _on_message(self, _widget: Any, content: dict, _buffers: list) -> None:
        if not isinstance(content, dict) or content.get("type") != "hello":
            return
        with self._lock:
            if self._closed:
                return
            self.widget.send({"type": "scene", "to": str(content.get("id", ""))}, buffers=self.scene_commands())
            self.views_greeted += 1

    # -- the notebook ---------------------------------------------------------------------------
    def notebook_view(self) -> MeshcatWidget:
        """What the notebook displays: the widget (:mod:`umirobot_edu.viz.notebook` calls this)."""
        return self.widget

    def scene_html(self) -> str:
        """A self-contained HTML page of the scene drawn so far (meshcat's viewer inlined; works offline)."""
        with self._lock:
            messages = self.scene_commands()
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
