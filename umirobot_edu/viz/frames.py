"""The live view's frame: what changed since the last frame, in one compact binary message.

A :class:`~umirobot_edu.viz.viewer.Viewer` draws at the display's rate, not
at its caller's (:mod:`umirobot_edu.viz.pacing`): each frame carries only
the node transforms that changed, packed with their node ids into one
buffer, plus any meshcat commands the frame needs (the trail's line). The
kinematics stays in Python; the page only applies 4x4 matrices to meshcat's
named nodes (:data:`FRAME_JS`, shared by the widget view and the meshcat
server's page). Layout, little-endian, every section 4-byte aligned::

    offset  size        what
    0       4           magic b"UMF1"
    4       4           n_names: node names registered by this frame
    8       4           n_transforms
    12      4           n_commands
    16      ...         n_names x (u32 id, u32 length, UTF-8 path, zero padding to 4)
    ...     4 n         n_transforms x u32 node id
    ...     64 n        n_transforms x 16 float32: the matrix, column-major (meshcat's order)
    ...     ...         n_commands x (u32 length, msgpack of a meshcat command, zero padding to 4)

A node's id is registered (named) once, in the first frame that moves it; a
view that joins late gets every name and the latest matrix of every node in
one :meth:`FrameBook.full` frame. float32 is what the GPU draws with (about
1e-7 m at the arm's size).
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np
import umsgpack

MAGIC = b"UMF1"
#: a frame larger than this is refused on decoding (a frame of the arm is under 1 kB; a full trail ~8 kB)
MAX_FRAME_BYTES = 4 << 20
#: node ids are u32, but no scene needs more than this many moving nodes
MAX_NODES = 1 << 16
_HEADER = struct.Struct("<4sIII")
_U32 = struct.Struct("<I")


class FrameError(ValueError):
    """Bytes that are not a well-formed frame (wrong magic, truncated, oversized, unknown node)."""


def _pad(n: int) -> int:
    return (-n) % 4


@dataclass
class Frame:
    """A decoded frame: new names, the moved nodes' ids and matrices, and meshcat commands (msgpack bytes)."""

    names: dict[int, str] = field(default_factory=dict)
    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype="<u4"))
    matrices: np.ndarray = field(default_factory=lambda: np.zeros((0, 16), dtype="<f4"))
    commands: list[bytes] = field(default_factory=list)


def encode(names: dict[int, str], ids: Sequence[int], matrices: np.ndarray, commands: Sequence[bytes] = ()) -> bytes:
    """Pack one frame (``matrices``: (n, 16) column-major, or (n, 4, 4)) into its binary layout."""
    mats = np.ascontiguousarray(np.asarray(matrices, dtype=float).reshape(-1, 4, 4).transpose(0, 2, 1), dtype="<f4")
    if len(mats) != len(ids):
        raise ValueError(f"a frame needs one matrix per node id: {len(ids)} ids, {len(mats)} matrices")
    out = [_HEADER.pack(MAGIC, len(names), len(ids), len(commands))]
    for node_id, path in names.items():
        raw = path.encode("utf-8")
        out += [struct.pack("<II", node_id, len(raw)), raw, b"\0" * _pad(len(raw))]
    out += [np.asarray(ids, dtype="<u4").tobytes(), mats.tobytes()]
    for data in commands:
        out += [_U32.pack(len(data)), bytes(data), b"\0" * _pad(len(data))]
    return b"".join(out)


def decode(data: bytes) -> Frame:
    """Unpack and check a frame. Raises :class:`FrameError` on anything malformed or oversized."""
    view = memoryview(data)
    if len(view) > MAX_FRAME_BYTES:
        raise FrameError(f"a frame of {len(view)} bytes is over the {MAX_FRAME_BYTES}-byte limit")
    if len(view) < _HEADER.size:
        raise FrameError(f"a frame of {len(view)} bytes is shorter than its {_HEADER.size}-byte header")
    magic, n_names, n_tf, n_cmd = _HEADER.unpack_from(view, 0)
    if magic != MAGIC:
        raise FrameError(f"not a frame: magic {bytes(magic)!r}, expected {MAGIC!r}")
    if max(n_names, n_tf) > MAX_NODES or n_cmd > len(view) // 4:
        raise FrameError(f"a frame announcing {n_names} names, {n_tf} transforms, {n_cmd} commands is implausible")
    pos = _HEADER.size

    def take(n: int) -> memoryview:
        nonlocal pos
        if n < 0 or pos + n > len(view):
            raise FrameError(f"a truncated frame: needs {pos + n} bytes, has {len(view)}")
        chunk = view[pos: pos + n]
        pos += n
        return chunk

    frame = Frame()
    for _ in range(n_names):
        node_id, length = struct.unpack("<II", take(8))
        if node_id >= MAX_NODES:
            raise FrameError(f"node id {node_id} is over the limit of {MAX_NODES}")
        try:
            frame.names[node_id] = bytes(take(length)).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise FrameError(f"node {node_id}'s name is not UTF-8") from exc
        take(_pad(length))
    frame.ids = np.frombuffer(take(4 * n_tf), dtype="<u4").copy()
    mats = np.frombuffer(take(64 * n_tf), dtype="<f4").reshape(n_tf, 16)
    if not np.all(np.isfinite(mats)):
        raise FrameError("a frame holds a matrix that is not finite")
    frame.matrices = mats.copy()
    for _ in range(n_cmd):
        (length,) = _U32.unpack(take(4))
        frame.commands.append(bytes(take(length)))
        take(_pad(length))
    if pos != len(view):
        raise FrameError(f"{len(view) - pos} bytes after the frame's last section")
    return frame


def transform_message(path: str, column_major: np.ndarray) -> bytes:
    """meshcat's own ``set_transform`` message (msgpack) for a node, as a late view or a static page needs it."""
    return umsgpack.packb({"type": "set_transform", "path": path, "matrix": [float(x) for x in column_major]})


class FrameBook:
    """The node ids and the latest matrix of every node moved by frames: one per transport.

    The sender (the kernel's sink) assigns ids with :meth:`encode`; a receiver
    that forwards frames (the meshcat server process) learns them with
    :meth:`record`. Both can then greet a late view with :meth:`full` and give
    the latest transforms as meshcat messages (:meth:`transform_messages`).
    """

    def __init__(self) -> None:
        self.ids: dict[str, int] = {}
        self.paths: dict[int, str] = {}
        self.latest: dict[int, np.ndarray] = {}  # id -> (16,) float32, column-major

    def _name(self, path: str) -> tuple[int, bool]:
        node_id = self.ids.get(path)
        if node_id is not None:
            return node_id, False
        if len(self.ids) >= MAX_NODES:
            raise ValueError(f"more than {MAX_NODES} moving nodes in one view")
        node_id = len(self.ids)
        self.ids[path], self.paths[node_id] = node_id, path
        return node_id, True

    def encode(self, transforms: Iterable[tuple[str, np.ndarray]], commands: Sequence[bytes] = ()) -> bytes:
        """The frame moving ``transforms`` ((path, 4x4) pairs), naming the nodes it moves for the first time."""
        names, ids, mats = {}, [], []
        for path, T in transforms:
            node_id, new = self._name(path)
            if new:
                names[node_id] = path
            ids.append(node_id)
            mats.append(T)
        mats_arr = np.asarray(mats, dtype=float).reshape(-1, 4, 4)
        data = encode(names, ids, mats_arr, commands)
        column_major = mats_arr.transpose(0, 2, 1).reshape(-1, 16).astype("<f4")
        for node_id, m in zip(ids, column_major):
            self.latest[node_id] = m
        return data

    def record(self, frame: Frame) -> None:
        """Learn a received frame's names and latest matrices. Raises :class:`FrameError` for an unnamed id."""
        for node_id, path in frame.names.items():
            self.ids[path], self.paths[node_id] = node_id, path
        for node_id, m in zip(frame.ids.tolist(), frame.matrices):
            if node_id not in self.paths:
                raise FrameError(f"a frame moves node {node_id}, which no frame named")
            self.latest[node_id] = m

    def forget(self, path: str) -> None:
        """A ``delete`` or ``set_transform`` sent outside frames: its subtree's latest matrices no longer hold."""
        prefix = path.rstrip("/") + "/"
        for node_id in [i for i in self.latest if self.paths[i] == path or self.paths[i].startswith(prefix)
                        or path in ("", "/")]:
            del self.latest[node_id]

    def full(self, commands: Sequence[bytes] = ()) -> bytes:
        """One frame with every name and the latest matrix of every node: what a view that joins late needs."""
        ids = sorted(self.latest)
        mats = np.array([self.latest[i] for i in ids], dtype=float).reshape(-1, 4, 4).transpose(0, 2, 1)
        return encode(dict(self.paths), ids, mats, commands)

    def transform_messages(self) -> list[bytes]:
        """The latest matrices as meshcat ``set_transform`` messages (a static page replays these)."""
        return [transform_message(self.paths[i], m) for i, m in sorted(self.latest.items())]


#: the page's side, shared by the widget view (umirobot_edu/ui/static/widget_view.js) and the meshcat
#: server's page: decode a frame and apply it to a meshcat viewer. Plain functions, no module syntax, so
#: the same text runs as a classic script and inside an ES module.
FRAME_JS = r"""
// umirobot frames (umirobot_edu/viz/frames.py has the layout): node ids + float32 column-major 4x4 matrices
function umirobotSplitPath(path) { return path.split("/").filter((p) => p.length > 0); }

function umirobotDecodeFrame(data) {
  // data: ArrayBuffer, a typed array or a DataView; returns null for anything that is not a well-formed frame
  const buf = data instanceof ArrayBuffer ? new DataView(data)
    : new DataView(data.buffer, data.byteOffset, data.byteLength);
  const n = buf.byteLength;
  if (n < 16 || n > %(max)d) return null;
  if (buf.getUint32(0, true) !== 0x31464d55) return null;  // "UMF1"
  const nNames = buf.getUint32(4, true), nTf = buf.getUint32(8, true), nCmd = buf.getUint32(12, true);
  let pos = 16;
  const need = (k) => { if (pos + k > n) throw new Error("truncated frame"); };
  try {
    const names = [];
    const text = new TextDecoder();
    for (let i = 0; i < nNames; i++) {
      need(8);
      const id = buf.getUint32(pos, true), len = buf.getUint32(pos + 4, true);
      pos += 8; need(len);
      names.push([id, text.decode(new Uint8Array(buf.buffer, buf.byteOffset + pos, len))]);
      pos += len + ((4 - (len %% 4)) %% 4);
    }
    need(4 * nTf + 64 * nTf);
    const ids = new Array(nTf), mats = new Array(nTf);
    for (let i = 0; i < nTf; i++) ids[i] = buf.getUint32(pos + 4 * i, true);
    pos += 4 * nTf;
    for (let i = 0; i < nTf; i++) {
      const m = new Array(16);
      for (let k = 0; k < 16; k++) m[k] = buf.getFloat32(pos + 64 * i + 4 * k, true);
      mats[i] = m;
    }
    pos += 64 * nTf;
    const commands = [];
    for (let i = 0; i < nCmd; i++) {
      need(4);
      const len = buf.getUint32(pos, true);
      pos += 4; need(len);
      commands.push(new Uint8Array(buf.buffer, buf.byteOffset + pos, len));
      pos += len + ((4 - (len %% 4)) %% 4);
    }
    return { names, ids, mats, commands };
  } catch (err) {
    return null;
  }
}

function umirobotApplyFrame(viewer, paths, frame) {
  // paths: a Map id -> meshcat path (an array of names), kept per view; returns the transforms applied
  for (const [id, path] of frame.names) paths.set(id, umirobotSplitPath(path));
  let applied = 0;
  for (let i = 0; i < frame.ids.length; i++) {
    const path = paths.get(frame.ids[i]);
    if (path === undefined) continue;  // a node named in a frame this view never got: the next full frame names it
    viewer.set_transform(path, frame.mats[i]);
    applied += 1;
  }
  for (const c of frame.commands) viewer.handle_command_bytearray(c);
  viewer.set_dirty();
  return applied;
}
""" % {"max": MAX_FRAME_BYTES}
