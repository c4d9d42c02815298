"""A simulated UMIRobot that behaves like our firmware, or like the original one.

Each firmware loop (~84 per second, ``board.FIRMWARE_RATE_HZ``) the board moves
every servo at most one degree toward its target, reads its inputs and prints
one status line. :class:`SimulatedArm` runs the one model of that loop,
:class:`~umirobot_edu.arms.firmware.model.FirmwareModel`, on integer degrees:

.. math::

    s_i(k+1) = s_i(k) + \\operatorname{clip}(c_i - s_i(k), -1, 1),
    \\qquad c_i \\in \\{-90, \\dots, 90\\}

where :math:`s` are the commanded (slewed) servo angles reported by ``read()``
and :math:`c` the last target. Servos start at 0 degrees. A target given by
:meth:`~umirobot_edu.arms.base.Arm.set_targets` moves the servos from the next
loop on (on a board, whose command crosses the serial line and is parsed after
a loop's slew, it can take one loop more).

Two ways to run it:

* ``SimulatedArm(realtime=True)`` (what ``connect("sim")`` gives): a daemon
  thread runs the loop in real time until :meth:`~umirobot_edu.arms.base.Arm.close`.
* ``SimulatedArm(realtime=False)``: nothing moves until :meth:`SimulatedArm.step`
  (or ``arm.stepping.step``) is called; ``step(n)`` runs ``n`` loops and
  advances the simulated clock by ``n / rate_hz`` seconds. Deterministic: for
  tests and fast notebooks.

``firmware="original"`` (``connect("sim", firmware="original")``) simulates a kit
that still runs the original UMIRobot firmware: ~75 loops a second, and every
target goes to its parser as the bytes of a command line, the latest one right
after each status line, as the serial driver sends it (its quirks:
``docs/robot-facts.md#original-firmware-quirks``; the model:
:data:`~umirobot_edu.arms.firmware.model.ORIGINAL_FIRMWARE`).

The potentiometers (volts) and digital inputs are set from code through
``arm.inputs`` (the :class:`~umirobot_edu.arms.base.Inputs` capability, e.g.
``arm.inputs.set_potentiometers(volts)``) or from the control panel's widgets,
so master devices and calibration can be tried without hardware. Like on the
board, a change shows in ``read()`` after the next firmware loop (the inputs
are sampled once per loop), and voltages are quantised to the 10-bit ADC's
counts.
"""
from __future__ import annotations

import collections
import threading
import time
import weakref

import numpy as np

from umirobot_edu.arms.base import Arm, ArmError, ArmState, Inputs, Stepping, volts_to_counts
from umirobot_edu.arms.firmware.board import (
    ADC_REFERENCE_V,
    N_DIGITAL_INPUTS,
    N_POTENTIOMETERS,
    N_SERVOS,
)
from umirobot_edu.arms.firmware.model import OUR_FIRMWARE, FirmwareBehaviour, FirmwareModel, firmware_behaviour
from umirobot_edu.arms.protocol import encode_command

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
    rate_hz : float, optional
        Firmware loops per second; default the firmware's (~84 for ours, ~75 for the original).
    potentiometers : array_like, shape (6,), optional
        Initial potentiometer voltages (0..5 V); default 2.5 V each.
    digital_inputs : array_like, shape (5,), optional
        Initial digital inputs, 1 = open (pull-up), 0 = pressed; default all 1.
    firmware : str or FirmwareBehaviour
        ``"ours"`` (default: targets apply directly) or ``"original"`` (targets
        travel as command lines through the original firmware's parser).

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
        rate_hz: float | None = None,
        potentiometers=None,
        digital_inputs=None,
        firmware: str | FirmwareBehaviour = "ours",
    ) -> None:
        super().__init__()
        behaviour = firmware_behaviour(firmware)
        rate_hz = float(behaviour.rate_hz if rate_hz is None else rate_hz)
        if not np.isfinite(rate_hz) or rate_hz <= 0:
            raise ValueError(f"rate_hz must be a positive number of firmware loops per second, got {rate_hz}")
        self.realtime = bool(realtime)
        self.rate_hz = rate_hz
        self._cond = threading.Condition(self._lock)
        # the firmware, in integer units as on the board (guarded by self._cond)
        pots = _check_volts(np.full(N_POTENTIOMETERS, DEFAULT_POT_VOLTS) if potentiometers is None
                            else potentiometers)
        digital = np.ones(N_DIGITAL_INPUTS, dtype=int) if digital_inputs is None else _check_digital(digital_inputs)
        self._firmware = FirmwareModel(behaviour, pot_counts=pots, digital=digital)
        # ours: a target applies directly; any other firmware parses it as bytes
        self._as_bytes = behaviour is not OUR_FIRMWARE
        self._command: bytes | None = None  # the latest target's command line (as_bytes)
        self._sim_time = 0.0
        self._loop_times: collections.deque[float] = collections.deque()
        self._error: str | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._inputs = _SimulatedInputs(self)
        self._stepping = None if self.realtime else _SimulatedStepping(self)
        self._publish(time.monotonic() if self.realtime else 0.0)
        if self.realtime:
            self._thread = threading.Thread(
                target=_run_realtime,
                args=(weakref.ref(self), self._stop, self.rate_hz),
                name="SimulatedArm firmware loop",
                daemon=True,
            )
            self._thread.start()

    # -- the firmware loop ---------------------------------------------------------
    @property
    def _status(self) -> ArmState:
        """The last status line as a state, built when first asked for (lock held): most loops are never read."""
        if self._status_state is None:
            self._status_state = ArmState.from_firmware(*self._status_line)
        return self._status_state

    def _publish(self, when: float) -> None:
        fw = self._firmware
        self._status_line, self._status_state = (fw.angles, fw.pot_counts, fw.digital, when), None

    def _firmware_loop(self, when: float) -> None:
        """One loop period of the board: slew, sample inputs, parse, publish the status line. Lock held."""
        fw = self._firmware
        if self._command is not None and not fw.stalled:
            fw.receive(self._command)  # the latest target, right after the last status line
        if not fw.loop():
            return  # the original's parser waits for bytes: no status line
        self._publish(when)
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
                # time from the loop periods run, so rate_hz steps are exactly one second
                self._sim_time = (self._firmware.ticks + 1) / self.rate_hz
                self._firmware_loop(self._sim_time)
            return self._status

    # -- the Arm interface ---------------------------------------------------------
    def _send_degrees(self, degrees: np.ndarray) -> None:
        deg = np.asarray(degrees, dtype=int).reshape(N_SERVOS)
        with self._cond:
            self._raise_if_failed()
            if self._as_bytes:
                self._command = encode_command(deg)  # sent after each status line, as the driver does
            else:
                self._firmware.apply_command(deg)  # clamped to +/-90 degrees, as the firmware does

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

    # -- capabilities ----------------------------------------------------------------------
    @property
    def inputs(self) -> Inputs:
        """The simulated potentiometers (volts) and digital inputs; seen by ``read()`` after the next loop."""
        return self._inputs

    @property
    def stepping(self) -> Stepping | None:
        """Stepping of simulated time when ``realtime=False``, else ``None``."""
        return self._stepping

    @property
    def description(self) -> str:
        mode = "real time" if self.realtime else "stepped"
        if self._as_bytes:
            mode += f", {self._firmware.behaviour.name}"
        return f"simulated arm ({mode})"

    # the inputs' methods, kept on the arm for the notebooks that call them here
    def set_potentiometers(self, volts) -> None:
        """Same as ``arm.inputs.set_potentiometers(volts)``."""
        self._inputs.set_potentiometers(volts)

    def set_potentiometer(self, index: int, volts: float) -> None:
        """Same as ``arm.inputs.set_potentiometer(index, volts)``."""
        self._inputs.set_potentiometer(index, volts)

    def set_digital_inputs(self, values) -> None:
        """Same as ``arm.inputs.set_digital_inputs(values)``."""
        self._inputs.set_digital_inputs(values)

    def set_digital_input(self, index: int, value: int) -> None:
        """Same as ``arm.inputs.set_digital_input(index, value)``."""
        self._inputs.set_digital_input(index, value)

    # -- for the control panel and tests -----------------------------------------------
    @property
    def loops(self) -> int:
        """Firmware loops run so far (status lines printed)."""
        with self._cond:
            return self._firmware.loops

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
            goal = self._firmware.loops + int(n)
            return self._cond.wait_for(
                lambda: self._firmware.loops >= goal or self._closed or self._error is not None, timeout=timeout
            ) and self._firmware.loops >= goal

    def __repr__(self) -> str:
        mode = "real time" if self.realtime else "stepped"
        state = "closed" if self.closed else "open"
        return f"SimulatedArm({mode}, {state}, loops={self._firmware.loops})"


class _SimulatedInputs(Inputs):
    """``SimulatedArm.inputs``: sets the simulated board's pins (checked, quantised to ADC counts)."""

    def __init__(self, arm: SimulatedArm) -> None:
        self._arm = arm

    def _update(self, change) -> None:
        arm = self._arm
        with arm._cond:
            arm._check_open()
            change(arm._firmware)

    def set_potentiometers(self, volts) -> None:
        """Set all six potentiometer voltages (0..5 V).

        Raises
        ------
        ValueError
            If ``volts`` is not six finite numbers within [0, 5] V.
        """
        counts = _check_volts(volts)
        self._update(lambda fw: fw.set_potentiometer_counts(counts))

    def set_potentiometer(self, index: int, volts: float) -> None:
        """Set one potentiometer (index 0..5, i.e. A0..A5) to ``volts`` (0..5 V)."""
        i = _check_index(index, N_POTENTIOMETERS, "potentiometer")
        count = int(_check_volts(np.full(1, volts, dtype=float), n=1)[0])
        self._update(lambda fw: fw.set_potentiometer_count(i, count))

    def set_digital_inputs(self, values) -> None:
        """Set the five digital inputs: 1 = open (pull-up), 0 = pressed (closed to ground).

        Raises
        ------
        ValueError
            If ``values`` is not five values, each 0/1 (or False/True).
        """
        digital = _check_digital(values)
        self._update(lambda fw: fw.set_digital_inputs(digital))

    def set_digital_input(self, index: int, value: int) -> None:
        """Set one digital input (index 0..4, i.e. pins 2, 4, 7, 8, 12) to 1 (open) or 0 (pressed)."""
        i = _check_index(index, N_DIGITAL_INPUTS, "digital input")
        v = int(_check_digital([value], n=1)[0])
        self._update(lambda fw: fw.set_digital_input(i, v))


class _SimulatedStepping(Stepping):
    """``SimulatedArm.stepping`` of a stepped simulation."""

    def __init__(self, arm: SimulatedArm) -> None:
        self._arm = arm
        self.loop_period_s = 1.0 / arm.rate_hz

    def step(self, n: int = 1) -> ArmState:
        """Run ``n`` firmware loops; see :meth:`SimulatedArm.step`."""
        return self._arm.step(n)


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


def _check_volts(volts, n: int = N_POTENTIOMETERS) -> list[int]:
    v = np.asarray(volts, dtype=float)
    if v.shape != (n,):
        raise ValueError(f"potentiometer voltages must have shape ({n},) (volts), got shape {v.shape}")
    if not np.all((v >= 0.0) & (v <= ADC_REFERENCE_V)):  # NaN fails too
        raise ValueError(
            f"potentiometer voltages must be finite and within [0, {ADC_REFERENCE_V}] V "
            f"(the UNO's ADC range), got {v.tolist()}"
        )
    return volts_to_counts(v).tolist()  # the nearest count (round half to even)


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
