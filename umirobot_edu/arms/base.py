"""One interface for every UMIRobot arm: simulated, emulated or real.

Every backend (``SimulatedArm``, the serial driver on a real or emulated UNO)
derives from :class:`Arm`, so a notebook written against ``connect("sim")``
runs unchanged on ``connect("/dev/ttyACM0")``.

Units are the same everywhere:

* joint targets and readings in radians, joint angle == servo angle
  (``deg = round(180/pi * q)``, the firmware works in integer degrees);
* the gripper is servo 5's angle, also in radians;
* potentiometers in volts, ``V = 5.0 * counts / 1023`` (10-bit ADC, 5 V
  reference);
* digital inputs 0/1 with pull-ups (1 = open, 0 = pressed).
"""
from __future__ import annotations

import numbers
import threading
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from umirobot_edu.arms.firmware.board import (
    ADC_MAX_COUNTS,
    ADC_REFERENCE_V,
    JOINT_LIMIT_RAD,
    N_DIGITAL_INPUTS,
    N_JOINTS,
    N_POTENTIOMETERS,
    N_SERVOS,
    SERVO_LIMIT_DEG,
)


class ArmError(RuntimeError):
    """Something went wrong talking to an arm (closed, unplugged, timed out)."""


class ArmDisconnected(ArmError):
    """The arm stopped answering (cable pulled, board reset, port closed)."""


@dataclass(frozen=True)
class ArmState:
    """One reading of an arm.

    Attributes
    ----------
    q : (5,) ndarray
        The commanded (slewed) joint angles in radians. Hobby servos have no
        feedback: this is what the firmware drives, not a measurement.
    gripper : float
        Servo 5's (the gripper's) commanded angle in radians.
    potentiometers : (6,) ndarray
        The six potentiometer voltages in volts (0..5 V).
    digital_inputs : (5,) ndarray of int
        The five digital inputs, 1 = open (pull-up), 0 = closed.
    time : float
        When the reading was taken, seconds (``time.monotonic()`` for live
        arms, simulated time for a stepped simulation).
    """

    q: np.ndarray
    gripper: float
    potentiometers: np.ndarray
    digital_inputs: np.ndarray
    time: float
    servo_degrees: np.ndarray = field(default=None, repr=False)  # (6,) int, raw

    def __post_init__(self) -> None:
        # frozen=True stops ``state.q = ...`` but not ``state.q[0] = ...``: each array is the state's own
        # read-only copy, so a reading handed to several callers (the simulator caches its last one) can
        # never be changed under them, on any backend
        for name in ("q", "potentiometers", "digital_inputs", "servo_degrees"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, _read_only(value))

    @classmethod
    def from_firmware(cls, servo_degrees, pot_counts, digital, time: float) -> "ArmState":
        """Build a state from the firmware's integer units (degrees, ADC counts)."""
        # np.array copies: the state never shares memory with the firmware's lists
        deg = np.array(servo_degrees, dtype=int).reshape(N_SERVOS)
        rad = np.deg2rad(deg.astype(float))
        return cls(
            q=rad[:N_JOINTS],
            gripper=float(rad[N_JOINTS]),
            potentiometers=counts_to_volts(pot_counts),
            digital_inputs=np.array(digital, dtype=int).reshape(N_DIGITAL_INPUTS),
            time=float(time),
            servo_degrees=deg,
        )


def _read_only(values) -> np.ndarray:
    """A read-only copy of ``values`` that owns its memory (no writable base to reach it through)."""
    arr = np.array(values)
    arr.flags.writeable = False
    return arr


def counts_to_volts(counts) -> np.ndarray:
    """ADC counts to volts: ``V = V_ref * counts / 1023`` (10-bit, V_ref = 5 V)."""
    c = np.asarray(counts, dtype=float)
    return ADC_REFERENCE_V * c / ADC_MAX_COUNTS


def volts_to_counts(volts) -> np.ndarray:
    """Volts to the nearest ADC count, clamped to 0..1023 (inverse of :func:`counts_to_volts`)."""
    v = np.asarray(volts, dtype=float)
    if not np.all(np.isfinite(v)):
        raise ValueError(f"potentiometer voltages must be finite, got {v!r}")
    return np.clip(np.rint(v / ADC_REFERENCE_V * ADC_MAX_COUNTS), 0, ADC_MAX_COUNTS).astype(int)


def targets_to_degrees(q, gripper: float, limit_rad: float = JOINT_LIMIT_RAD) -> np.ndarray:
    """Check joint targets (radians) and turn them into six integer servo degrees.

    ``deg_i = round(180/pi * q_i)``; index 5 is the gripper.

    Raises
    ------
    ValueError
        If ``q`` is not five finite real numbers (a string such as ``'1'``
        or a bool such as ``True`` is refused, not converted), or a target
        lies outside ``[-limit_rad, limit_rad]`` (the arm never receives such a command).
    """
    _check_real(q, "joint targets q")
    _check_real(gripper, "the gripper target")
    arr = np.asarray(q, dtype=float)
    if arr.shape != (N_JOINTS,):
        raise ValueError(
            f"joint targets must have shape (5,) (radians, one per joint), got shape {arr.shape}"
        )
    full = np.append(arr, float(gripper))  # [q0, ..., q4, gripper]
    if not np.isfinite(full).all():
        raise ValueError(f"joint targets must be finite numbers, got q={full[:N_JOINTS].tolist()}, "
                         f"gripper={float(full[-1])}")
    tol = 1e-9
    bad = np.flatnonzero(np.abs(full) > limit_rad + tol).tolist()
    if bad:
        names = [f"q{i}" if i < N_JOINTS else "gripper" for i in bad]
        raise ValueError(
            "joint targets outside the limits [-pi/2, pi/2] rad: "
            + ", ".join(f"{n}={full[i]:.4f}" for n, i in zip(names, bad))
            + " (clip them first, e.g. np.clip(q, robot.q_min, robot.q_max))"
        )
    deg = np.rint(np.rad2deg(full)).astype(int)  # round half to even
    return np.clip(deg, -SERVO_LIMIT_DEG, SERVO_LIMIT_DEG)


def _check_real(value, what: str) -> None:
    """Refuse anything but real numbers (arrays of them included) before NumPy converts it silently."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "iuf":
            raise ValueError(f"{what} must be real numbers (radians), got an array of dtype {value.dtype}")
        return
    if isinstance(value, (list, tuple)):
        for item in value:
            _check_real(item, what)
        return
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{what} must be real numbers (radians), got {value!r} ({type(value).__name__})")


class Inputs(ABC):
    """Capability: the master device's inputs of a board whose inputs are simulated.

    The simulated arm and the emulated UNO both have one; a real kit's inputs
    are its physical potentiometers and buttons, so ``arm.inputs`` is ``None``
    there. Code above the arms layer (panel, teleoperation) uses this, never a
    backend's own methods.
    """

    @abstractmethod
    def set_potentiometer(self, index: int, volts: float) -> None:
        """Set potentiometer ``index`` (0..5) to ``volts`` (0..5 V)."""

    @abstractmethod
    def set_digital_input(self, index: int, value: int) -> None:
        """Set digital input ``index`` (0..4) to 0 (closed) or 1 (open)."""

    def set_potentiometers(self, volts) -> None:
        """Set all six potentiometers (volts)."""
        v = np.asarray(volts, dtype=float).reshape(-1)
        if v.shape != (N_POTENTIOMETERS,):
            raise ValueError(f"expected {N_POTENTIOMETERS} potentiometer voltages, got shape {v.shape}")
        for i, x in enumerate(v):
            self.set_potentiometer(i, float(x))

    def set_digital_inputs(self, values) -> None:
        """Set all five digital inputs (0 or 1)."""
        d = np.asarray(values).reshape(-1)
        if d.shape != (N_DIGITAL_INPUTS,):
            raise ValueError(f"expected {N_DIGITAL_INPUTS} digital inputs, got shape {d.shape}")
        for i, x in enumerate(d):
            self.set_digital_input(i, x.item())  # no int(): 0.5 must be refused, not truncated


class Stepping(ABC):
    """Capability: an arm on simulated time, which moves only when stepped.

    ``SimulatedArm(realtime=False)`` has one; arms on the wall clock do not
    (``arm.stepping is None``).
    """

    #: simulated seconds per firmware loop
    loop_period_s: float

    @abstractmethod
    def step(self, n: int = 1) -> "ArmState":
        """Run ``n`` firmware loops of simulated time; the state after them."""


class Arm(ABC):
    """The interface every UMIRobot backend implements.

    Use it as a context manager so the connection is closed::

        with connect("sim") as arm:
            arm.set_targets([0, 0.3, 0, 0, 0], gripper=0.5)
            print(arm.read().q)
    """

    def __init__(self) -> None:
        self._gripper_target = 0.0
        self._target_degrees: np.ndarray | None = None  # the last command sent, (6,) int
        self._closed = False
        self._lock = threading.Lock()
        # one command at a time, whoever sends it (the loop, the panel, the e-stop run in different threads):
        # the check, the send and the record of the last target happen together. Re-entrant, and not
        # ``_lock``, which a backend may hold while it sends (the simulator's condition is built on it).
        self._command_lock = threading.RLock()

    # -- what a backend provides ------------------------------------------------
    @abstractmethod
    def _send_degrees(self, degrees: np.ndarray) -> None:
        """Send six checked integer servo degrees (the backend's only write)."""

    @abstractmethod
    def read(self) -> ArmState:
        """The latest state of the arm."""

    def _close(self) -> None:  # pragma: no cover - backends override when needed
        pass

    # -- shared behaviour -------------------------------------------------------
    def set_targets(self, q, gripper: float | None = None) -> None:
        """Command the five joints (radians) and, optionally, the gripper.

        Parameters
        ----------
        q : array_like, shape (5,)
            Joint targets in radians, each within [-pi/2, pi/2].
        gripper : float, optional
            Servo 5's (the gripper's) angle in radians; ``None`` keeps the previous gripper target.
        """
        with self._command_lock:
            self._check_open()
            g = self._gripper_target if gripper is None else gripper
            deg = targets_to_degrees(q, g)
            self._send_degrees(deg)
            self._gripper_target = float(g)
            self._target_degrees = deg.copy()

    @property
    def target_degrees(self) -> np.ndarray | None:
        """The last command given to the arm: six integer servo degrees (index 5 = gripper).

        ``None`` until :meth:`set_targets` is first called. This is the target,
        not where the servos are now (``read().servo_degrees``): the firmware
        slews toward it at 1 degree per loop.
        """
        with self._command_lock:
            deg = self._target_degrees
        return None if deg is None else deg.copy()

    # -- optional capabilities (``None`` where a backend has not got them) -----------
    @property
    def inputs(self) -> Inputs | None:
        """Settable potentiometers and digital inputs (simulated or emulated boards), else ``None``."""
        return None

    @property
    def stepping(self) -> Stepping | None:
        """Stepping of simulated time (a stepped simulation), else ``None`` (the arm runs on the wall clock)."""
        return None

    def round_trip_s(self) -> float | None:
        """The median network round trip (s) to a remote arm, ``None`` for a local one."""
        return None

    @property
    def description(self) -> str:
        """A short human-readable name of this arm, for status lines."""
        return type(self).__name__

    # -- what a status line shows (backends with a link override these) --------------
    @property
    def line_rate_hz(self) -> float | None:
        """Status lines (firmware loops) per second, or ``None`` if the backend cannot tell."""
        return None

    @property
    def last_error(self) -> str | None:
        """The recorded failure of the connection, if any."""
        return None

    def close(self) -> None:
        """Disconnect; further calls raise :class:`ArmError`. Safe to call twice."""
        if not self._closed:
            self._closed = True
            self._close()

    @property
    def closed(self) -> bool:
        return self._closed

    def _check_open(self) -> None:
        if self._closed:
            raise ArmError(f"{type(self).__name__} is closed; connect again with umirobot_edu.connect(...)")

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):  # best effort: never leave threads/processes behind
        try:
            self.close()
        except Exception:
            pass

