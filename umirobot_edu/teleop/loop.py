"""Teleoperation: potentiometer masters and the loop that drives a follower arm.

A *master* turns one reading of the master device (six potentiometers, five
buttons) into a target ``(q, gripper)`` for the follower:

* :class:`JointSpaceMaster`: knob ``i`` drives joint ``i``, knob 5 the gripper,
  through the :class:`~umirobot_edu.teleop.calibration.Calibration` map.
* :class:`TaskSpaceMaster`: knobs 0..2 move the flange's target translation
  around a home pose, knobs 3..5 rotate its target orientation, a button
  closes the gripper; the :class:`~umirobot_edu.control.qp.QPController` turns the
  pose into joint targets at its control period ``T`` (0.008 s).

Both filter every knob the same way (:class:`InputFilter`): a first-order
low-pass, then a deadband. :class:`Teleoperation` runs ``master arm read ->
master -> limits -> follower set_targets`` in a background thread, for any
pairing of arms: two simulated arms; a real board read as master only with a
simulated follower; a real master with a real (or remote) follower; or one
board that is both (its own knobs drive its own servos)::

    teleop = Teleoperation(connect("/dev/ttyACM0"), connect("sim"),
                           master=JointSpaceMaster(load_calibration()))
    teleop.start()
    teleop            # shows rate, latency, last error (teleop.status_widget(): live)
    teleop.stop()

The master arm is only ever *read*; only the follower receives targets, and
never one outside its joint limits.
"""
from __future__ import annotations

import collections
import math
import threading
import time
from abc import ABC, abstractmethod

import numpy as np

from umirobot_edu.maths import quaternion as quat
from umirobot_edu.arms.base import GRIPPER_CLOSED_RAD, GRIPPER_OPEN_RAD, N_DIGITAL_INPUTS, N_JOINTS, Arm, ArmState
from .calibration import Calibration

__all__ = ["InputFilter", "Master", "JointSpaceMaster", "TaskSpaceMaster", "Teleoperation", "TeleoperationError"]

GRIPPER_LIMIT_RAD = math.pi / 2
DEFAULT_CUTOFF_HZ = 3.0
DEFAULT_DEADBAND = 0.01
#: The longest step a master integrates at once (a stalled loop must not lurch).
MAX_STEP_S = 0.25
_RATE_WINDOW_S = 2.0


class TeleoperationError(RuntimeError):
    """The loop stopped, or a master produced an unusable target."""


class InputFilter:
    """Low-pass, then deadband, for ``n`` channels (applied to knob positions in [0, 1]).

    .. math::

        y_k = y_{k-1} + a\\,(x_k - y_{k-1}),\\quad a = 1 - e^{-2\\pi f_c\\,\\Delta t}
        \\qquad\\text{(first-order low-pass, cut-off } f_c\\text{)}

        z_k = \\operatorname{clip}(z_{k-1},\\; y_k - d,\\; y_k + d)
        \\qquad\\text{(deadband of half-width } d\\text{)}

    The deadband is a "backlash": the output stays still while the filtered
    input jitters within ``+/- d`` of it, and follows continuously (no jumps)
    once the input moves further. ``a`` uses the actual ``dt`` so the filter
    behaves the same at any loop rate. The first sample initialises both.
    """

    def __init__(self, n: int, cutoff_hz: float | None = DEFAULT_CUTOFF_HZ, deadband: float = DEFAULT_DEADBAND):
        if cutoff_hz is not None and not (math.isfinite(cutoff_hz) and cutoff_hz > 0):
            raise ValueError(f"cutoff_hz must be a positive frequency (Hz) or None (no low-pass), got {cutoff_hz}")
        if not (math.isfinite(deadband) and 0 <= deadband < 0.5):
            raise ValueError(f"deadband must be in [0, 0.5) (a fraction of the knob's travel), got {deadband}")
        self.n, self.cutoff_hz, self.deadband = int(n), cutoff_hz, float(deadband)
        self.reset()

    def reset(self) -> None:
        self._low: np.ndarray | None = None
        self._out: np.ndarray | None = None

    def __call__(self, x, dt: float) -> np.ndarray:
        x = np.asarray(x, dtype=float).reshape(self.n)
        if self._low is None:
            self._low, self._out = x.copy(), x.copy()
            return self._out.copy()
        if self.cutoff_hz is None:
            self._low = x.copy()
        else:
            a = 1.0 - math.exp(-2.0 * math.pi * self.cutoff_hz * max(0.0, float(dt)))
            self._low = self._low + a * (x - self._low)
        self._out = np.clip(self._out, self._low - self.deadband, self._low + self.deadband)
        return self._out.copy()


class Master(ABC):
    """Maps master-device readings to follower targets; see the subclasses."""

    def __init__(self, calibration: Calibration, cutoff_hz: float | None = DEFAULT_CUTOFF_HZ,
                 deadband: float = DEFAULT_DEADBAND) -> None:
        if not isinstance(calibration, Calibration):
            raise TypeError(
                f"a master needs a Calibration (from CalibrationSweep.result() or load_calibration()), "
                f"got {type(calibration).__name__}"
            )
        self.calibration = calibration
        self.filter = InputFilter(len(calibration.channels), cutoff_hz, deadband)

    def reset(self, q=None, gripper: float | None = None) -> None:
        """Start afresh from the follower's current target (called by :class:`Teleoperation`)."""
        self.filter.reset()

    def knobs(self, state: ArmState, dt: float) -> np.ndarray:
        """The filtered knob positions, (6,) in [0, 1]."""
        return self.filter(self.calibration.fractions(state.potentiometers), dt)

    @abstractmethod
    def update(self, state: ArmState, dt: float) -> tuple[np.ndarray, float]:
        """``(q (5,), gripper)`` in radians from one master reading, ``dt`` s after the previous one."""


class JointSpaceMaster(Master):
    """Knob ``i`` -> joint ``i`` (0..4), knob 5 -> gripper.

    ``q_i = q_min,i + z_i (q_max,i - q_min,i)`` with ``z`` the filtered knob
    position (:class:`InputFilter`) and the ranges of the calibration.

    Parameters
    ----------
    calibration : Calibration
    cutoff_hz : float or None
        Low-pass cut-off (Hz); ``None`` for none.
    deadband : float
        Deadband half-width as a fraction of each knob's travel (0.01 = 1 %,
        1.8 degrees on a +/- 90 degree joint).
    """

    def update(self, state: ArmState, dt: float) -> tuple[np.ndarray, float]:
        z = self.knobs(state, dt)
        lo = np.array([c.q_min for c in self.calibration.channels])
        hi = np.array([c.q_max for c in self.calibration.channels])
        angles = lo + z * (hi - lo)
        return angles[:N_JOINTS], float(angles[N_JOINTS])


class TaskSpaceMaster(Master):
    """Knobs move a target pose around a home pose; the QP controller follows it.

    With ``s = 2 z - 1`` in [-1, 1] (``z`` the filtered knob positions)::

        t_d = t_home + [s0, s1, s2] * translation_range             (base frame, m)
        r_d = rz(s5 * rotation_range) ry(s4 * ...) rx(s3 * ...) r_home

    so centred knobs ask for the home pose. Each :meth:`update` runs the
    controller once per whole control period ``T`` elapsed (the remainder
    carries over; at most ``MAX_STEP_S`` of backlog), integrating
    ``q_d <- clip(q_d + u T, q_min, q_max)``: the QP runs at its control
    period whatever the loop's rate. The gripper is driven separately:
    by a button (closed while pressed) or fixed.

    Parameters
    ----------
    calibration : Calibration
        Only each channel's voltage span and inversion are used here.
    robot : SerialManipulator, optional
        Kinematic model (default ``UMIRobot()``).
    home_q : array_like (5,), optional
        Configuration of the home pose (default all zeros: every joint mid-range).
    translation_range : float or (3,)
        Largest offset along x, y, z (m); default 0.04.
    rotation_range : float or (3,)
        Largest rotation about x, y, z (rad); default 0.5.
    controller : QPController, optional
        Default ``QPController(robot)`` (alpha 0.999, lambda 0.01, eta 4, T 0.008 s).
    gripper_button : int or None
        Digital input (0..4) that closes the gripper while pressed; ``None``: fixed open.
    gripper_open, gripper_closed : float
        Gripper angles (rad); default ``arm.GRIPPER_OPEN_RAD`` / ``GRIPPER_CLOSED_RAD``
        (a larger angle opens wider, as the viewer draws it).
    """

    def __init__(self, calibration: Calibration, robot=None, home_q=None, translation_range=0.04,
                 rotation_range=0.5, controller=None, gripper_button: int | None = 0,
                 gripper_open: float = GRIPPER_OPEN_RAD, gripper_closed: float = GRIPPER_CLOSED_RAD,
                 cutoff_hz: float | None = DEFAULT_CUTOFF_HZ, deadband: float = DEFAULT_DEADBAND) -> None:
        super().__init__(calibration, cutoff_hz, deadband)
        if robot is None:
            from umirobot_edu.maths.kinematics import UMIRobot

            robot = UMIRobot()
        if controller is None:
            from umirobot_edu.control.qp import QPController

            controller = QPController(robot)
        self.robot, self.controller = robot, controller
        self.home_q = np.zeros(robot.n) if home_q is None else np.asarray(home_q, dtype=float).reshape(robot.n)
        if not robot.within_limits(self.home_q):
            raise ValueError(f"home_q {self.home_q.tolist()} is outside the joint limits")
        home = robot.fkine(self.home_q)
        self.t_home = np.asarray(home.translation, dtype=float).copy()
        self.r_home = np.asarray(home.rotation, dtype=float).copy()
        self.translation_range = _positive3(translation_range, "translation_range")
        self.rotation_range = _positive3(rotation_range, "rotation_range")
        if gripper_button is not None and not (isinstance(gripper_button, int) and 0 <= gripper_button < N_DIGITAL_INPUTS):
            raise ValueError(f"gripper_button must be a digital input 0..4 or None, got {gripper_button!r}")
        for name, g in (("gripper_open", gripper_open), ("gripper_closed", gripper_closed)):
            if not (math.isfinite(g) and abs(g) <= GRIPPER_LIMIT_RAD):
                raise ValueError(f"{name} must be within +/- pi/2 rad, got {g}")
        self.gripper_button = gripper_button
        self.gripper_open, self.gripper_closed = float(gripper_open), float(gripper_closed)
        self.q_d = self.home_q.copy()
        self._pending_s = 0.0
        #: controller steps run so far
        self.controller_steps = 0
        #: the last desired pose, for display and tests
        self.t_d, self.r_d = self.t_home.copy(), self.r_home.copy()

    def reset(self, q=None, gripper: float | None = None) -> None:
        super().reset()
        self._pending_s = 0.0
        if q is not None:
            self.q_d = np.clip(np.asarray(q, dtype=float).reshape(self.robot.n), self.robot.q_min, self.robot.q_max)

    def desired_pose(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(t_d, r_d)`` for knob positions ``z`` (6,) in [0, 1] (see the class docstring)."""
        s = 2.0 * np.asarray(z, dtype=float) - 1.0
        t_d = self.t_home + s[0:3] * self.translation_range
        angles = s[3:6] * self.rotation_range
        rx = quat.from_axis_angle([1.0, 0.0, 0.0], angles[0])
        ry = quat.from_axis_angle([0.0, 1.0, 0.0], angles[1])
        rz = quat.from_axis_angle([0.0, 0.0, 1.0], angles[2])
        r_d = quat.hamilton_product(quat.hamilton_product(quat.hamilton_product(rz, ry), rx), self.r_home)
        return t_d, np.asarray(r_d, dtype=float)

    def update(self, state: ArmState, dt: float) -> tuple[np.ndarray, float]:
        z = self.knobs(state, dt)
        self.t_d, self.r_d = self.desired_pose(z)
        T = self.controller.sampling_time
        # whole control periods elapsed; the remainder carries over, so on average
        # the QP runs exactly once every T seconds whatever the loop's rate
        self._pending_s = min(self._pending_s + max(0.0, float(dt)), MAX_STEP_S)
        steps = int(self._pending_s / T + 1e-9)
        self._pending_s -= steps * T
        q = self.q_d
        for _ in range(steps):
            u = self.controller.step(q, self.t_d, self.r_d)
            q = np.clip(q + u * T, self.robot.q_min, self.robot.q_max)
        self.controller_steps += steps
        self.q_d = q
        gripper = self.gripper_open
        if self.gripper_button is not None and int(state.digital_inputs[self.gripper_button]) == 0:
            gripper = self.gripper_closed
        return q.copy(), gripper


def _positive3(value, name: str) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(value, dtype=float), (3,)).copy()
    if not (np.all(np.isfinite(arr)) and np.all(arr >= 0)):
        raise ValueError(f"{name} must be one or three non-negative numbers, got {value!r}")
    return arr


def _is_stepped(arm: Arm) -> bool:
    """A simulation that only moves when stepped (``SimulatedArm(realtime=False)``)."""
    return getattr(arm, "realtime", True) is False and callable(getattr(arm, "step", None))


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
        :class:`JointSpaceMaster` or :class:`TaskSpaceMaster`.
    rate_hz : float
        Loop rate; 50 Hz by default (the firmware takes ~90 commands a second).
    robot : SerialManipulator, optional
        The follower's model, for its joint limits (default ``UMIRobot()``).
    recorder : Recorder, optional
        Gets every step (see :mod:`umirobot_edu.teleop.recording`); ``record=True``
        makes one, available as :attr:`recorder`.

    Stepped simulations (``SimulatedArm(realtime=False)``) are advanced by the
    loop, ``dt * rate`` firmware loops per step, so a whole session can also be
    run deterministically with :meth:`run_steps`.

    Attributes
    ----------
    rate : float
        Achieved loop rate (Hz) over the last ~2 s.
    latency : float or None
        Network round trip (s) to a remote (``rfc2217://``) follower, median of
        the last few probes; ``None`` for a local follower.
    last_error : str or None
        Why the loop stopped, if it failed; :meth:`stop` re-raises it.
    """

    def __init__(self, master_arm: Arm, follower_arm: Arm, master: Master, rate_hz: float = 50.0,
                 robot=None, recorder=None, record: bool = False, probe_interval_s: float = 1.0) -> None:
        if not isinstance(master, Master):
            raise TypeError(f"master must be a JointSpaceMaster or TaskSpaceMaster, got {type(master).__name__}")
        if not (math.isfinite(rate_hz) and 0 < rate_hz <= 1000):
            raise ValueError(f"rate_hz must be in (0, 1000] Hz, got {rate_hz}")
        if robot is None:
            robot = getattr(master, "robot", None)
        if robot is None:
            from umirobot_edu.maths.kinematics import UMIRobot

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
        self._latencies: collections.deque[float] = collections.deque(maxlen=5)
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None
        self._probe_thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._started = False
        self._loop_debt: dict[int, float] = {}
        self.last_target: tuple[np.ndarray, float] | None = None
        self._probe = None
        from umirobot_edu.arms.remote import round_trip_probe  # no network import cost for local arms

        self._probe = round_trip_probe(follower_arm)

    # -- one step -------------------------------------------------------------------
    def _advance_stepped(self, dt: float) -> None:
        arms = [self.master_arm] if self.master_arm is self.follower_arm else [self.master_arm, self.follower_arm]
        for arm in arms:
            if _is_stepped(arm):
                debt = self._loop_debt.get(id(arm), 0.0) + dt * float(getattr(arm, "rate_hz", 90.0))
                n = int(debt)
                self._loop_debt[id(arm)] = debt - n
                if n:
                    arm.step(n)

    def safe_target(self, q, gripper: float) -> tuple[np.ndarray, float]:
        """Clip a target into the follower's limits; refuse non-finite values.

        Raises
        ------
        TeleoperationError
            If a target is NaN/infinite or not five joints.
        """
        q = np.asarray(q, dtype=float)
        if q.shape != (self.robot.n,) or not np.all(np.isfinite(q)) or not math.isfinite(float(gripper)):
            raise TeleoperationError(
                f"the master produced an unusable target q={np.asarray(q).tolist()}, gripper={gripper}; "
                "nothing was sent (the follower holds its last target)"
            )
        q = np.clip(q, self.robot.q_min, self.robot.q_max)
        g = float(np.clip(gripper, -GRIPPER_LIMIT_RAD, GRIPPER_LIMIT_RAD))
        return q, g

    def step(self, dt: float | None = None) -> tuple[np.ndarray, float]:
        """One iteration; ``dt`` (s) since the previous one (default ``1 / rate_hz``). Returns the target sent."""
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
        q, g = self.safe_target(*self.master.update(reading, dt))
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
            when = follower.time if _is_stepped(self.follower_arm) else now
            self.recorder.add(follower, q, g, reading.potentiometers, time=when)
        return q, g

    def run_steps(self, n: int, dt: float | None = None) -> None:
        """Run ``n`` steps now, in this thread (deterministic with stepped simulations)."""
        for _ in range(int(n)):
            self.step(dt)

    # -- the background loop ------------------------------------------------------------
    def start(self) -> "Teleoperation":
        """Run the loop in a background thread until :meth:`stop` (or an error)."""
        if self.running:
            raise TeleoperationError("the teleoperation loop is already running; call stop() first")
        self._error = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, args=(self._stop,), daemon=True, name="Teleoperation loop")
        self._thread.start()
        if self._probe is not None:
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
                rtt = self._probe.measure(timeout=2.0)
            except Exception:  # a bug in the probe must not stop the control loop; it just stops probing
                return
            if rtt is not None:
                with self._lock:
                    self._latencies.append(rtt)

    def stop(self, raise_error: bool = True) -> None:
        """Stop the loop (the follower keeps its last target); re-raise the error that stopped it, if any."""
        self._stop.set()
        for thread in (self._thread, self._probe_thread):
            if thread is not None and thread is not threading.current_thread():
                thread.join(timeout=5.0)
        self._thread = self._probe_thread = None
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
            values = sorted(self._latencies)
        return values[len(values) // 2] if values else None

    @property
    def last_error(self) -> str | None:
        error = self._error
        if error is not None:
            return _describe(error)
        return getattr(self, "_last_error_text", None)

    def status(self) -> str:
        """One line: running or not, rate, latency, last error."""
        state = "running" if self.running else "stopped"
        lat = "local follower" if self._probe is None else (
            "latency measuring..." if self.latency is None else f"round trip {1000 * self.latency:.1f} ms")
        err = self.last_error
        return f"teleoperation {state}: {self.rate:.1f} Hz (target {self.rate_hz:g} Hz), {lat}, " + (
            f"last error: {err}" if err else "no error")

    def __repr__(self) -> str:
        return self.status()

    def status_widget(self, refresh_s: float = 0.5):
        """An ``ipywidgets.HTML`` line showing :meth:`status`, refreshed while the loop runs.

        Put it last in a notebook cell after :meth:`start`; it stops refreshing
        (showing the final status and any error) when the loop stops.
        """
        import html as _html

        import ipywidgets

        label = ipywidgets.HTML(_html.escape(self.status()))

        def refresh() -> None:
            while True:
                time.sleep(refresh_s)
                label.value = _html.escape(self.status())
                if not self.running:
                    return

        threading.Thread(target=refresh, daemon=True, name="Teleoperation status").start()
        return label

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop(raise_error=exc[0] is None)


def _describe(error: BaseException) -> str:
    return f"{type(error).__name__}: {error}"
