"""A simulated UMIRobot that behaves like the real firmware.

Each firmware loop (~90 per second on the UNO) the board moves every servo at
most one degree toward its target, reads its inputs and prints one status
line. :class:`SimulatedArm` runs the same loop on integer degrees:

.. math::

    s_i(k+1) = s_i(k) + \\operatorname{clip}(c_i - s_i(k), -1, 1),
    \\qquad c_i \\in \\{-90, \\dots, 90\\}

where :math:`s` are the commanded (slewed) servo angles reported by ``read()``
and :math:`c` the last target. Servos start at 0 degrees.

Two ways to run it:

* ``SimulatedArm(realtime=True)`` (what ``connect("sim")`` gives): a daemon
  thread runs the loop in real time until :meth:`~umirobot_edu.arms.base.Arm.close`.
* ``SimulatedArm(realtime=False)``: nothing moves until :meth:`SimulatedArm.step`
  is called; ``step(n)`` runs ``n`` loops and advances the simulated clock by
  ``n / rate_hz`` seconds. Deterministic: for tests and fast notebooks.

The potentiometers (volts) and digital inputs are set from code
(:meth:`SimulatedArm.set_potentiometers`, :meth:`SimulatedArm.set_digital_inputs`)
or from the control panel's widgets, so master devices and calibration can be
tried without hardware. Like on the board, a change shows in ``read()`` after
the next firmware loop (the inputs are sampled once per loop), and voltages
are quantised to the 10-bit ADC's counts.
"""
from __future__ import annotations

import collections
import threading
import time
import weakref

import numpy as np

from .base import (
    ADC_REFERENCE_V,
    FIRMWARE_RATE_HZ,
    N_DIGITAL_INPUTS,
    N_POTENTIOMETERS,
    N_SERVOS,
    SERVO_LIMIT_DEG,
    Arm,
    ArmError,
    ArmState,
    volts_to_counts,
)

#: Pots at mid-travel until told otherwise (what a centred master reads).
DEFAULT_POT_VOLTS = ADC_REFERENCE_V / 2
#: The measured loop rate is averaged over this last stretch of time.
_RATE_WINDOW_S = 2.0
#: A late real-time thread catches up at most this many loops, then resynchronises
#: (the board never runs loops "in a burst"; a stalled simulation should not either).
_MAX_CATCH_UP = 10


class SimulatedArm(Arm):
    """The UMIRobot firmware simulated in Python, behind the :class:`~umirobot_edu.arms.base.Arm` interface.

    Parameters
    ----------
    realtime : bool
        ``True``: a background thread runs the firmware loop at ``rate_hz``
        in real time, and ``read().time`` is ``time.monotonic()`` of the
        loop. ``False``: the loop only runs in :meth:`step`, and
        ``read().time`` is the simulated time ``loops / rate_hz`` (starts at 0).
    rate_hz : float
        Firmware loops per second (the UNO does ~85-90).
    potentiometers : array_like, shape (6,), optional
        Initial potentiometer voltages (0..5 V); default 2.5 V each.
    digital_inputs : array_like, shape (5,), optional
        Initial digital inputs, 1 = open (pull-up), 0 = pressed; default all 1.

    Examples
    --------
    >>> arm = SimulatedArm(realtime=False)
    >>> arm.set_targets([0.1, 0, 0, 0, 0])      # 0.1 rad -> 6 degrees
    >>> state = arm.step(3)
    >>> arm.read().servo_degrees.tolist()
    [3, 0, 0, 0, 0, 0]
    """

    def __init__(
        self,
        realtime: bool = True,
        rate_hz: float = FIRMWARE_RATE_HZ,
        potentiometers=None,
        digital_inputs=None,
    ) -> None:
        super().__init__()
        rate_hz = float(rate_hz)
        if not np.isfinite(rate_hz) or rate_hz <= 0:
            raise ValueError(f"rate_hz must be a positive number of firmware loops per second, got {rate_hz}")
        self.realtime = bool(realtime)
        self.rate_hz = rate_hz
        self._cond = threading.Condition(self._lock)
        # the firmware's variables, integer units as on the board
        self._servo = np.zeros(N_SERVOS, dtype=int)
        self._target = np.zeros(N_SERVOS, dtype=int)
        self._pot_counts = volts_to_counts(np.full(N_POTENTIOMETERS, DEFAULT_POT_VOLTS))
        self._digital = np.ones(N_DIGITAL_INPUTS, dtype=int)
        self._loops = 0
        self._sim_time = 0.0
        self._loop_times: collections.deque[float] = collections.deque()
        self._error: str | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        if potentiometers is not None:
            self._pot_counts = _check_volts(potentiometers)
        if digital_inputs is not None:
            self._digital = _check_digital(digital_inputs)
        self._status = self._snapshot(time.monotonic() if self.realtime else 0.0)
        if self.realtime:
            self._thread = threading.Thread(
                target=_run_realtime,
                args=(weakref.ref(self), self._stop, self.rate_hz),
                name="SimulatedArm firmware loop",
                daemon=True,
            )
            self._thread.start()

    # -- the firmware loop ---------------------------------------------------------
    def _snapshot(self, when: float) -> ArmState:
        return ArmState.from_firmware(self._servo, self._pot_counts, self._digital, when)

    def _firmware_loop(self, when: float) -> None:
        """One loop of the board: slew, sample inputs, publish the status line. Lock held."""
        self._servo += np.clip(self._target - self._servo, -1, 1)
        self._loops += 1
        self._status = self._snapshot(when)
        self._loop_times.append(when)
        while self._loop_times and when - self._loop_times[0] > _RATE_WINDOW_S:
            self._loop_times.popleft()
        self._cond.notify_all()

    def step(self, n: int = 1) -> ArmState:
        """Run ``n`` firmware loops and advance simulated time by ``n / rate_hz`` s.

        Only for ``SimulatedArm(realtime=False)``; returns the new state.

        Raises
        ------
        ValueError
            If ``n`` is not a non-negative integer.
        RuntimeError
            If the arm runs in real time (its thread does the stepping).
        ArmError
            If the arm is closed.
        """
        self._check_open()
        if self.realtime:
            raise RuntimeError(
                "step() is for a stepped simulation: this SimulatedArm runs in real time. "
                "Create it with SimulatedArm(realtime=False) (or connect('sim', realtime=False))."
            )
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"step(n) needs a whole number of firmware loops n >= 0, got {n!r}")
        with self._cond:
            for _ in range(int(n)):
                # time from the loop count, so 90 steps are exactly one second
                self._sim_time = (self._loops + 1) / self.rate_hz
                self._firmware_loop(self._sim_time)
            return self._status

    # -- the Arm interface ---------------------------------------------------------
    def _send_degrees(self, degrees: np.ndarray) -> None:
        deg = np.asarray(degrees, dtype=int).reshape(N_SERVOS)
        with self._cond:
            self._raise_if_failed()
            # the firmware clamps every command to its +/-90 degree range
            self._target = np.clip(deg, -SERVO_LIMIT_DEG, SERVO_LIMIT_DEG)

    def read(self) -> ArmState:
        """The latest status line: slewed servo angles, pots, digital inputs, time.

        Raises
        ------
        ArmError
            If the arm is closed or its simulation thread failed.
        """
        self._check_open()
        with self._cond:
            self._raise_if_failed()
            return self._status

    def _raise_if_failed(self) -> None:
        if self._error is not None:
            raise ArmError(f"the simulated arm's firmware thread failed: {self._error}")

    def _close(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()  # wake wait_for_lines()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=5.0)
        self._thread = None

    # -- the simulated board's inputs -----------------------------------------------
    def set_potentiometers(self, volts) -> None:
        """Set all six potentiometer voltages (0..5 V), seen by ``read()`` after the next loop.

        Raises
        ------
        ValueError
            If ``volts`` is not six finite numbers within [0, 5] V.
        """
        counts = _check_volts(volts)
        with self._cond:
            self._check_open()
            self._pot_counts = counts

    def set_potentiometer(self, index: int, volts: float) -> None:
        """Set one potentiometer (index 0..5, i.e. A0..A5) to ``volts`` (0..5 V)."""
        i = _check_index(index, N_POTENTIOMETERS, "potentiometer")
        count = _check_volts(np.full(1, volts, dtype=float), n=1)[0]
        with self._cond:
            self._check_open()
            self._pot_counts = self._pot_counts.copy()
            self._pot_counts[i] = count

    def set_digital_inputs(self, values) -> None:
        """Set the five digital inputs: 1 = open (pull-up), 0 = pressed (closed to ground).

        Raises
        ------
        ValueError
            If ``values`` is not five values, each 0/1 (or False/True).
        """
        digital = _check_digital(values)
        with self._cond:
            self._check_open()
            self._digital = digital

    def set_digital_input(self, index: int, value: int) -> None:
        """Set one digital input (index 0..4, i.e. pins 2, 4, 7, 8, 12) to 1 (open) or 0 (pressed)."""
        i = _check_index(index, N_DIGITAL_INPUTS, "digital input")
        v = _check_digital([value], n=1)[0]
        with self._cond:
            self._check_open()
            self._digital = self._digital.copy()
            self._digital[i] = v

    # -- for the control panel and tests -----------------------------------------------
    @property
    def loops(self) -> int:
        """Firmware loops run so far (status lines printed)."""
        with self._cond:
            return self._loops

    @property
    def line_rate_hz(self) -> float:
        """Loops per second: measured over the last ~2 s in real time, ``rate_hz`` when stepped."""
        if not self.realtime:
            return self.rate_hz
        with self._cond:
            times = list(self._loop_times)
        if len(times) < 2 or times[-1] <= times[0]:
            return 0.0
        return (len(times) - 1) / (times[-1] - times[0])

    @property
    def last_error(self) -> str | None:
        return self._error

    def wait_for_lines(self, n: int = 1, timeout: float | None = 1.0) -> bool:
        """Block until ``n`` more firmware loops ran; ``False`` on timeout (as ``SerialArm``).

        In a stepped simulation nothing runs in the background: returns
        ``True`` at once for ``n <= 0``, else ``False`` after ``timeout``.
        """
        with self._cond:
            goal = self._loops + int(n)
            return self._cond.wait_for(
                lambda: self._loops >= goal or self._closed or self._error is not None, timeout=timeout
            ) and self._loops >= goal

    def __repr__(self) -> str:
        mode = "real time" if self.realtime else "stepped"
        state = "closed" if self.closed else "open"
        return f"SimulatedArm({mode}, {state}, loops={self._loops})"


def _run_realtime(arm_ref: "weakref.ref[SimulatedArm]", stop: threading.Event, rate_hz: float) -> None:
    """The real-time firmware loop; holds only a weak reference so a dropped arm is collected."""
    period = 1.0 / rate_hz
    next_time = time.monotonic() + period
    while not stop.is_set():
        delay = next_time - time.monotonic()
        if delay > 0 and stop.wait(delay):
            return
        arm = arm_ref()
        if arm is None:
            return
        try:
            now = time.monotonic()
            due = min(int((now - next_time) / period) + 1, _MAX_CATCH_UP)
            with arm._cond:
                for _ in range(due):
                    arm._firmware_loop(now)
            next_time += due * period
            if now - next_time > _MAX_CATCH_UP * period:  # far behind (suspended laptop): resync
                next_time = now + period
        except Exception as exc:  # a bug: keep it for the caller instead of dying silently
            arm._error = repr(exc)
            with arm._cond:
                arm._cond.notify_all()
            return
        finally:
            del arm


def _check_index(index: int, n: int, what: str) -> int:
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < n:
        raise ValueError(f"{what} index must be an integer 0..{n - 1}, got {index!r}")
    return int(index)


def _check_volts(volts, n: int = N_POTENTIOMETERS) -> np.ndarray:
    v = np.asarray(volts, dtype=float)
    if v.shape != (n,):
        raise ValueError(f"potentiometer voltages must have shape ({n},) (volts), got shape {v.shape}")
    if not np.all(np.isfinite(v)) or np.any(v < 0) or np.any(v > ADC_REFERENCE_V):
        raise ValueError(
            f"potentiometer voltages must be finite and within [0, {ADC_REFERENCE_V}] V "
            f"(the UNO's ADC range), got {v.tolist()}"
        )
    return volts_to_counts(v)


def _check_digital(values, n: int = N_DIGITAL_INPUTS) -> np.ndarray:
    arr = np.asarray(values)
    if arr.shape != (n,):
        raise ValueError(f"digital inputs must have shape ({n},) (1 = open, 0 = pressed), got shape {arr.shape}")
    if arr.dtype == bool:
        return arr.astype(int)
    try:
        ok = np.isin(arr.astype(float), (0.0, 1.0)).all()
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"digital inputs must each be 0 (pressed) or 1 (open), got {arr.tolist()}")
    return arr.astype(int)
