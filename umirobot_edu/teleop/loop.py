"""Teleoperation: the loop that reads a master device and drives a follower arm.

:class:`Teleoperation` runs ``master arm read -> master -> limits -> follower
set_targets`` in a background thread (or step by step), for any pairing of
arms: two simulated arms; a real board read as master only with a simulated
follower; a real master with a real (or remote) follower; or one board that is
both (its own knobs drive its own servos)::

    teleop = Teleoperation(connect("/dev/ttyACM0"), connect("sim"),
                           master=JointSpaceMaster(load_calibration()))
    teleop.start()
    teleop            # shows rate, latency, last error (umirobot_edu.ui.teleoperation_status: live)
    teleop.stop()

The masters (:mod:`umirobot_edu.teleop.masters`) compute the target. The
master arm is only ever *read*; only the follower receives targets, and never
one outside its joint limits (:mod:`umirobot_edu.teleop.limits`). The loop is
written against the :class:`~umirobot_edu.arms.base.Arm` capabilities only:
``arm.stepping`` (simulated time), ``arm.round_trip_s()`` (a remote follower).

An emergency stop (:class:`~umirobot_edu.teleop.estop.EmergencyStop`, shared
with the control panel if you like: ``estop=panel.estop``) holds the follower:
while it is engaged the loop sends the follower's reported pose once and then
nothing; after the release the master starts again from the reported pose and
the target comes back to the master's at most :data:`RESUME_RATE_RAD_S` per joint.
"""
from __future__ import annotations

import collections
import math
import threading
import time
import weakref

import numpy as np

from umirobot_edu.arms.base import Arm
from .estop import EmergencyStop
from .limits import commandable_gripper, commandable_joints
from .masters import MAX_STEP_S, Master

__all__ = ["Teleoperation", "TeleoperationError", "RESUME_RATE_RAD_S"]

#: After an emergency stop is released the target moves from the held pose to the master's
#: at most this fast (rad/s, each joint and the gripper), so a knob turned during the stop
#: does not make the arm lunge; about a third of the firmware's own slew (docs/robot-facts.md).
RESUME_RATE_RAD_S = 0.5

_RATE_WINDOW_S = 2.0
#: how long stop() waits for the loop's thread by default (a step that blocks longer is reported, not forgotten)
STOP_TIMEOUT_S = 5.0
#: the follower arms a running loop drives: at most one loop per arm (two would fight over its targets)
_DRIVEN: "weakref.WeakKeyDictionary[Arm, Teleoperation]" = weakref.WeakKeyDictionary()
_DRIVEN_LOCK = threading.Lock()


class TeleoperationError(RuntimeError):
    """The loop stopped, or a master produced an unusable target."""


class Teleoperation:
    """Read the master arm, compute a target, send it to the follower, at ``rate_hz``.

    Parameters
    ----------
    master_arm : Arm
        Whose potentiometers and buttons are read (never commanded, unless it is
        also the follower).
    follower_arm : Arm
        Receives the targets, always within its limits.
    master : Master
        A :class:`~umirobot_edu.teleop.masters.JointSpaceMaster` or
        :class:`~umirobot_edu.teleop.masters.TaskSpaceMaster`.
    rate_hz : float
        Loop rate; 50 Hz by default (our firmware takes ~84 commands a second, the original ~75).
    robot : SerialManipulator, optional
        The follower's model, for its joint limits (default ``UMIRobot()``).
    recorder : Recorder, optional
        Gets every step (see :mod:`umirobot_edu.teleop.recording`); ``record=True``
        makes one, available as :attr:`recorder`.
    probe_interval_s : float
        How often the background loop asks the follower for its network round
        trip (``follower_arm.round_trip_s()``).
    estop : EmergencyStop, optional
        The emergency stop to obey, e.g. the control panel's (``panel.estop``)
        or ``EmergencyStop(digital_input=3)`` for a stop button on the master
        device (watched on every reading); default a new one without a
        button, :attr:`estop`. While it is engaged the follower holds its reported pose.

    Arms on simulated time (``arm.stepping`` not ``None``, e.g.
    ``SimulatedArm(realtime=False)``) are advanced by the loop,
    ``dt / stepping.loop_period_s`` firmware loops per step (the fraction
    carries over), so a whole session can also be run deterministically with
    :meth:`run_steps`.

    Attributes
    ----------
    rate : float
        Achieved loop rate (Hz) over the last ~2 s.
    latency : float or None
        Network round trip (s) to a remote (``rfc2217://``) follower, as the
        follower last reported it (``round_trip_s()``, a median) while the
        background loop ran; ``None`` for a local follower or before a measurement.
    last_error : str or None
        Why the loop stopped, if it failed; :meth:`stop` re-raises it.
    """

    def __init__(self, master_arm: Arm, follower_arm: Arm, master: Master, rate_hz: float = 50.0,
                 robot=None, recorder=None, record: bool = False, probe_interval_s: float = 1.0,
                 estop: EmergencyStop | None = None) -> None:
        if not isinstance(master, Master):
            raise TypeError(f"master must be a JointSpaceMaster or TaskSpaceMaster, got {type(master).__name__}")
        if not (math.isfinite(rate_hz) and 0 < rate_hz <= 1000):
            raise ValueError(f"rate_hz must be in (0, 1000] Hz, got {rate_hz}")
        if estop is not None and not isinstance(estop, EmergencyStop):
            raise TypeError(f"estop must be an EmergencyStop (umirobot_edu.teleop.estop), got {type(estop).__name__}")
        if robot is None:
            robot = getattr(master, "robot", None)
        if robot is None:
            from umirobot_edu.maths.umirobot import UMIRobot

            robot = UMIRobot()
        self.master_arm, self.follower_arm, self.master = master_arm, follower_arm, master
        self.robot = robot
        self.rate_hz = float(rate_hz)
        self.probe_interval_s = float(probe_interval_s)
        if recorder is None and record:
            from .recording import Recorder

            recorder = Recorder()
        self.recorder = recorder
        self.steps = 0
        self._lock = threading.Lock()
        self._times: collections.deque[float] = collections.deque()
        self._latency: float | None = None
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None
        self._probe_thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._started = False
        self._loop_debt: dict[int, float] = {}
        self._last_error_text: str | None = None
        self.last_target: tuple[np.ndarray, float] | None = None
        self.estop = EmergencyStop() if estop is None else estop
        self._send_lock = threading.RLock()  # a hold from another thread never lands between check and send
        self._holding = False  # the hold command has been sent for the current engagement
        self._resume_from: tuple[np.ndarray, float] | None = None  # ramping back after a release
        # a weak reference: a latch shared with the panel must not keep a discarded loop alive
        self.estop.add_listener(on_engage=_weak_listener(self._on_engage))

    # -- one step -------------------------------------------------------------------
    def _advance_stepped(self, dt: float) -> None:
        """Run the firmware loops of simulated time that ``dt`` covers, on each arm that has them."""
        arms = [self.master_arm] if self.master_arm is self.follower_arm else [self.master_arm, self.follower_arm]
        for arm in arms:
            stepping = arm.stepping
            if stepping is not None:
                debt = self._loop_debt.get(id(arm), 0.0) + dt / stepping.loop_period_s
                n = int(debt + 1e-9)  # 5 x 1.8 loops is 9 loops, not 8.999999
                self._loop_debt[id(arm)] = debt - n
                if n:
                    stepping.step(n)

    def safe_target(self, q, gripper: float) -> tuple[np.ndarray, float]:
        """Clip a target into the follower's limits; refuse non-finite values.

        The joints go into the model's ``[q_min, q_max]`` (and +/- pi/2) so
        that the whole degrees the arm sends stay inside as well
        (:func:`~umirobot_edu.teleop.limits.commandable_joints`); the gripper
        into +/- pi/2.

        Raises
        ------
        TeleoperationError
            If a target is NaN/infinite or not five joints.
        """
        q = np.asarray(q, dtype=float)
        if q.shape != (self.robot.n,) or not all(map(math.isfinite, q.tolist())) \
                or not math.isfinite(float(gripper)):
            raise TeleoperationError(
                f"the master produced an unusable target q={np.asarray(q).tolist()}, gripper={gripper}; "
                "nothing was sent (the follower holds its last target)"
            )
        return commandable_joints(q, self.robot.q_min, self.robot.q_max), commandable_gripper(gripper)

    def step(self, dt: float | None = None) -> tuple[np.ndarray, float]:
        """One iteration; ``dt`` (s) since the previous one (default ``1 / rate_hz``). Returns the target sent.

        While :attr:`estop` is engaged, returns the held pose (sent once).
        """
        thread = self._thread
        if thread is not None and thread.is_alive() and thread is not threading.current_thread():
            raise TeleoperationError("the background loop is running; call stop() before stepping by hand")
        dt = 1.0 / self.rate_hz if dt is None else min(max(0.0, float(dt)), MAX_STEP_S)
        self._advance_stepped(dt)
        if not self._started:
            start = self.follower_arm.read()
            self.master.reset(start.q, start.gripper)
            self._started = True
        reading = self.master_arm.read()
        self.estop.watch(reading)  # outside the send lock: the latch's listeners take that lock
        with self._send_lock:
            if self.estop.engaged:
                q, g = self._send_hold()
            else:
                if self._holding:  # released: start again from where the follower is
                    self._holding = False
                    start = self.follower_arm.read()
                    self.master.reset(start.q, start.gripper)
                    self._resume_from = (np.array(start.q, dtype=float), float(start.gripper))
                q, g = self.safe_target(*self.master.update(reading, dt))
                if self._resume_from is not None:
                    q, g = self._ramp(q, g, dt)
                self.follower_arm.set_targets(q, g)
        follower = reading if self.follower_arm is self.master_arm else self.follower_arm.read()
        now = time.monotonic()
        with self._lock:
            self.steps += 1
            self.last_target = (q, g)
            self._times.append(now)
            while self._times and now - self._times[0] > _RATE_WINDOW_S:
                self._times.popleft()
        if self.recorder is not None:
            # a stepped simulation has its own clock; live arms are stamped by this loop
            when = follower.time if self.follower_arm.stepping is not None else now
            self.recorder.add(follower, q, g, reading.potentiometers, time=when)
        return q, g

    # -- emergency stop -------------------------------------------------------------------
    def _send_hold(self) -> tuple[np.ndarray, float]:
        """Send the follower its reported pose, once per engagement (``_send_lock`` held); the target held."""
        if not self._holding:
            s = self.follower_arm.read()
            # the reported (slewed) angles: the firmware stops slewing toward the old target
            self.follower_arm.set_targets(s.q, s.gripper)
            self._holding = True
            self._resume_from = None
            with self._lock:
                self.last_target = (np.array(s.q, dtype=float), float(s.gripper))
        return self.last_target

    def _on_engage(self, reason: str) -> None:
        """The latch engaged (in any thread): hold the follower now, not at the next step."""
        if self.follower_arm.closed:
            return
        with self._send_lock:
            self._send_hold()

    def _ramp(self, q: np.ndarray, gripper: float, dt: float) -> tuple[np.ndarray, float]:
        """Move from the previous target toward ``(q, gripper)`` at most ``RESUME_RATE_RAD_S``; ends once caught up."""
        prev_q, prev_g = self._resume_from
        d = RESUME_RATE_RAD_S * dt
        out = np.clip(q, prev_q - d, prev_q + d)
        g = min(max(gripper, prev_g - d), prev_g + d)
        caught_up = g == gripper and np.array_equal(out, q)
        self._resume_from = None if caught_up else (out, g)
        return (q, gripper) if caught_up else (out, g)

    def run_steps(self, n: int, dt: float | None = None) -> None:
        """Run ``n`` steps now, in this thread (deterministic with stepped simulations)."""
        for _ in range(int(n)):
            self.step(dt)

    # -- the background loop ------------------------------------------------------------
    def start(self) -> "Teleoperation":
        """Run the loop in a background thread until :meth:`stop` (or an error)."""
        if self.running:
            raise TeleoperationError("the teleoperation loop is already running; call stop() first")
        with _DRIVEN_LOCK:
            other = _DRIVEN.get(self.follower_arm)
            if other is not None and other is not self and other._thread is not None:
                raise TeleoperationError(
                    f"{self.follower_arm.description} is already driven by another teleoperation loop "
                    f"({other.status()}); stop() that one first: two loops would fight over one arm's targets")
            _DRIVEN[self.follower_arm] = self
        self._error = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, args=(self._stop,), daemon=True, name="Teleoperation loop")
        self._thread.start()
        # a thread of its own: asking a remote arm for its round trip may take a round trip
        self._probe_thread = threading.Thread(target=self._probe_loop, args=(self._stop,), daemon=True,
                                              name="Teleoperation latency probe")
        self._probe_thread.start()
        return self

    def _loop(self, stop: threading.Event) -> None:
        period = 1.0 / self.rate_hz
        last = time.monotonic()
        next_time = last
        try:
            while not stop.is_set():
                now = time.monotonic()
                self.step(now - last if self.steps else period)
                last = now
                next_time += period
                delay = next_time - time.monotonic()
                if delay < -5 * period:  # far behind (a busy machine): resynchronise, do not burst
                    next_time = time.monotonic()
                elif delay > 0:
                    stop.wait(delay)
        except BaseException as exc:  # kept for the caller: stop() re-raises it, last_error shows it
            self._error = exc
            stop.set()

    def _probe_loop(self, stop: threading.Event) -> None:
        while not stop.wait(self.probe_interval_s):
            try:
                rtt = self.follower_arm.round_trip_s()
            except Exception:  # a failing probe must not stop the control loop; it just stops probing
                return
            if rtt is not None:
                with self._lock:
                    self._latency = float(rtt)

    def stop(self, raise_error: bool = True, timeout_s: float = STOP_TIMEOUT_S) -> None:
        """Stop the loop (the follower keeps its last target); re-raise the error that stopped it, if any.

        Raises
        ------
        TeleoperationError
            If the loop's thread is still running after ``timeout_s`` (a step
            blocked, e.g. on a stalled link): the loop keeps its claim on the
            follower, so no second loop can start on it; call ``stop()`` again.
            Also the error that stopped the loop, when ``raise_error``.
        """
        self._stop.set()
        for thread in (self._thread, self._probe_thread):
            if thread is not None and thread is not threading.current_thread():
                thread.join(timeout=timeout_s)
        loop = self._thread
        if loop is not None and loop is not threading.current_thread() and loop.is_alive():
            # forgetting it would let a second loop start on the same arm while this one may still send
            raise TeleoperationError(f"the teleoperation loop did not stop within {timeout_s:g} s (a step is "
                                     "blocked); it still holds the follower: call stop() again")
        self._thread = self._probe_thread = None
        with _DRIVEN_LOCK:
            if _DRIVEN.get(self.follower_arm) is self:
                del _DRIVEN[self.follower_arm]
        error, self._error = self._error, None
        if error is not None:
            self._last_error_text = _describe(error)
            if raise_error:
                raise TeleoperationError(f"the teleoperation loop stopped: {_describe(error)}") from error

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def rate(self) -> float:
        with self._lock:
            times = list(self._times)
        if len(times) < 2 or times[-1] <= times[0]:
            return 0.0
        if time.monotonic() - times[-1] > _RATE_WINDOW_S:
            return 0.0
        return (len(times) - 1) / (times[-1] - times[0])

    @property
    def latency(self) -> float | None:
        with self._lock:
            return self._latency

    @property
    def last_error(self) -> str | None:
        error = self._error
        if error is not None:
            return _describe(error)
        return self._last_error_text

    def status(self) -> str:
        """One line: running or not, rate, latency, last error."""
        state = "running" if self.running else "stopped"
        if self.estop.engaged:
            state += f" (EMERGENCY STOP, follower held: {self.estop.reason})"
        latency = self.latency
        lat = "no round trip (local follower)" if latency is None else f"round trip {1000 * latency:.1f} ms"
        err = self.last_error
        return f"teleoperation {state}: {self.rate:.1f} Hz (target {self.rate_hz:g} Hz), {lat}, " + (
            f"last error: {err}" if err else "no error")

    def __repr__(self) -> str:
        return self.status()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop(raise_error=exc[0] is None)


def _weak_listener(method):
    """A listener that calls ``method`` while its object lives, and does nothing after."""
    ref = weakref.WeakMethod(method)

    def listener(*args):
        bound = ref()
        if bound is not None:
            bound(*args)

    return listener


def _describe(error: BaseException) -> str:
    return f"{type(error).__name__}: {error}"
