"""The UMIRobot in a meshcat 3-D view, inside JupyterLab or a browser tab.

::

    from umirobot_edu.viz.viewer import Viewer
    viewer = Viewer()            # starts (or reuses) this kernel's meshcat server
    viewer                       # shows the view in the notebook
    viewer.show([0, 0.5, -0.5, 0, 0.3], gripper=0.4)

The viewer builds meshcat's own commands (:mod:`umirobot_edu.viz.drawing`)
and hands them to a command sink (:mod:`umirobot_edu.viz.sink`). The live
pose is drawn at the display's rate, not the caller's: :meth:`Viewer.show`
records the latest pose and returns in microseconds, and at most ``max_fps``
frames a second (30 by default) carry the transforms that changed, one
message each (:mod:`umirobot_edu.viz.pacing`, :mod:`umirobot_edu.viz.frames`);
an arm at rest sends nothing. A recording still keeps every sample. By
default the sink is this kernel's meshcat server process
(:mod:`umirobot_edu.viz.server`), shared by every :class:`Viewer` of the kernel,
on ports the OS picks (``Viewer(new_server=True)`` starts a private one). It
stops with :meth:`Viewer.close` (or at the end of a ``with`` block) - for every
Viewer sharing it, so code handed a viewer should not close it - when Python
exits, and on its own when the kernel is killed or restarted. ``Viewer(sink=...)``
draws into any other :class:`~umirobot_edu.viz.sink.CommandSink` instead.
Nothing here waits for a browser: drawing works with no tab open.

How the notebook shows it (``viewer.mode``: ``"local"``, ``"proxy"``,
``"static"``) is :mod:`umirobot_edu.viz.notebook`'s business; recordings and
animations are :mod:`umirobot_edu.viz.animation`'s; a student's gripper (rigid,
or in parts that servo 5 moves) is :mod:`umirobot_edu.viz.gripper`'s; picking
scene objects up and putting them down is :mod:`umirobot_edu.viz.grasping`'s.
"""
from __future__ import annotations

import contextlib
import math
import threading
import warnings
import weakref
import webbrowser
from collections import deque
from pathlib import Path

import numpy as np

from . import drawing, scene
from .animation import Recorder, Recording, animation_command
from .drawing import ROOT
from .export import save_html
from .follow import Follower
from .grasping import Grasping
from .gripper import GripperMounting
from .objects import SceneObjects
from .pacing import FramePacer

with warnings.catch_warnings():  # meshcat imports zmq.eventloop.ioloop, deprecated in pyzmq 17+
    warnings.simplefilter("ignore", DeprecationWarning)
    from meshcat.commands import Delete, SetTransform
from .notebook import NotebookView, browser_url, detect_mode, transport
from .server import MeshcatServer, forget_shared_server, shared_server
from .sink import CommandSink, ViewerError

__all__ = ["Viewer", "ViewerError", "Recording", "MeshcatServer", "detect_mode", "ROOT"]

ARM = f"{ROOT}/arm"
GHOST = f"{ROOT}/ghost"
GHOST_POSE = f"{ROOT}/ghost_pose"


class Viewer(Grasping, GripperMounting, SceneObjects):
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
    mode : {"local", "proxy", "static", "widget"}, optional
        How the notebook shows the view; detected by default
        (:func:`~umirobot_edu.viz.notebook.detect_mode`). ``"widget"`` draws
        over the notebook's widget channel (no server; the default on JupyterHub).
    height : int
        Height of the notebook view in pixels.
    sink : CommandSink, optional
        Where to send the drawing instead of a meshcat server (then there is
        no live page: ``url`` and ``n_browsers()`` raise :class:`ViewerError`).
    max_fps : float
        The most frames a second the live pose is sent at (0 < max_fps <= 1000);
        :meth:`show` at any higher rate only records the latest pose.
    clock : callable, optional
        The frame pacer's clock (seconds). Default: the monotonic clock, and a
        thread sends the frames. A clock of one's own (a simulated one, in
        tests) sends due frames in :meth:`show` and :meth:`poll_frame` instead.
    """

    def __init__(self, robot=None, open_browser: bool = False, *, new_server: bool = False,
                 show_frames: bool = False, trail: bool = False, trail_length: int = 500,
                 mode: str | None = None, height: int = 480, sink: CommandSink | None = None,
                 max_fps: float = 30.0, clock=None):
        if robot is None:
            from umirobot_edu.maths.umirobot import UMIRobot

            robot = UMIRobot()
        if int(trail_length) < 2:
            raise ValueError(f"trail_length must be at least 2 points, got {trail_length}")
        if sink is not None and not isinstance(sink, CommandSink):
            raise TypeError(f"sink must be a CommandSink (send(commands), close()), got {type(sink).__name__}")
        if sink is not None and new_server:
            raise ValueError("give either sink=... or new_server=True, not both")
        self.robot = robot
        self.model = scene.ArmModel(robot)
        self.mode = detect_mode(mode, widget_ok=sink is None and not new_server)
        self.height = int(height)
        if sink is None and self.mode == "widget":  # the ui layer's plug (viz.notebook.register_transport)
            sink = transport("widget")(height=self.height)
        if sink is not None and hasattr(sink, "notebook_view"):
            self.mode = "widget"
        if sink is None:
            self._server: MeshcatServer | None = MeshcatServer() if new_server else shared_server()
            self._sink: CommandSink = self._server
        else:
            self._server, self._sink = None, sink
        if new_server:  # a private server goes when its Viewer is garbage collected
            weakref.finalize(self, self._server.stop)
        self._closed = False
        self._lock = threading.RLock()  # the drawn state: q, gripper, trail, objects
        # one delivery at a time, in the order built: a frame, then the commands drawn after it
        self._send_lock = threading.RLock()
        self._frame_error: BaseException | None = None
        self._pacer = FramePacer(self._send_frame, max_fps, clock, on_error=self._frame_failed)
        self._views_have: dict[str, bytes] = {}  # path -> float32 matrix the views were last sent
        self._trail_dirty = False
        self._q = np.zeros(robot.n)
        self._gripper = 0.0
        self._show_frames = bool(show_frames)
        self._trail_on = bool(trail)
        self._trail: deque = deque(maxlen=int(trail_length))
        self._recorder: Recorder | None = None
        self._ghost_built = False
        self._init_gripper()
        self._init_objects()
        self._init_grasping()
        self._follower: Follower | None = None
        self._notebook = NotebookView(self.mode, self.height, lambda: self.url, self.static_html,
                                      widget=getattr(self._sink, "notebook_view", None))
        self._sink.send(drawing.stage_commands() + drawing.arm_commands(self.model, ARM)
                        + drawing.axes_commands(ARM, self._show_frames)
                        + drawing.pose_commands(self.robot.frames(self._q), self.model, ARM, self._gripper))
        if open_browser:
            webbrowser.open(self.url or self.web_url, new=2)

    # -- drawing -----------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise ViewerError("this Viewer is closed; create a new one with Viewer()")
        self._raise_frame_error()
        self._sink.check()

    def _raise_frame_error(self) -> None:
        error, self._frame_error = self._frame_error, None
        if error is not None:  # the frame thread failed: say so at the student's next call
            raise ViewerError(f"drawing the last frame failed: {error}") from error

    def _frame_failed(self, error: BaseException) -> None:
        self._frame_error = error

    def _send(self, commands: list) -> None:
        """Deliver ``commands`` now, after the pending frame (so they apply on top of the latest pose)."""
        with self._send_lock:
            self._pacer.flush()
            self._sink.send(commands)
            # what they set or delete is no longer what the views were sent by frames: send it again
            moved = [c.path.lower() for c in commands if isinstance(c, (SetTransform, Delete))]
            if moved:
                with self._lock:
                    for path in moved:
                        prefix = path.rstrip("/") + "/"
                        for known in [k for k in self._views_have if k == path or k.startswith(prefix)]:
                            del self._views_have[known]

    def _frame_transforms(self, q: np.ndarray, gripper: float) -> list[tuple[str, np.ndarray]]:
        """(path, pose) of every node a frame may move: 5 DH frames, 2 fingers, moving gripper parts, objects."""
        frames = self.robot.frames(q)  # the robot's own kinematics, once per frame sent (frame 0 never moves)
        left, right = self.model.finger_transforms(gripper)
        return ([(f"{ARM}/f{i}", frames[i]) for i in range(1, 6)]
                + [(f"{ARM}/f5/finger_l", left), (f"{ARM}/f5/finger_r", right)]
                + self._gripper_part_transforms(gripper))

    def _send_frame(self) -> bool:
        """Build the frame of what changed since the last one and deliver it (the pacer calls this)."""
        with self._send_lock:
            with self._lock:
                q, g = self._q, self._gripper
                trail = list(self._trail) if self._trail_dirty and len(self._trail) >= 2 else None
                self._trail_dirty = False
            entries = self._frame_transforms(q, g)  # the kinematics, outside the lock: show() never waits for it
            with self._lock:
                entries += self._object_transforms()
                changed = []
                for path, T in entries:
                    key = np.asarray(T, dtype="<f4").tobytes()
                    if self._views_have.get(path) != key:
                        self._views_have[path] = key
                        changed.append((path, T))
            commands = [] if trail is None else [drawing.trail_command(trail)]
            if not changed and not commands:
                return False
            try:
                self._sink.send_frame(changed, commands)
            except BaseException:
                with self._lock:
                    self._views_have.clear()  # unknown what arrived: send every node next time
                raise
            return True

    def poll_frame(self) -> bool:
        """Send the pending frame if it is due by the pacer's clock (with a clock of one's own); whether it went out."""
        return self._pacer.poll()

    def flush(self) -> None:
        """Send the pending frame now, due or not (``static_html`` and every other drawing call do this first)."""
        self._check_open()
        with self._send_lock:
            self._pacer.flush()
        self._raise_frame_error()  # the thread may have failed on this very frame while we checked

    @property
    def max_fps(self) -> float:
        """The most frames a second the live pose is sent at."""
        return self._pacer.max_fps

    @property
    def frames_sent(self) -> int:
        """Frames delivered to the sink so far (each one message)."""
        return self._pacer.frames_sent

    def _check_q(self, q) -> np.ndarray:
        if isinstance(q, np.ndarray) and q.shape == (self.robot.n,) and q.dtype.kind == "f" and np.all(np.isfinite(q)):
            return q.astype(float)  # the hot path (follow, benchmarks)
        from umirobot_edu.maths.dh import check_q

        return check_q(q, self.robot.n, allow_batch=False)

    @staticmethod
    def _check_gripper(gripper) -> float:
        try:
            value = float(gripper)
        except (TypeError, ValueError):
            raise ValueError(f"gripper must be servo 5's angle in radians (a number), got {gripper!r}") from None
        if not math.isfinite(value):
            raise ValueError(f"gripper must be a finite angle in radians, got {value}")
        return value

    def show(self, q, gripper: float | None = None) -> None:
        """Draw the arm at configuration ``q`` (radians, (5,)): record it; the next frame draws it.

        Returns in microseconds: a frame goes out at most ``max_fps`` times a
        second with whatever changed (all links in one message), and the last
        pose always reaches the view. A pose equal to the one drawn sends nothing.
        ``gripper`` is servo 5's angle in radians (-pi/2 closed .. +pi/2 open);
        ``None`` keeps the last one. Angles outside the joint limits are drawn
        as given. Closing the gripper around a scene object picks it up and
        opening puts it down (:mod:`umirobot_edu.viz.grasping`), judged on every
        sample, not only on those a frame shows. A recording keeps every sample.
        """
        self._check_open()
        arr = self._check_q(q)
        g_val = self._gripper if gripper is None else self._check_gripper(gripper)
        with self._lock:
            if self._recorder is not None:
                self._recorder.add(arr, g_val)
            moved = g_val != self._gripper or not np.array_equal(arr, self._q)
            if moved:
                self._q, self._gripper = arr.copy(), g_val
                if self._trail_on or self._grasp_needs_flange(g_val):  # only then the kinematics per sample
                    flange = self.robot.fkine(arr).as_matrix()  # the flange alone: the generated code
                    self._grasp_sample(lambda: flange, g_val)
                    if self._trail_on:
                        self._trail_add(flange[:3, 3])
                else:
                    self._was_closed = g_val < self.grasp_below_rad
        if moved:
            self._pacer.mark()

    @property
    def q(self) -> np.ndarray:
        """The configuration drawn last (read under the viewer's lock: never half of a show)."""
        with self._lock:
            return self._q.copy()

    @property
    def gripper(self) -> float:
        with self._lock:
            return self._gripper

    @property
    def show_frames(self) -> bool:
        return self._show_frames

    @show_frames.setter
    def show_frames(self, value: bool) -> None:
        self._check_open()
        self._show_frames = bool(value)
        self._send(drawing.axes_visibility(ARM, self._show_frames))

    # -- trail ------------------------------------------------------------------------------
    def _trail_add(self, point: np.ndarray) -> None:
        # every sample adds its point; the next frame sends the line (one command, however many points came)
        if self._trail and np.linalg.norm(self._trail[-1] - point) < drawing.TRAIL_MIN_STEP_M:
            return
        self._trail.append(np.array(point, dtype=float))
        self._trail_dirty = True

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
        with self._lock:
            self._trail.clear()
            self._trail_dirty = False
        self._send([drawing.delete(f"{ROOT}/trail")])

    # -- ghost -------------------------------------------------------------------------------
    def set_target_ghost(self, target=None, gripper: float = 0.0) -> None:
        """Draw a translucent target: a configuration (5,), a pose, or a position.

        Parameters
        ----------
        target : array_like or Pose or None
            ``(5,)`` joint angles: a ghost arm; a :class:`~umirobot_edu.maths.dh.Pose`,
            a 4x4 transform or ``(7,)`` ``[tx, ty, tz, w, x, y, z]``: a ghost gripper
            with axes at that flange pose; ``(3,)``: a marker at that position;
            ``None`` hides the ghost.
        """
        self._check_open()
        if target is None:
            self._send([drawing.set_property(GHOST, "visible", False),
                             drawing.set_property(GHOST_POSE, "visible", False)])
            return
        if hasattr(target, "as_matrix"):
            target = target.as_matrix()
        arr = np.asarray(target, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"the ghost target must be finite, got {arr.tolist()}")
        if arr.shape == (self.robot.n,):
            g_val = self._check_gripper(gripper)
            cmds = [] if self._ghost_built else drawing.arm_commands(self.model, GHOST, 0.3, drawing.GHOST_COLOR)
            self._ghost_built = True
            cmds += drawing.pose_commands(self.robot.frames(arr), self.model, GHOST, g_val)
            cmds += [drawing.set_property(GHOST, "visible", True), drawing.set_property(GHOST_POSE, "visible", False)]
            self._send(cmds)
            return
        T = scene.target_transform(arr)  # a pose or a position, else a clear error
        cmds = drawing.ghost_pose_commands(self.model, GHOST_POSE, T, gripper, marker=arr.shape == (3,))
        self._send(cmds + [drawing.set_property(GHOST, "visible", False)])

    # -- a student's gripper: attach_gripper_stl, attach_gripper (umirobot_edu.viz.gripper) -----------
    # -- grasping scene objects: held, grasp_events (umirobot_edu.viz.grasping) -------------------------

    # -- following an arm --------------------------------------------------------------------------
    def follow(self, arm, rate_hz: float = 30.0) -> None:
        """Draw ``arm.read()`` live from a background thread until :meth:`stop_following`.

        A reading equal to the pose drawn last is not sent again (unless
        recording), so an arm at rest costs the views no frames.
        A failing read (e.g. the arm was closed) stops the thread; the error is
        kept in ``viewer.follow_error``.
        """
        self._check_open()
        Follower.check(arm, rate_hz)
        self.stop_following()
        self._follower = Follower(arm, self._draw_followed, rate_hz)

    def _draw_followed(self, state) -> None:
        # an arm at rest sends nothing: every message makes each open view render a frame again
        with self._lock:
            still = (self._recorder is None and state.gripper == self._gripper
                     and np.array_equal(state.q, self._q))
        if not still:
            self.show(state.q, state.gripper)

    def stop_following(self) -> None:
        """Stop the thread started by :meth:`follow` (no-op when not following)."""
        if self._follower is not None:
            self._follower.stop()

    @property
    def following(self) -> bool:
        return self._follower is not None and self._follower.alive

    @property
    def follow_error(self) -> BaseException | None:
        """What ended the last :meth:`follow` (None while it runs or when stopped by hand)."""
        return None if self._follower is None else self._follower.error

    # -- recording and animations -----------------------------------------------------------------
    def start_recording(self) -> None:
        """Record every configuration drawn from now on (by :meth:`show` or :meth:`follow`)."""
        self._check_open()
        self._recorder = Recorder(self.robot.n)

    def stop_recording(self) -> Recording:
        """Stop recording and return what was drawn; replay it with :meth:`play`."""
        recorder, self._recorder = self._recorder, None
        if recorder is None:
            raise ViewerError("not recording; call start_recording() first")
        return recorder.finish()

    @contextlib.contextmanager
    def record(self):
        """``with viewer.record() as rec:`` ... then ``rec`` holds a :class:`Recording`."""
        rec = Recording.empty(self.robot.n)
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
            Servo 5's angle per frame (default: a Recording's own, else the current one).
        """
        self._check_open()
        if gripper is None and not isinstance(trajectory, Recording):
            gripper = self._gripper
        self._send([animation_command(self.robot, self.model, trajectory, gripper, fps=fps,
                                           repetitions=repetitions, prefix=ARM,
                                           gripper_parts=self.gripper_part_poses)])

    # -- export -------------------------------------------------------------------------------------
    def static_html(self) -> str:
        """A self-contained HTML page of the scene (three.js inlined; works offline), the latest pose included."""
        self.flush()
        return self._sink.scene_html()

    def save_html(self, path, overwrite: bool = False) -> Path:
        """Write :meth:`static_html` to ``path`` atomically; refuses to replace a file unless ``overwrite``."""
        return save_html(self.static_html(), path, overwrite=overwrite)

    # -- in the notebook -------------------------------------------------------------------------------
    def _live_server(self) -> MeshcatServer:
        if self._server is None:
            raise ViewerError(f"this Viewer draws into a {type(self._sink).__name__}, not a meshcat server: "
                              "it has no live page (use static_html() if the sink keeps the scene)")
        return self._server

    @property
    def web_url(self) -> str:
        """The live page on this machine, e.g. ``http://127.0.0.1:PORT/viewer/``."""
        return self._live_server().viewer_url

    @property
    def url(self) -> str | None:
        """Where the notebook's browser finds the live view (None in static mode)."""
        if self.mode in ("static", "widget"):
            return None
        server = self._live_server()
        return browser_url(self.mode, server.viewer_url, server.port)

    def n_browsers(self) -> int:
        """How many browser tabs show the live view now."""
        self._check_open()
        return self._live_server().n_clients()

    def _repr_html_(self) -> str:
        self._check_open()
        return self._notebook.html()

    def display(self) -> None:
        """Show the view in the current notebook cell.

        Returns nothing, so that a cell ending in ``viewer.display()`` shows the
        view and no ``<DisplayHandle ...>`` line under it; the handle is kept
        here, and :meth:`refresh` redraws every static snapshot shown so far.
        """
        self._check_open()
        self._notebook.display()

    def _ipython_display_(self) -> None:
        self.display()

    def refresh(self) -> None:
        """Redraw static snapshots shown by :meth:`display` (live modes update by themselves)."""
        self._check_open()
        self._notebook.refresh()

    # -- lifecycle --------------------------------------------------------------------------------------
    @property
    def sink(self) -> CommandSink:
        """Where this viewer's commands go (the meshcat server unless ``sink=`` was given)."""
        return self._sink

    @property
    def server_pid(self) -> int:
        return self._live_server().pid

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Stop following, then close the sink: the meshcat server is shared by every Viewer of this kernel."""
        if self._closed:
            return
        self.stop_following()
        self._closed = True
        self._pacer.stop()
        self._sink.close()
        if self._server is not None:
            forget_shared_server(self._server)

    def __enter__(self) -> "Viewer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        if self._closed:
            state = "closed"
        elif self._server is None:
            state = f"sink={type(self._sink).__name__}"
        else:
            state = f"mode={self.mode!r}, url={self.web_url!r}"
        return f"<umirobot_edu Viewer {state}>"
