"""The meshcat server process behind :class:`umirobot_edu.viz.viewer.Viewer`, and the kernel's client for it.

:class:`MeshcatServer` (client side) is the viewer's default
:class:`~umirobot_edu.viz.sink.CommandSink`: it starts the process and talks
to it over one zmq REQ socket that never waits forever. The process itself is this
module run as ``python -m umirobot_edu.viz.server --parent-pid PID``; it prints two
lines, ``zmq_url=...`` and ``web_url=...``, then serves until its parent dies
or it receives SIGTERM. Compared with meshcat's own ``zmqserver`` it

* binds free ports chosen by the OS (no scanning from 6000/7000 upwards);
* exits on its own when the parent process (the Jupyter kernel) is gone: a
  watchdog polls ``getppid()``, and on Linux ``PR_SET_PDEATHSIG`` delivers
  SIGTERM at once when the parent is killed;
* accepts a ``batch`` command (one zmq round trip carrying many meshcat
  commands), and a ``frame`` (:mod:`umirobot_edu.viz.frames`: the
  transforms that changed, packed), which goes to each browser as **one**
  WebSocket message;
* never queues frames for a browser that stops reading (a closed tab, a
  stalled network): while its previous frame is still unsent, the next is
  dropped, and the first frame it can take again carries every node;
* serves ``/viewer/``, a page that opens its WebSocket relative to its own
  URL, so it also works behind jupyter-server-proxy (meshcat's page always
  connects to ``ws://<host>/``).

Only meshcat's scene tree, static viewer files and ZMQ/WebSocket bridge are
reused; this module knows nothing of robots.
"""
from __future__ import annotations

import argparse
import atexit
import contextlib
import os
import selectors
import signal
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from pathlib import Path
from typing import Sequence

import json
import logging
import socket

import umsgpack
import zmq

from .frames import FRAME_JS, FrameBook, FrameError, decode as decode_frame, transform_message
from .sink import CommandSink, MeshcatCommand, ViewerError

log = logging.getLogger(__name__)

VIEWER_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>UMIRobot viewer</title>
<style>body {margin: 0;} #meshcat-pane {width: 100vw; height: 100vh; overflow: hidden;}</style>
</head>
<body>
<div id="meshcat-pane"></div>
<script src="../static/main.min.js"></script>
<script>""" + FRAME_JS + """</script>
<script>
  var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
  // a message is a frame (our magic "UMF1": the transforms that changed) or one meshcat command
  var paths = new Map();
  window.umirobotFrames = 0;  // frames applied: read by the tests and benchmarks
  viewer.handle_command_message = function (msg) {
    viewer.num_messages_received++;
    var data = msg.data;
    if (data.byteLength >= 4 && new DataView(data).getUint32(0, true) === 0x31464d55) {
      var frame = umirobotDecodeFrame(data);
      if (frame === null) { console.warn("umirobot viewer: a malformed frame was dropped"); return; }
      umirobotApplyFrame(viewer, paths, frame);
      window.umirobotFrames++;
    } else {
      viewer.handle_command_bytearray(new Uint8Array(data));
    }
  };
  // the WebSocket lives at the server's root, i.e. this page's URL minus "viewer/..."
  var base = location.pathname.replace(/viewer\\/[^/]*$/, "");
  var scheme = location.protocol === "https:" ? "wss://" : "ws://";
  viewer.connect(scheme + location.host + base);
</script>
</body>
</html>
"""
#: a browser's WebSocket send buffer: small, so a browser that stops reading has frames dropped, not buffered
WS_SEND_BUFFER_BYTES = 256 * 1024
#: what a browser may send us (meshcat's page sends nothing we use): larger messages close its socket
WS_MAX_INCOMING_BYTES = 64 * 1024

#: meshcat's command names, the ones a batch may carry
BATCHABLE = ("set_transform", "set_object", "delete", "set_property", "set_animation")


def _set_parent_death_signal() -> None:
    """Ask Linux to send us SIGTERM when the thread that started us dies."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except Exception:  # pragma: no cover - the watchdog still covers us
        pass


def _make_bridge(host: str):
    import tornado.httpserver
    import tornado.ioloop
    import tornado.netutil
    import tornado.web
    import tornado.websocket
    import zmq
    from meshcat.servers import zmqserver
    from meshcat.servers.tree import SceneTree, find_node

    class ViewerPageHandler(tornado.web.RequestHandler):
        def get(self):
            self.set_header("Content-Type", "text/html; charset=utf-8")
            self.set_header("Cache-Control", "no-store")
            self.write(VIEWER_PAGE)

    class BrowserSocket(zmqserver.WebSocketHandler):
        """One browser's WebSocket: at most one frame in flight; a frame it cannot take yet is dropped."""

        def open(self):
            self.frame_in_flight = None
            self.missed_frame = False
            with contextlib.suppress(OSError, AttributeError):  # a small buffer: a stalled reader drops frames
                self.stream.socket.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, WS_SEND_BUFFER_BYTES)
            self.bridge.websocket_pool.add(self)
            self.bridge.send_scene(self)

        def on_message(self, message):
            # meshcat's page sends nothing we use: never let a browser's bytes break the server
            log.warning("viewer server: dropped a %d-byte message from a browser", len(message))

        def on_close(self):
            self.bridge.websocket_pool.discard(self)

        def send_frame(self, data: bytes, commands: list[bytes]) -> bool:
            if self.frame_in_flight is not None and not self.frame_in_flight.done():
                self.missed_frame = True  # the next frame it takes carries every node
                return False
            if self.missed_frame:
                data, self.missed_frame = self.bridge.book.full(commands), False
            try:
                self.frame_in_flight = self.write_message(data, binary=True)
            except tornado.websocket.WebSocketClosedError:
                self.bridge.websocket_pool.discard(self)
                return False
            return True

    class Bridge(zmqserver.ZMQWebSocketBridge):
        """meshcat's bridge on OS-chosen ports, plus ``batch``, ``frame`` and ``/viewer/``."""

        def __init__(self, host: str):  # noqa: D401 - deliberately not calling super().__init__
            self.host = host
            self.websocket_pool = set()
            self.tree = SceneTree()
            self.book = FrameBook()
            self.stats = {"frames_in": 0, "frames_out": 0, "frames_dropped": 0}
            self.app = tornado.web.Application(
                [
                    (r"/viewer/?", ViewerPageHandler),
                    (r"/static/(.*)", zmqserver.StaticFileHandlerNoCache,
                     {"path": zmqserver.VIEWER_ROOT, "default_filename": zmqserver.VIEWER_HTML}),
                    (r"/", BrowserSocket, {"bridge": self}),
                ],
                websocket_max_message_size=WS_MAX_INCOMING_BYTES,
            )
            self.ioloop = tornado.ioloop.IOLoop.current()
            self.zmq_socket, self.zmq_stream, _ = self.setup_zmq(f"tcp://{host}:*")
            self.zmq_url = self.zmq_socket.getsockopt(zmq.LAST_ENDPOINT).decode()
            sockets = tornado.netutil.bind_sockets(0, host)
            server = tornado.httpserver.HTTPServer(self.app)
            server.add_sockets(sockets)
            self.fileserver_port = sockets[0].getsockname()[1]
            self.web_url = f"http://{host}:{self.fileserver_port}/static/"

        def _apply(self, cmd: str, path_bytes: bytes, data: bytes, broadcast: bool = True) -> None:
            # the same bookkeeping as meshcat's handle_zmq, without the reply
            path_str = path_bytes.decode("utf-8")
            path = [p for p in path_str.split("/") if p]
            node = find_node(self.tree, path)
            cache_hit = cmd == "set_object" and node.object is not None and node.object == data
            if broadcast and not cache_hit:
                for websocket in list(self.websocket_pool):
                    websocket.write_message(data, binary=True)
            if cmd in ("set_transform", "delete") and broadcast:
                self.book.forget(path_str)  # newer than any frame's matrix for that subtree
            if cmd == "set_transform":
                node.transform = data
            elif cmd == "set_object":
                node.object = data
                node.properties = []
            elif cmd == "set_property":
                node.properties.append(data)
            elif cmd == "set_animation":
                node.animation = data
            elif cmd == "delete":
                if path:
                    parent = find_node(self.tree, path[:-1])
                    parent.pop(path[-1], None)
                else:
                    self.tree = SceneTree()

        def send_scene(self, websocket):
            super().send_scene(websocket)
            # the names and latest matrices of every node frames move: the frames after this one name nothing new
            websocket.write_message(self.book.full(), binary=True)

        def _sync_tree(self) -> None:
            # frames keep the latest matrices in the book (no msgpack per frame); a static page needs them
            for node_id, m in self.book.latest.items():
                path = self.book.paths[node_id]
                find_node(self.tree, [p for p in path.split("/") if p]).transform = transform_message(path, m)

        def _frame(self, data: bytes) -> None:
            try:
                frame = decode_frame(data)
                commands = [(umsgpack.unpackb(c), c) for c in frame.commands]
                if not all(isinstance(d, dict) and d.get("type") in BATCHABLE and isinstance(d.get("path"), str)
                           for d, _ in commands):
                    raise FrameError("a frame may carry only meshcat's drawing commands")
                self.book.record(frame)
            except (FrameError, umsgpack.UnpackException, ValueError) as exc:
                log.warning("viewer server: dropped a malformed frame (%s)", exc)
                self.zmq_socket.send(f"error: a malformed frame ({exc})".encode())
                return
            for d, c in commands:
                self._apply(d["type"], d["path"].encode(), c, broadcast=False)
            self.stats["frames_in"] += 1
            for websocket in list(self.websocket_pool):
                sent = websocket.send_frame(data, frame.commands)
                self.stats["frames_out" if sent else "frames_dropped"] += 1
            self.zmq_socket.send(b"ok")

        def handle_zmq(self, frames):
            if frames and frames[0] == b"frame" and len(frames) == 2:
                self._frame(frames[1])
            elif frames and frames[0] == b"stats":
                self.zmq_socket.send(json.dumps(dict(self.stats, clients=len(self.websocket_pool))).encode())
            elif frames and frames[0] == b"get_scene":
                self._sync_tree()
                super().handle_zmq(frames)
            elif frames and frames[0] == b"batch":
                body = frames[1:]
                if len(body) % 3:
                    self.zmq_socket.send(b"error: a batch needs (type, path, data) triples")
                    return
                for i in range(0, len(body), 3):
                    cmd = body[i].decode("utf-8")
                    if cmd not in BATCHABLE:
                        self.zmq_socket.send(f"error: {cmd!r} cannot be batched".encode())
                        return
                for i in range(0, len(body), 3):
                    self._apply(body[i].decode("utf-8"), body[i + 1], body[i + 2])
                self.zmq_socket.send(b"ok")
            elif frames and frames[0] == b"clients":
                self.zmq_socket.send(str(len(self.websocket_pool)).encode())
            elif frames and frames[0] == b"capture_image":
                # meshcat would wait for a browser forever; never block the kernel
                self.zmq_socket.send(b"error: capture_image is not supported")
            else:
                super().handle_zmq(frames)

    return Bridge(host)


# == the client side: used by the kernel ==========================================================
class MeshcatServer(CommandSink):
    """One meshcat server process (:mod:`umirobot_edu.viz.server`) and a socket to it: a command sink.

    Parameters
    ----------
    host : str
        Interface for the web and zmq servers (loopback by default).
    start_timeout, request_timeout : float
        Seconds to wait for the process to start / for one request's answer.
    """

    def __init__(self, host: str = "127.0.0.1", start_timeout: float = 30.0, request_timeout: float = 10.0):
        self.host = host
        self.request_timeout = request_timeout
        self._lock = threading.RLock()
        self._log = tempfile.TemporaryFile()
        cmd = [sys.executable, "-W", "ignore::DeprecationWarning", "-m", "umirobot_edu.viz.server",
               "--host", host, "--parent-pid", str(os.getpid())]
        # PR_SET_PDEATHSIG fires when the *thread* that forked dies: only ask for it from the main thread
        if threading.current_thread() is threading.main_thread():
            cmd.append("--pdeathsig")
        env = dict(os.environ)
        package_parent = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = os.pathsep.join([package_parent] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
        # own session: a Ctrl-C / kernel interrupt must not kill the server
        self.process = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                        stderr=self._log, env=env, start_new_session=True)
        atexit.register(self.stop)
        try:
            urls = self._read_urls(start_timeout)
        except BaseException:
            self.stop()
            raise
        self.zmq_url, self.web_url = urls["zmq_url"], urls["web_url"]
        self.port = int(self.web_url.rsplit(":", 1)[1].split("/")[0])
        self.viewer_url = f"http://{host}:{self.port}/viewer/"
        self._context = zmq.Context.instance()
        self._socket = None
        self._book = FrameBook()  # the node ids of frames; the server process learns them from the frames
        self._connect()

    def _read_urls(self, timeout: float) -> dict[str, str]:
        urls: dict[str, str] = {}
        deadline = time.monotonic() + timeout
        buffer = b""
        with selectors.DefaultSelector() as sel:
            sel.register(self.process.stdout, selectors.EVENT_READ)
            while len(urls) < 2:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise ViewerError(f"the meshcat server did not start within {timeout:.0f} s{self._log_tail()}")
                if not sel.select(left):
                    continue
                chunk = os.read(self.process.stdout.fileno(), 4096)
                if not chunk:
                    code = self.process.wait(timeout=5)
                    raise ViewerError(f"the meshcat server exited at start (exit code {code}){self._log_tail()}")
                buffer += chunk
                *lines, buffer = buffer.split(b"\n")
                for line in lines:
                    key, _, value = line.decode("utf-8", "replace").strip().partition("=")
                    if key in ("zmq_url", "web_url"):
                        urls[key] = value
        self.process.stdout.close()
        return urls

    def _log_tail(self) -> str:
        try:
            self._log.seek(0)
            text = self._log.read().decode("utf-8", "replace").strip()
        except (OSError, ValueError):
            return ""
        return f":\n{text[-2000:]}" if text else ""

    def _connect(self) -> None:
        if self._socket is not None:
            self._socket.close(linger=0)
        s = self._context.socket(zmq.REQ)
        s.setsockopt(zmq.LINGER, 0)
        s.setsockopt(zmq.RCVTIMEO, int(self.request_timeout * 1000))
        s.setsockopt(zmq.SNDTIMEO, int(self.request_timeout * 1000))
        s.connect(self.zmq_url)
        self._socket = s

    @property
    def pid(self) -> int:
        return self.process.pid

    @property
    def alive(self) -> bool:
        return self.process.poll() is None and self._socket is not None

    def request(self, frames: list[bytes]) -> bytes:
        """Send one multipart request and return the answer (never waits forever)."""
        with self._lock:
            if not self.alive:
                code = self.process.poll()
                why = "was stopped" if code is None or self._socket is None else f"exited (code {code})"
                raise ViewerError(f"the meshcat server {why}; create a new Viewer()")
            try:
                self._socket.send_multipart(frames)
                reply = self._receive()
            except zmq.Again:
                self._connect()  # a REQ socket is unusable after a missed reply
                code = self.process.poll()
                if code is not None:
                    raise ViewerError(f"the meshcat server exited (code {code}); create a new Viewer()") from None
                raise ViewerError(
                    f"the meshcat server (pid {self.pid}) did not answer within {self.request_timeout:.0f} s"
                ) from None
        if reply.startswith(b"error"):
            raise ViewerError(f"the meshcat server refused the request: {reply.decode('utf-8', 'replace')}")
        return reply

    def _receive(self) -> bytes:
        # wait in short slices so a dead server is noticed at once, not after the timeout
        deadline = time.monotonic() + self.request_timeout
        while not self._socket.poll(100, zmq.POLLIN):
            if self.process.poll() is not None or time.monotonic() > deadline:
                raise zmq.Again()
        return self._socket.recv()

    @staticmethod
    def _frames(command: MeshcatCommand) -> list[bytes]:
        # meshcat's own wire format: (type, path, msgpack of the lowered dict)
        lowered = command.lower()
        return [lowered["type"].encode(), lowered["path"].encode(), umsgpack.packb(lowered)]

    def send(self, commands: Sequence[MeshcatCommand]) -> None:
        """Send meshcat commands as one batch: one round trip, one frame in the browser."""
        if not commands:
            return
        frames = [b"batch"]
        for c in commands:
            frames += self._frames(c)
        self.request(frames)

    def send_frame(self, transforms, commands: Sequence[MeshcatCommand] = ()) -> None:
        """Send one frame (:mod:`umirobot_edu.viz.frames`): one round trip, one WebSocket message per browser."""
        packed = [umsgpack.packb(c.lower()) for c in commands]
        with self._lock:
            data = self._book.encode(transforms, packed)
            try:
                self.request([b"frame", data])
            except ViewerError:
                self._book = FrameBook()  # the server may not have learnt the names: name every node again
                raise

    def check(self) -> None:
        """Raise :class:`ViewerError` when the server process is gone (a cheap check, no request)."""
        if self._socket is None:
            raise ViewerError("the meshcat server was stopped; create a new Viewer()")
        code = self.process.poll()
        if code is not None:
            raise ViewerError(f"the meshcat server exited (code {code}); create a new Viewer()")

    def stats(self) -> dict:
        """The server's frame counters: frames received, sent to browsers, dropped for browsers not reading."""
        return json.loads(self.request([b"stats"]))

    def send_each(self, commands: Sequence[MeshcatCommand]) -> None:
        """Send commands one request each, as meshcat-python does (the benchmark's reference)."""
        for c in commands:
            self.request(self._frames(c))

    def scene_html(self) -> str:
        """The self-contained static page of the current scene (three.js inlined)."""
        return self.request([b"get_scene"]).decode("utf-8")

    def n_clients(self) -> int:
        """How many browser tabs are connected right now."""
        return int(self.request([b"clients"]))

    def stop(self) -> None:
        """Stop the process (SIGTERM, then SIGKILL after 2 s). Safe to call twice."""
        with self._lock:
            if self._socket is not None:
                self._socket.close(linger=0)
                self._socket = None
            if self.process.poll() is None:
                self.process.terminate()
                try:
                    self.process.wait(timeout=2)
                except subprocess.TimeoutExpired:
                    self.process.kill()
                    self.process.wait()
            with contextlib.suppress(Exception):
                self._log.close()
        with contextlib.suppress(Exception):
            atexit.unregister(self.stop)

    def close(self) -> None:
        """The sink interface's name for :meth:`stop`."""
        self.stop()


_shared_server: MeshcatServer | None = None
_shared_lock = threading.Lock()


def shared_server() -> MeshcatServer:
    """This process's shared server, started on first use (or again after it stopped)."""
    global _shared_server
    with _shared_lock:
        if _shared_server is None or not _shared_server.alive:
            _shared_server = MeshcatServer()
        return _shared_server


def forget_shared_server(server: MeshcatServer) -> None:
    """After ``server`` stopped: the next :func:`shared_server` call starts a new one."""
    global _shared_server
    with _shared_lock:
        if _shared_server is server:
            _shared_server = None


# == the server side: runs in the subprocess =====================================================
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m umirobot_edu.viz.server")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--parent-pid", type=int, required=True)
    parser.add_argument("--pdeathsig", action="store_true",
                        help="exit when the starting thread dies (Linux; use only from a main thread)")
    args = parser.parse_args(argv)
    if args.pdeathsig:
        _set_parent_death_signal()
    if os.getppid() != args.parent_pid:  # the parent died before prctl took effect
        return 1
    warnings.simplefilter("ignore", DeprecationWarning)  # pyzmq 27 warns on import
    import tornado.ioloop

    bridge = _make_bridge(args.host)
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    # the parent stops reading stdout now; never block on or die from a full pipe
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    sys.stdout = open(1, "w", closefd=False)

    loop = tornado.ioloop.IOLoop.current()

    def watchdog() -> None:
        if os.getppid() != args.parent_pid:
            loop.stop()

    tornado.ioloop.PeriodicCallback(watchdog, 250).start()
    # SIGTERM keeps its default action: the process ends at once, the OS frees the ports
    try:
        loop.start()
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
