"""How a notebook shows the viewer: the display mode and the HTML it embeds.

Modes (``viewer.mode``):

* ``"local"`` - the kernel runs on this computer: an iframe of the live server;
* ``"proxy"`` - JupyterHub with jupyter-server-proxy: the same live view
  through ``<hub prefix>/proxy/<port>/viewer/``;
* ``"static"`` - a remote kernel without the proxy (Colab, a hub without it):
  a self-contained snapshot, redrawn on request;
* ``"widget"`` - no server at all: meshcat's viewer inside a notebook widget,
  fed over the widget's comm. The default on JupyterHub (no unauthenticated
  port for other users to reach). The transport is a plug: the ``ui`` layer
  registers it (:func:`register_transport`, or the
  ``umirobot_edu.viewer_transports`` entry point), so this layer never
  imports widget libraries.

``UMIROBOT_VIEWER_MODE`` (or ``Viewer(mode=...)``) overrides the detection,
e.g. ``static`` behind an SSH tunnel.
"""
from __future__ import annotations

import html
import importlib.util
import os
import sys
from importlib import metadata
from typing import Any, Callable

from .sink import CommandSink, ViewerError

MODES = ("local", "proxy", "static", "widget")
#: the entry-point group where a layer above names its transports (pyproject's ``[project.entry-points]``)
TRANSPORT_GROUP = "umirobot_edu.viewer_transports"

_transports: dict[str, Callable[..., CommandSink]] = {}


def register_transport(name: str, factory: Callable[..., CommandSink]) -> None:
    """Make ``factory(height=...)`` the sink of ``Viewer(mode=name)`` (the ``ui`` layer registers ``"widget"``)."""
    if name != "widget":
        raise ValueError(f"only the 'widget' transport is pluggable, got {name!r}")
    if not callable(factory):
        raise TypeError(f"a transport factory must be callable (height=...) -> CommandSink, got {factory!r}")
    _transports[name] = factory


def _entry_point(name: str):
    return next((ep for ep in metadata.entry_points(group=TRANSPORT_GROUP) if ep.name == name), None)


def transport(name: str) -> Callable[..., CommandSink]:
    """The factory registered for transport ``name``, loading its entry point if nobody registered it yet."""
    if name not in _transports:
        ep = _entry_point(name)
        if ep is None:
            raise ViewerError(f"no {name!r} viewer transport is installed: import umirobot_edu.ui.widget_view "
                              "(needs anywidget: pip install anywidget) or reinstall umirobot-edu")
        ep.load()  # the module registers itself; a bare factory is accepted too
        if name not in _transports:
            register_transport(name, ep.load())
    return _transports[name]


def widget_available() -> bool:
    """Whether the widget transport can be used here (registered or installed, and anywidget present)."""
    if importlib.util.find_spec("anywidget") is None:
        return False
    return "widget" in _transports or _entry_point("widget") is not None


def detect_mode(requested: str | None = None, *, widget_ok: bool = True) -> str:
    """Choose how the notebook shows the viewer: ``"local"``, ``"proxy"``, ``"static"`` or ``"widget"``.

    A remote kernel is recognised by ``JUPYTERHUB_SERVICE_PREFIX`` (JupyterHub)
    or Google Colab. On a hub the widget view is the default (then the
    proxy, then a snapshot); Colab gets the snapshot unless asked for
    ``"widget"`` (untested there). ``widget_ok=False`` (a Viewer with its own
    server) leaves the widget out.
    """
    mode = requested or os.environ.get("UMIROBOT_VIEWER_MODE") or None
    if mode is not None:
        if mode not in MODES:
            raise ValueError(f"viewer mode must be one of {MODES}, got {mode!r}")
        if mode == "widget" and not widget_ok:
            raise ValueError("viewer mode 'widget' draws without a server: do not also ask for new_server=True or a sink")
        return mode
    colab = "google.colab" in sys.modules or "COLAB_RELEASE_TAG" in os.environ
    hub = bool(os.environ.get("JUPYTERHUB_SERVICE_PREFIX"))
    if not (colab or hub):
        return "local"
    if hub and widget_ok and widget_available():
        return "widget"
    if hub and importlib.util.find_spec("jupyter_server_proxy") is not None:
        return "proxy"
    return "static"


def browser_url(mode: str, local_url: str, port: int) -> str | None:
    """Where the notebook's browser finds the live page (``None`` in static mode)."""
    if mode == "local":
        return local_url
    if mode == "proxy":
        prefix = os.environ.get("JUPYTERHUB_SERVICE_PREFIX", "/").rstrip("/")
        return f"{prefix}/proxy/{port}/viewer/"
    return None


def mode_note(mode: str, url: str | None) -> str:
    if mode == "local":
        return f"UMIRobot viewer: live (local server, also at {url})"
    if mode == "proxy":
        return f"UMIRobot viewer: live through jupyter-server-proxy ({url})"
    if mode == "widget":
        return "UMIRobot viewer: live in a notebook widget (shown by display(viewer); no server, no port)"
    # one caption for every place a snapshot is shown: a remote kernel's notebook, Colab, the course's website
    return ("UMIRobot viewer: static snapshot (no live view reaches this page: a remote kernel without "
            "jupyter-server-proxy, Colab, or the course's website); in a running notebook, "
            "viewer.refresh() redraws it")


class NotebookView:
    """The viewer's cells: the HTML of the view, its display handles, the static redraw.

    Parameters
    ----------
    mode : str
        One of :data:`MODES`.
    height : int
        Height of the view in pixels.
    url : callable
        Gives the live page's URL for the notebook's browser (live modes).
    snapshot : callable
        Gives the self-contained page of the scene (static mode).
    widget : callable, optional
        Gives the object to display in widget mode (the sink's ``notebook_view()``).
    """

    def __init__(self, mode: str, height: int, url: Callable[[], str | None], snapshot: Callable[[], str],
                 widget: Callable[[], Any] | None = None):
        self.mode, self.height = mode, int(height)
        self._url, self._snapshot, self._widget = url, snapshot, widget
        self.told_mode = False
        self._handles: list = []

    def html(self) -> str:
        style = f"width: 100%; height: {self.height}px; border: none"
        if self.mode == "widget":  # a widget is displayed, not embedded as HTML
            return f'<div class="umirobot-viewer">{html.escape(mode_note(self.mode, None))}</div>'
        if self.mode == "static":
            frame = f'<iframe srcdoc="{html.escape(self._snapshot(), quote=True)}" style="{style}"></iframe>'
        else:
            frame = f'<iframe src="{html.escape(self._url(), quote=True)}" style="{style}"></iframe>'
        note = ""
        if not self.told_mode or self.mode == "static":  # say the mode once; a snapshot always says so
            note = f'<div style="font: 12px sans-serif; color: #555">{html.escape(mode_note(self.mode, self._url()))}</div>'
            self.told_mode = True
        return f'<div class="umirobot-viewer">{frame}{note}</div>'

    def display(self):
        """Show the view in the current cell and return the display handle."""
        from IPython.display import HTML, display as ipy_display

        if self.mode == "widget" and self._widget is not None:
            handle = ipy_display(self._widget(), display_id=True)
            self._handles.append(handle)
            return handle
        handle = ipy_display(HTML(self.html()), display_id=True)
        self._handles.append(handle)
        return handle

    def refresh(self) -> None:
        """Redraw the static snapshots shown so far (live modes update by themselves)."""
        if self.mode != "static":
            return
        from IPython.display import HTML

        for handle in self._handles:
            if handle is not None:
                handle.update(HTML(self.html()))
