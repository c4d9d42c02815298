"""The UMIRobot in a meshcat 3-D view, inside JupyterLab or a browser tab.

::

    from umirobot_edu.viz.viewer import Viewer
    viewer = Viewer()            # starts (or reuses) this kernel's meshcat server
    viewer                       # shows the view in the notebook
    viewer.show([0, 0.5, -0.5, 0, 0.3], gripper=0.4)

One server process serves every :class:`Viewer` of a kernel, on ports the OS
picks (``Viewer(new_server=True)`` starts a private one). It stops with
:meth:`Viewer.close` (or at the end of a ``with`` block) - for every Viewer
sharing it, so code handed a viewer should not close it - when Python exits,
and on its own when the kernel is killed or restarted.
Nothing here waits for a browser: drawing works with no tab open.

Display modes (``viewer.mode``):

* ``"local"`` - the kernel runs on this computer: an iframe of the live server;
* ``"proxy"`` - JupyterHub with jupyter-server-proxy: the same live view
  through ``<hub prefix>/proxy/<port>/viewer/``;
* ``"static"`` - a remote kernel without the proxy (Colab, a hub without it):
  a self-contained snapshot, redrawn by :meth:`Viewer.refresh`.

Set ``Viewer(mode=...)`` or the environment variable ``UMIROBOT_VIEWER_MODE``
to choose yourself (e.g. ``static`` behind an SSH tunnel).
"""
from __future__ import annotations

import contextlib
import html
import importlib.util
import io
import math
import os
import sys
import threading
import time
import warnings
import weakref
import webbrowser
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

with warnings.catch_warnings():  # meshcat imports zmq.eventloop.ioloop, deprecated in pyzmq 17+
    warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat.geometry as g
    from meshcat.animation import AnimationClip, AnimationTrack, Animation
    from meshcat.path import Path as MeshcatPath
    from meshcat.transformations import quaternion_from_matrix

from . import scene as scene
from .server import (MeshcatServer, ViewerError, forget_shared_server, shared_server,
                         _delete, _set_object, _set_property, _set_transform)

__all__ = ["Viewer", "ViewerError", "Recording", "MeshcatServer", "detect_mode"]

ROOT = "/meshcat/umirobot"
MODES = ("local", "proxy", "static")


def detect_mode(requested: str | None = None) -> str:
    """Choose how the notebook shows the viewer: ``"local"``, ``"proxy"`` or ``"static"``.

    A remote kernel is recognised by ``JUPYTERHUB_SERVICE_PREFIX`` (JupyterHub)
    or Google Colab; there the live view needs jupyter-server-proxy.
    """
    mode = requested or os.environ.get("UMIROBOT_VIEWER_MODE") or None
    if mode is not None:
        if mode not in MODES:
            raise ValueError(f"viewer mode must be one of {MODES}, got {mode!r}")
        return mode
    colab = "google.colab" in sys.modules or "COLAB_RELEASE_TAG" in os.environ
    hub = bool(os.environ.get("JUPYTERHUB_SERVICE_PREFIX"))
    if not (colab or hub):
        return "local"
    if hub and importlib.util.find_spec("jupyter_server_proxy") is not None:
        return "proxy"
    return "static"


def _material(color: int, opacity: float = 1.0, **extra):
    return g.MeshPhongMaterial(color=color, opacity=opacity, **extra)


@dataclass
class Recording:
    """Configurations drawn while recording: ``times`` (N,) s from the start, ``q`` (N, 5), ``gripper`` (N,)."""

    times: np.ndarray
    q: np.ndarray
    gripper: np.ndarray

    def __len__(self) -> int:
        return len(self.times)


class Viewer:
    """A meshcat view of the UMIRobot.

    Parameters
    ----------
    robot : SerialManipulator, optional
        The kinematic model; ``UMIRobot()`` by default.
    open_browser : bool
        Open the live view in a browser tab (local mode).
    new_server : bool
        Start a private server instead of sharing this kernel's.
    show_frames : bool
        Draw the axes of every DH frame (x red, y green, z blue).
    trail, trail_length
        Draw the path of the flange, keeping at most ``trail_length`` points.
    mode : {"local", "proxy", "static"}, optional
        How the notebook shows the view; detected by default (:func:`detect_mode`).
    height : int
        Height of the notebook view in pixels.
    """

    def __init__(self, robot=None, open_browser: bool = False, *, new_server: bool = False,
                 show_frames: bool = False, trail: bool = False, trail_length: int = 500,
                 mode: str | None = None, height: int = 480):
        if robot is None:
            from umirobot_edu.maths.kinematics import UMIRobot

            robot = UMIRobot()
        if int(trail_length) < 2:
            raise ValueError(f"trail_length must be at least 2 points, got {trail_length}")
        self.robot = robot
        self.model = scene.ArmModel(robot)
        self.mode = detect_mode(mode)
        self.height = int(height)
        self._own_server = bool(new_server)
        self._server = MeshcatServer() if new_server else shared_server()
        if new_server:  # a private server goes when its Viewer is garbage collected
            weakref.finalize(self, self._server.stop)
        self._closed = False
        self._lock = threading.RLock()
        self._q = np.zeros(robot.n)
        self._gripper = 0.0
        self._show_frames = bool(show_frames)
        self._trail_on = bool(trail)
        self._trail: deque = deque(maxlen=int(trail_length))
        self._recording: list | None = None
        self._ghost_built = False
        self._stl_count = 0
        self._objects: dict[str, str] = {}
        self._boxes: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._counters: dict[str, int] = {}
        self._follow_thread: threading.Thread | None = None
        self._follow_stop = threading.Event()
        self.follow_error: BaseException | None = None
        self._handles: list = []
        self._told_mode = False
        self._draw_scene()
        if open_browser:
            webbrowser.open(self.url or self.web_url, new=2)

    # -- set-up ------------------------------------------------------------------------------
    def _arm_commands(self, prefix: str, opacity: float = 1.0, color: int | None = None) -> list[dict]:
        cmds = []
        for part in self.model.parts:
            path = f"{prefix}/f{part.frame}/{part.name}"
            cmds.append(_set_object(path, g.Mesh(part.geometry, _material(color or part.color, opacity))))
            cmds.append(_set_transform(path, part.offset))
        finger = g.Box(list(scene.FINGER_SIZE))
        for side in ("finger_l", "finger_r"):
            cmds.append(_set_object(f"{prefix}/f5/{side}/geom", g.Mesh(finger, _material(color or scene.PRINTED, opacity))))
        return cmds

    def _draw_scene(self) -> None:
        cmds = [_delete(ROOT)]
        # camera: orbit target near the arm, eye ahead-right-above (the camera frame is y-up)
        cmds.append(_set_transform("/Cameras/default", scene.transform(p=(0.10, 0.0, 0.04))))
        cmds.append(_set_property("/Cameras/default/rotated/<object>", "position", [0.26, 0.16, 0.30]))
        cmds.append(_set_property("/Axes", "visible", False))
        grid = np.diag([0.05, 0.05, 0.05, 1.0])  # 1 m grid of 2.5 cm cells at the table top
        grid[2, 3] = scene.TABLE_TOP_Z
        cmds.append(_set_transform("/Grid", grid))
        cmds += self._arm_commands(f"{ROOT}/arm")
        for i in range(6):
            path = f"{ROOT}/arm/f{i}/axes"
            cmds.append(_set_object(path, g.triad(0.04)))
            cmds.append(_set_property(path, "visible", self._show_frames))
        cmds += self._pose_commands(f"{ROOT}/arm", self._q, self._gripper)
        self._server.send(cmds)

    def _pose_commands(self, prefix: str, q: np.ndarray, gripper: float) -> list[dict]:
        F = self.robot.frames(q)
        cmds = [_set_transform(f"{prefix}/f{i}", F[i]) for i in range(6)]
        left, right = self.model.finger_transforms(gripper)
        cmds.append(_set_transform(f"{prefix}/f5/finger_l", left))
        cmds.append(_set_transform(f"{prefix}/f5/finger_r", right))
        return cmds

    # -- drawing -----------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise ViewerError("this Viewer is closed; create a new one with Viewer()")

    def _check_q(self, q) -> np.ndarray:
        if isinstance(q, np.ndarray) and q.shape == (self.robot.n,) and q.dtype.kind == "f" and np.all(np.isfinite(q)):
            return q.astype(float)  # the hot path (follow, benchmarks)
        from umirobot_edu.maths.kinematics import check_q

        return check_q(q, self.robot.n, allow_batch=False)

    @staticmethod
    def _check_gripper(gripper) -> float:
        try:
            value = float(gripper)
        except (TypeError, ValueError):
            raise ValueError(f"gripper must be servo 6's angle in radians (a number), got {gripper!r}") from None
        if not math.isfinite(value):
            raise ValueError(f"gripper must be a finite angle in radians, got {value}")
        return value

    def show(self, q, gripper: float | None = None) -> None:
        """Draw the arm at configuration ``q`` (radians, (5,)); all links move in one message.

        ``gripper`` is servo 6's angle in radians (-pi/2 closed .. +pi/2 open);
        ``None`` keeps the last one. Angles outside the joint limits are drawn
        as given.
        """
        self._check_open()
        arr = self._check_q(q)
        g_val = self._gripper if gripper is None else self._check_gripper(gripper)
        with self._lock:
            self._q, self._gripper = arr.copy(), g_val
            cmds = self._pose_commands(f"{ROOT}/arm", arr, g_val)
            if self._trail_on:
                cmds += self._trail_commands(self.robot.frames(arr)[5][:3, 3])
            if self._recording is not None:
                self._recording.append((time.monotonic(), arr.copy(), g_val))
            self._server.send(cmds)

    @property
    def q(self) -> np.ndarray:
        """The configuration drawn last."""
        return self._q.copy()

    @property
    def gripper(self) -> float:
        return self._gripper

    @property
    def show_frames(self) -> bool:
        return self._show_frames

    @show_frames.setter
    def show_frames(self, value: bool) -> None:
        self._check_open()
        self._show_frames = bool(value)
        self._server.send([_set_property(f"{ROOT}/arm/f{i}/axes", "visible", self._show_frames) for i in range(6)])

    # -- trail ------------------------------------------------------------------------------
    def _trail_commands(self, point: np.ndarray) -> list[dict]:
        if self._trail and np.linalg.norm(self._trail[-1] - point) < 5e-4:
            return []
        self._trail.append(np.array(point, dtype=float))
        if len(self._trail) < 2:
            return []
        pts = np.array(self._trail, dtype=np.float32).T
        line = g.Line(g.PointsGeometry(pts), g.LineBasicMaterial(color=0xD81B60, linewidth=2))
        return [_set_object(f"{ROOT}/trail", line)]

    @property
    def trail(self) -> bool:
        return self._trail_on

    @trail.setter
    def trail(self, value: bool) -> None:
        self._trail_on = bool(value)
        if not self._trail_on:
            self.clear_trail()

    def clear_trail(self) -> None:
        """Forget and erase the flange's path."""
        self._check_open()
        self._trail.clear()
        self._server.send([_delete(f"{ROOT}/trail")])

    # -- ghost -------------------------------------------------------------------------------
    def set_target_ghost(self, target=None, gripper: float = 0.0) -> None:
        """Draw a translucent target: a configuration (5,), a pose, or a position.

        Parameters
        ----------
        target : array_like or Pose or None
            ``(5,)`` joint angles: a ghost arm; a :class:`~umirobot_edu.maths.kinematics.Pose`,
            a 4x4 transform or ``(7,)`` ``[tx, ty, tz, w, x, y, z]``: a ghost gripper
            with axes at that flange pose; ``(3,)``: a marker at that position;
            ``None`` hides the ghost.
        """
        self._check_open()
        ghost, pose_path = f"{ROOT}/ghost", f"{ROOT}/ghost_pose"
        if target is None:
            self._server.send([_set_property(ghost, "visible", False), _set_property(pose_path, "visible", False)])
            return
        if hasattr(target, "as_matrix"):
            target = target.as_matrix()
        arr = np.asarray(target, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"the ghost target must be finite, got {arr.tolist()}")
        if arr.shape == (self.robot.n,):
            cmds = [] if self._ghost_built else self._arm_commands(ghost, opacity=0.3, color=0x64B5F6)
            self._ghost_built = True
            cmds += self._pose_commands(ghost, arr, self._check_gripper(gripper))
            cmds += [_set_property(ghost, "visible", True), _set_property(pose_path, "visible", False)]
            self._server.send(cmds)
            return
        if arr.shape == (7,):
            from umirobot_edu.maths.quaternion import to_rotation_matrix

            T = scene.transform(to_rotation_matrix(arr[3:] / np.linalg.norm(arr[3:])), arr[:3])
        elif arr.shape == (4, 4):
            T = arr
        elif arr.shape == (3,):
            T = scene.transform(p=arr)
        else:
            raise ValueError(
                "set_target_ghost needs 5 joint angles, a Pose, a 4x4 transform, [tx,ty,tz,w,x,y,z] "
                f"or a position (3,); got shape {arr.shape}"
            )
        cmds = [_delete(pose_path)]
        if arr.shape == (3,):
            cmds.append(_set_object(f"{pose_path}/marker", g.Mesh(g.Sphere(0.008), _material(0x64B5F6, 0.5))))
        else:
            for part in self.model.gripper_parts():
                path = f"{pose_path}/{part.name}"
                cmds.append(_set_object(path, g.Mesh(part.geometry, _material(0x64B5F6, 0.3))))
                cmds.append(_set_transform(path, part.offset))
            for side, T_f in zip(("finger_l", "finger_r"), self.model.finger_transforms(gripper)):
                cmds.append(_set_object(f"{pose_path}/{side}",
                                        g.Mesh(g.Box(list(scene.FINGER_SIZE)), _material(0x64B5F6, 0.3))))
                cmds.append(_set_transform(f"{pose_path}/{side}", T_f))
            cmds.append(_set_object(f"{pose_path}/axes", g.triad(0.04)))
        cmds += [_set_transform(pose_path, T), _set_property(pose_path, "visible", True),
                 _set_property(ghost, "visible", False)]
        self._server.send(cmds)

    # -- scene objects ---------------------------------------------------------------------------
    def _name(self, kind: str, name: str | None) -> str:
        if name is None:
            self._counters[kind] = self._counters.get(kind, 0) + 1
            name = f"{kind}_{self._counters[kind]}"
        if not name.replace("_", "").isalnum():
            raise ValueError(f"object names may hold letters, digits and '_', got {name!r}")
        return name

    def _add_object(self, name: str, parts: list[tuple[str, object, np.ndarray]], T: np.ndarray) -> str:
        self._check_open()
        path = f"{ROOT}/scene/{name}"
        cmds = [_delete(path)]
        for sub, obj, offset in parts:
            cmds += [_set_object(f"{path}/{sub}", obj), _set_transform(f"{path}/{sub}", offset)]
        cmds.append(_set_transform(path, T))
        self._server.send(cmds)
        self._objects[name] = path
        return name

    @staticmethod
    def _yaw(position: np.ndarray, yaw: float) -> np.ndarray:
        c, s = math.cos(yaw), math.sin(yaw)
        return scene.transform(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]), position)

    def add_table(self, size=(0.6, 0.5), center=(0.15, 0.0), thickness: float = 0.02, name: str = "table") -> str:
        """A table whose top is level with the bottom of the robot's base (z = TABLE_TOP_Z)."""
        sx, sy = (float(v) for v in size)
        if not (sx > 0 and sy > 0 and thickness > 0):
            raise ValueError(f"table size and thickness must be positive, got size={size}, thickness={thickness}")
        cx, cy = (float(v) for v in center)
        box = g.Mesh(g.Box([sx, sy, thickness]), _material(scene.TABLE_COLOR))
        T = scene.transform(p=(cx, cy, scene.TABLE_TOP_Z - thickness / 2))
        return self._add_object(self._name("table", name), [("top", box, np.eye(4))], T)

    def add_cake_slice(self, position, yaw: float = 0.0, length: float = 0.07, width: float = 0.05,
                       height: float = 0.035, name: str | None = None) -> str:
        """A triangular sponge "cake slice" with a cream top; ``position`` is its bottom's centroid."""
        if min(length, width, height) <= 0:
            raise ValueError(f"cake slice sizes must be positive, got {length}, {width}, {height}")
        cream = min(0.005, height / 4)
        sponge_geom, cream_geom = scene.cake_slice_geometry(length, width, height, cream)
        flat = dict(flatShading=True)
        parts = [("sponge", g.Mesh(sponge_geom, _material(scene.SPONGE_COLOR, **flat)), np.eye(4)),
                 ("cream", g.Mesh(cream_geom, _material(scene.CREAM_COLOR, **flat)),
                  scene.transform(p=(0, 0, height - cream)))]
        return self._add_object(self._name("cake_slice", name), parts, self._yaw(scene.as_position(position), yaw))

    def add_cherry_tomato(self, position, radius: float = 0.0125, name: str | None = None) -> str:
        """A cherry tomato resting with its bottom at ``position``."""
        if radius <= 0:
            raise ValueError(f"the tomato's radius must be positive, got {radius}")
        parts = [("fruit", g.Mesh(g.Sphere(radius), _material(scene.TOMATO_COLOR)), scene.transform(p=(0, 0, radius))),
                 ("stem", g.Mesh(g.Cylinder(radius * 0.4, radius * 0.15), _material(scene.STEM_COLOR)),
                  scene.transform(scene._y_along((0, 0, 1), (1, 0, 0)), (0, 0, 2 * radius + radius * 0.15)))]
        return self._add_object(self._name("cherry_tomato", name), parts, scene.transform(p=scene.as_position(position)))

    def add_box(self, position=None, size=0.03, color: int | None = None, on: str | None = None,
                name: str | None = None) -> str:
        """A box with its bottom centre at ``position``; ``on="box_1"`` stacks it on that box."""
        dims = np.broadcast_to(np.asarray(size, dtype=float), (3,)).copy()
        if not np.all(dims > 0):
            raise ValueError(f"box size must be positive (one edge or (x, y, z) in metres), got {size!r}")
        if on is not None:
            if on not in self._boxes:
                raise ValueError(f"no box named {on!r} to stack on; boxes: {sorted(self._boxes)}")
            below_pos, below_dims = self._boxes[on]
            xy = below_pos[:2] if position is None else np.asarray(position, float).ravel()[:2]
            pos = np.array([xy[0], xy[1], below_pos[2] + below_dims[2]])
        elif position is None:
            raise ValueError("add_box needs a position (x, y) or (x, y, z), or on=<name of a box>")
        else:
            pos = scene.as_position(position)
        kind_count = self._counters.get("box", 0)
        if color is None:
            color = scene.BOX_COLORS[kind_count % len(scene.BOX_COLORS)]
        box = g.Mesh(g.Box(dims.tolist()), _material(int(color)))
        name = self._add_object(self._name("box", name), [("box", box, scene.transform(p=(0, 0, dims[2] / 2)))],
                                scene.transform(p=pos))
        self._boxes[name] = (pos, dims)
        return name

    def remove(self, name: str) -> None:
        """Remove one scene object by the name an ``add_...`` call returned."""
        self._check_open()
        if name not in self._objects:
            raise ValueError(f"no scene object named {name!r}; objects: {sorted(self._objects)}")
        self._server.send([_delete(self._objects.pop(name))])
        self._boxes.pop(name, None)

    @property
    def objects(self) -> list[str]:
        return sorted(self._objects)

    # -- a student's gripper ------------------------------------------------------------------------
    def attach_gripper_stl(self, path_or_bytes, transform=None, scale: float = 1.0, color: int = 0x9E9E9E,
                           hide_default_gripper: bool = True) -> str:
        """Attach a gripper from an STL file to q4's frame (frame 5, the flange).

        Parameters
        ----------
        path_or_bytes : str, Path or bytes
            The STL file (binary or ASCII) or its contents.
        transform : (4, 4) array_like, optional
            The mesh's pose in the flange frame (identity by default).
        scale : float
            Multiplies the mesh's coordinates: 0.001 for a model drawn in millimetres.
        hide_default_gripper : bool
            Hide the built-in two-finger gripper.

        Returns
        -------
        str
            The mesh's meshcat path.
        """
        self._check_open()
        if isinstance(path_or_bytes, (bytes, bytearray, memoryview)):
            data = bytes(path_or_bytes)
        else:
            p = Path(path_or_bytes)
            if not p.is_file():
                raise FileNotFoundError(f"no STL file at {str(p)!r}")
            data = p.read_bytes()
        _, lo, hi = scene.stl_bounds(data)
        if not (scale > 0 and math.isfinite(scale)):
            raise ValueError(f"scale must be a positive number, got {scale}")
        extent = float(np.max(hi - lo)) * scale
        if extent > 1.0:
            raise ValueError(
                f"the STL mesh is {extent:.1f} m across after scale={scale}; a gripper is a few cm. "
                "If it was drawn in millimetres pass scale=0.001"
            )
        T = np.eye(4) if transform is None else np.asarray(transform, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"transform must be a finite 4x4 matrix, got shape {T.shape}")
        geometry = g.StlMeshGeometry.from_stream(io.BytesIO(data))
        self._stl_count += 1
        path = f"{ROOT}/arm/f5/stl_{self._stl_count}"
        cmds = [_set_object(path, g.Mesh(geometry, _material(color))),
                _set_transform(path, T @ np.diag([scale, scale, scale, 1.0]))]
        if hide_default_gripper:
            for part in self.model.gripper_parts():
                if not part.name.startswith("j5_"):
                    cmds.append(_set_property(f"{ROOT}/arm/f5/{part.name}", "visible", False))
            cmds += [_set_property(f"{ROOT}/arm/f5/{s}", "visible", False) for s in ("finger_l", "finger_r")]
        self._server.send(cmds)
        return path

    # -- following an arm --------------------------------------------------------------------------
    def follow(self, arm, rate_hz: float = 30.0) -> None:
        """Draw ``arm.read()`` live from a background thread until :meth:`stop_following`.

        A failing read (e.g. the arm was closed) stops the thread; the error is
        kept in ``viewer.follow_error``.
        """
        self._check_open()
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ValueError(f"rate_hz must be a positive number, got {rate_hz}")
        if not callable(getattr(arm, "read", None)):
            raise TypeError(f"follow() needs an arm with read() (e.g. connect('sim')), got {type(arm).__name__}")
        self.stop_following()
        self.follow_error = None
        self._follow_stop = stop = threading.Event()
        period = 1.0 / rate_hz

        def loop() -> None:
            next_t = time.monotonic()
            while not stop.is_set():
                try:
                    state = arm.read()
                    self.show(state.q, state.gripper)
                except Exception as exc:  # noqa: BLE001 - reported through follow_error
                    self.follow_error = exc
                    return
                next_t = max(next_t + period, time.monotonic())
                stop.wait(next_t - time.monotonic())

        self._follow_thread = threading.Thread(target=loop, name="umirobot-viewer-follow", daemon=True)
        self._follow_thread.start()

    def stop_following(self) -> None:
        """Stop the thread started by :meth:`follow` (no-op when not following)."""
        self._follow_stop.set()
        t = self._follow_thread
        if t is not None and t is not threading.current_thread():
            t.join(timeout=5)
        self._follow_thread = None

    @property
    def following(self) -> bool:
        return self._follow_thread is not None and self._follow_thread.is_alive()

    # -- recording and animations -----------------------------------------------------------------
    def start_recording(self) -> None:
        """Record every configuration drawn from now on (by :meth:`show` or :meth:`follow`)."""
        self._check_open()
        self._recording = []

    def stop_recording(self) -> Recording:
        """Stop recording and return what was drawn; replay it with :meth:`play`."""
        if self._recording is None:
            raise ViewerError("not recording; call start_recording() first")
        rows, self._recording = self._recording, None
        if not rows:
            return Recording(np.zeros(0), np.zeros((0, self.robot.n)), np.zeros(0))
        t = np.array([r[0] for r in rows])
        return Recording(t - t[0], np.array([r[1] for r in rows]), np.array([r[2] for r in rows]))

    @contextlib.contextmanager
    def record(self):
        """``with viewer.record() as rec:`` ... then ``rec`` holds a :class:`Recording`."""
        rec = Recording(np.zeros(0), np.zeros((0, self.robot.n)), np.zeros(0))
        self.start_recording()
        try:
            yield rec
        finally:
            done = self.stop_recording()
            rec.times, rec.q, rec.gripper = done.times, done.q, done.gripper

    def play(self, trajectory, fps: float = 30.0, gripper=None, repetitions: int = 1) -> None:
        """Play a trajectory as a meshcat animation (in the browser; also saved in :meth:`static_html`).

        Parameters
        ----------
        trajectory : (N, 5) array_like or Recording
            Configurations, one per frame (a Recording keeps its own timing).
        fps : float
            Frames per second for an array trajectory; keyframe k is at k / fps s.
        gripper : float or (N,) array_like, optional
            Servo 6's angle per frame (default: the current one).
        """
        self._check_open()
        if not (fps > 0 and math.isfinite(fps)):
            raise ValueError(f"fps must be a positive number, got {fps}")
        if isinstance(trajectory, Recording):
            Q, frames_at = trajectory.q, trajectory.times * fps
            gripper = trajectory.gripper if gripper is None else gripper
        else:
            from umirobot_edu.maths.kinematics import check_q

            Q = check_q(trajectory, self.robot.n, allow_batch=True)
            if Q.ndim == 1:
                Q = Q[None, :]
            frames_at = np.arange(len(Q), dtype=float)
        if len(Q) == 0:
            raise ValueError("the trajectory is empty; give at least one configuration")
        G = np.broadcast_to(np.asarray(self._gripper if gripper is None else gripper, dtype=float), (len(Q),))
        if not np.all(np.isfinite(G)):
            raise ValueError("gripper angles must be finite")
        F = np.asarray(self.robot.frames(Q))  # (N, 6, 4, 4)
        nodes: dict[str, list[np.ndarray]] = {f"f{i}": [F[k, i] for k in range(len(Q))] for i in range(6)}
        fingers = [self.model.finger_transforms(gk) for gk in G]
        nodes["f5/finger_l"] = [f[0] for f in fingers]
        nodes["f5/finger_r"] = [f[1] for f in fingers]
        times = frames_at.tolist()
        clips = {}
        for sub, mats in nodes.items():
            positions = [m[:3, 3].tolist() for m in mats]
            quats = [quaternion_from_matrix(m) for m in mats]  # [w, x, y, z]
            tracks = {
                "position": AnimationTrack("position", "vector3", list(times), positions),
                "quaternion": AnimationTrack("quaternion", "quaternion", list(times),
                                             [[float(w[1]), float(w[2]), float(w[3]), float(w[0])] for w in quats]),
            }
            path = MeshcatPath(tuple(p for p in f"{ROOT}/arm/{sub}".split("/") if p))
            clips[path] = AnimationClip(tracks=tracks, fps=fps)
        anim = Animation(clips=clips, default_framerate=fps)
        self._server.send([{"type": "set_animation", "animations": anim.lower(),
                            "options": {"play": True, "repetitions": int(repetitions)}, "path": ""}])

    # -- export -------------------------------------------------------------------------------------
    def static_html(self) -> str:
        """A self-contained HTML page of the scene (three.js inlined; works offline)."""
        self._check_open()
        return self._server.scene_html()

    def save_html(self, path, overwrite: bool = False) -> Path:
        """Write :meth:`static_html` to ``path``; refuses to replace a file unless ``overwrite``."""
        p = Path(path)
        if p.exists() and not overwrite:
            raise FileExistsError(f"{str(p)!r} exists; pass overwrite=True to replace it")
        p.write_text(self.static_html(), encoding="utf-8")
        return p

    # -- in the notebook -------------------------------------------------------------------------------
    @property
    def web_url(self) -> str:
        """The live page on this machine, e.g. ``http://127.0.0.1:PORT/viewer/``."""
        return self._server.viewer_url

    @property
    def url(self) -> str | None:
        """Where the notebook's browser finds the live view (None in static mode)."""
        if self.mode == "local":
            return self._server.viewer_url
        if self.mode == "proxy":
            prefix = os.environ.get("JUPYTERHUB_SERVICE_PREFIX", "/").rstrip("/")
            return f"{prefix}/proxy/{self._server.port}/viewer/"
        return None

    def n_browsers(self) -> int:
        """How many browser tabs show the live view now."""
        self._check_open()
        return self._server.n_clients()

    def _mode_note(self) -> str:
        if self.mode == "local":
            return f"UMIRobot viewer: live (local server, also at {self.url})"
        if self.mode == "proxy":
            return f"UMIRobot viewer: live through jupyter-server-proxy ({self.url})"
        return ("UMIRobot viewer: static snapshot (this browser cannot reach the kernel's live server: "
                "a remote kernel without jupyter-server-proxy); call viewer.refresh() to redraw it")

    def _html(self) -> str:
        style = f"width: 100%; height: {self.height}px; border: none"
        if self.mode == "static":
            frame = f'<iframe srcdoc="{html.escape(self.static_html(), quote=True)}" style="{style}"></iframe>'
        else:
            frame = f'<iframe src="{html.escape(self.url, quote=True)}" style="{style}"></iframe>'
        note = ""
        if not self._told_mode or self.mode == "static":
            note = f'<div style="font: 12px sans-serif; color: #555">{html.escape(self._mode_note())}</div>'
            self._told_mode = True
        return f'<div class="umirobot-viewer">{frame}{note}</div>'

    def _repr_html_(self) -> str:
        self._check_open()
        return self._html()

    def display(self):
        """Show the view in the notebook and return the display handle."""
        self._check_open()
        from IPython.display import HTML, display as ipy_display

        handle = ipy_display(HTML(self._html()), display_id=True)
        self._handles.append(handle)
        return handle

    def _ipython_display_(self) -> None:
        self.display()

    def refresh(self) -> None:
        """Redraw static snapshots shown by :meth:`display` (live modes update by themselves)."""
        self._check_open()
        if self.mode != "static":
            return
        from IPython.display import HTML

        for handle in self._handles:
            if handle is not None:
                handle.update(HTML(self._html()))

    # -- lifecycle --------------------------------------------------------------------------------------
    @property
    def server_pid(self) -> int:
        return self._server.pid

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Stop following, then stop the meshcat server (shared by every Viewer of this kernel)."""
        if self._closed:
            return
        self.stop_following()
        self._closed = True
        self._server.stop()
        forget_shared_server(self._server)

    def __enter__(self) -> "Viewer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else f"mode={self.mode!r}, url={self.web_url!r}"
        return f"<umirobot_edu Viewer {state}>"
