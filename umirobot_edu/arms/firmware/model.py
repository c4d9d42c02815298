"""The UMIRobot firmwares' loop and command parser as a pure, clock-free model.

One model of what the board does, used by the simulated arm and by the tests'
fake boards (which add only a transport: a pty, a socket), with two firmwares:
:data:`OUR_FIRMWARE` and :data:`ORIGINAL_FIRMWARE` (the original UMIRobot
Arduino library's, modelled from its measured behaviour,
``docs/robot-facts.md#original-firmware-quirks``). Ours follows OUR
firmware's portable core, ``firmware/UMIRobot/umirobot_core.cpp``, and its
``loop()`` in ``UMIRobot.ino``; ``tests/test_firmware_core.py`` feeds the same
byte streams to the compiled C++ core and to this model and compares their
status lines loop by loop.

One loop (:meth:`FirmwareModel.loop`), in the firmware's order:

1. slew: every servo angle moves at most one degree toward its target,
   :math:`s_i \\leftarrow s_i + \\operatorname{clip}(c_i - s_i, -1, 1)`;
2. sample the inputs (potentiometer counts, digital pins);
3. parse the bytes received so far (ours: at most ``max_bytes_per_loop``;
   the original: one command, waiting inside ``parseInt`` for missing bytes);
   an accepted command becomes the new targets, clamped to +/-90 degrees, so
   it moves the servos from the next loop on;
4. print one status line of the angles of step 1 (``docs/robot-facts.md``).

Nothing here reads a clock: a caller runs :meth:`~FirmwareModel.loop` once per
loop period ``1 / FirmwareBehaviour.rate_hz`` (in real time, or stepped). The
original's parser counts its waits in those periods: while it waits, a call
of :meth:`~FirmwareModel.loop` is one more period of the same stalled loop and
prints nothing (``loop()`` returns the number of status lines printed).
What differs between firmwares is a :class:`FirmwareBehaviour` (status-line
format, loop rate, parser, receive buffer).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from umirobot_edu.arms.firmware.board import (
    ADC_MAX_COUNTS,
    FIRMWARE_RATE_HZ,
    N_DIGITAL_INPUTS,
    N_POTENTIOMETERS,
    N_SERVOS,
    ORIGINAL_FIRMWARE_RATE_HZ,
)
from umirobot_edu.arms.firmware.parsers import CommandParser, LineCommandParser, OriginalCommandParser, clamp_degrees
from umirobot_edu.arms.protocol import VERSION_CURRENT, VERSION_OLD, Status, encode_status

__all__ = [
    "CommandParser", "LineCommandParser", "OriginalCommandParser", "FirmwareBehaviour",
    "OUR_FIRMWARE", "OUR_FIRMWARE_OLD_STATUS", "ORIGINAL_FIRMWARE", "FIRMWARES", "firmware_behaviour",
    "FirmwareModel", "clamp_degrees",
]


# -- what differs between firmwares --------------------------------------------------------
@dataclass(frozen=True)
class FirmwareBehaviour:
    """What one firmware does, for :class:`FirmwareModel`.

    Attributes
    ----------
    name : str
        For messages and descriptions.
    status_version : str
        The status-line format: ``"22.4"`` (``6 q0..q5 6 p0..p5 5 d0..d4 UMI``)
        or ``"21.4"`` (``q0..q5 p0..p5 UMI``).
    rate_hz : float
        Loops (status lines) per second on the board; the model itself has no
        clock, its callers pace it with this.
    make_parser : callable
        Returns a fresh :class:`CommandParser` (one per board start).
    max_bytes_per_loop : int or None
        Received bytes parsed per loop at most (the rest wait for the next
        loop); ``None``: no bound.
    rx_buffer_bytes : int or None
        Bytes the receive buffer holds; bytes arriving when it is full are
        lost (counted in ``FirmwareModel.lost_bytes``). ``None``: not modelled.
    """

    name: str
    status_version: str
    rate_hz: float
    make_parser: Callable[[], CommandParser]
    max_bytes_per_loop: int | None
    rx_buffer_bytes: int | None = None

    def __post_init__(self) -> None:
        if self.status_version not in (VERSION_CURRENT, VERSION_OLD):
            raise ValueError(
                f"status_version must be {VERSION_CURRENT!r} or {VERSION_OLD!r}, got {self.status_version!r}"
            )
        if not np.isfinite(self.rate_hz) or self.rate_hz <= 0:
            raise ValueError(f"rate_hz must be a positive number of loops per second, got {self.rate_hz!r}")
        for field_name in ("max_bytes_per_loop", "rx_buffer_bytes"):
            value = getattr(self, field_name)
            if value is not None and value < 1:
                raise ValueError(f"{field_name} must be >= 1 or None, got {value!r}")


#: Our firmware (``firmware/UMIRobot``): 22.4.x status lines, our line parser, at most 160
#: bytes parsed per loop (``kMaxBytesPerLoop`` in ``UMIRobot.ino``).
OUR_FIRMWARE = FirmwareBehaviour(
    name="umirobot-edu firmware",
    status_version=VERSION_CURRENT,
    rate_hz=FIRMWARE_RATE_HZ,
    make_parser=LineCommandParser,
    max_bytes_per_loop=160,
)
#: Our loop and parser printing the old 21.4.x status line (the serial driver reads both formats).
OUR_FIRMWARE_OLD_STATUS = replace(OUR_FIRMWARE, name="umirobot-edu firmware, 21.4.x status lines",
                                  status_version=VERSION_OLD)
#: The original UMIRobot firmware (Arduino library 22.4.x): ~75 loops a second, ``parseInt`` with
#: its 1 s timeout per number, 16-bit ``int``s, and the UNO core's 64-byte receive ring buffer, which
#: holds 63 bytes (one slot tells full from empty) -- ``docs/robot-facts.md#original-firmware-quirks``.
ORIGINAL_FIRMWARE = FirmwareBehaviour(
    name="original UMIRobot firmware (22.4.x)",
    status_version=VERSION_CURRENT,
    rate_hz=ORIGINAL_FIRMWARE_RATE_HZ,
    make_parser=OriginalCommandParser,
    max_bytes_per_loop=None,
    rx_buffer_bytes=63,
)
#: The firmwares by the names ``connect("sim", firmware=...)`` takes.
FIRMWARES: dict[str, FirmwareBehaviour] = {"ours": OUR_FIRMWARE, "original": ORIGINAL_FIRMWARE}


def firmware_behaviour(firmware: str | FirmwareBehaviour) -> FirmwareBehaviour:
    """The :class:`FirmwareBehaviour` named ``firmware`` (``"ours"`` or ``"original"``), or ``firmware`` itself."""
    if isinstance(firmware, FirmwareBehaviour):
        return firmware
    if isinstance(firmware, str) and firmware in FIRMWARES:
        return FIRMWARES[firmware]
    raise ValueError(f"firmware must be one of {sorted(FIRMWARES)} (or a FirmwareBehaviour), got {firmware!r}")


# -- the model ----------------------------------------------------------------------------------
class FirmwareModel:
    """The firmware's state and loop, in its integer units (degrees, ADC counts).

    Not thread-safe: a caller with threads holds its own lock around every call.

    Parameters
    ----------
    behaviour : FirmwareBehaviour
        Which firmware; :data:`OUR_FIRMWARE` by default.
    pot_counts : array_like of 6 int, optional
        The potentiometer pins' levels in ADC counts (0..1023); default mid-scale.
    digital : array_like of 5 int, optional
        The digital input pins, 1 = open (pull-up), 0 = closed; default all 1.

    Examples
    --------
    >>> fw = FirmwareModel()
    >>> fw.receive(b"3 0 0 0 0 -2\\n")
    >>> fw.loop()                 # one loop, one status line
    1
    >>> fw.angles                 # the command was parsed after this loop's slew step
    (0, 0, 0, 0, 0, 0)
    >>> fw.loop(2), fw.angles
    (2, (2, 0, 0, 0, 0, -2))
    >>> original = FirmwareModel(ORIGINAL_FIRMWARE)
    >>> original.receive(b"10 20\\n")   # a short line: parseInt waits 1 s for each missing number
    >>> original.loop(3 * 75), original.stalled
    (0, True)
    >>> fw.status_line()
    b'6 2 0 0 0 0 -2 6 512 512 512 512 512 512 5 1 1 1 1 1 UMI\\r\\n'
    """

    def __init__(self, behaviour: FirmwareBehaviour = OUR_FIRMWARE, pot_counts=None, digital=None) -> None:
        if not isinstance(behaviour, FirmwareBehaviour):
            raise TypeError(f"behaviour must be a FirmwareBehaviour, got {type(behaviour).__name__}")
        self.behaviour = behaviour
        self._parser = behaviour.make_parser()
        self._angles = [0] * N_SERVOS  # servos start centred
        self._targets = [0] * N_SERVOS
        mid = int(np.rint(ADC_MAX_COUNTS / 2))  # 512: every pot at mid-travel
        self._pins_pots = _check_counts([mid] * N_POTENTIOMETERS if pot_counts is None else pot_counts)
        self._pins_digital = _check_digital([1] * N_DIGITAL_INPUTS if digital is None else digital)
        # what the last loop sampled (before the first loop: the pins)
        self._pots, self._digital = self._pins_pots, self._pins_digital
        self._received = bytearray()
        self._stalled = False
        #: loops completed, i.e. status lines printed
        self.loops = 0
        #: loop periods run (``loop()`` calls): more than ``loops`` when the original stalled
        self.ticks = 0
        #: commands applied since start
        self.accepted_commands = 0
        #: received bytes lost because the receive buffer was full
        self.lost_bytes = 0

    # -- the pins -----------------------------------------------------------------------------
    def set_potentiometer_counts(self, counts) -> None:
        """Set the six potentiometer pins (ADC counts 0..1023); sampled by the next loop."""
        self._pins_pots = _check_counts(counts)

    def set_potentiometer_count(self, index: int, count: int) -> None:
        """Set one potentiometer pin (index 0..5, i.e. A0..A5) to ``count`` ADC counts."""
        values = list(self._pins_pots)
        values[_check_index(index, N_POTENTIOMETERS, "potentiometer")] = count
        self._pins_pots = _check_counts(values)

    def set_digital_inputs(self, values) -> None:
        """Set the five digital input pins, 1 = open, 0 = closed; sampled by the next loop."""
        self._pins_digital = _check_digital(values)

    def set_digital_input(self, index: int, value: int) -> None:
        """Set one digital input pin (index 0..4) to 1 (open) or 0 (closed)."""
        values = list(self._pins_digital)
        values[_check_index(index, N_DIGITAL_INPUTS, "digital input")] = value
        self._pins_digital = _check_digital(values)

    # -- host -> board ----------------------------------------------------------------------------
    def receive(self, data: bytes) -> None:
        """Bytes arriving on the UART; the next loops parse them.

        With ``behaviour.rx_buffer_bytes`` set (the original firmware), bytes
        beyond the buffer's room are lost, as on the UNO: a host that sends
        one command per status line never fills it, a burst does.
        """
        data = bytes(data)
        room = self.behaviour.rx_buffer_bytes
        if room is not None:
            keep = max(0, room - len(self._received))
            self.lost_bytes += max(0, len(data) - keep)
            data = data[:keep]
        self._received += data

    def apply_command(self, degrees) -> None:
        """What an accepted command does: six targets, each clamped to +/-90 degrees.

        For a simulation that skips the bytes: the targets take effect at the
        next loop's slew (on a board, a command arriving during a loop's delay
        is parsed after the next loop's slew, one loop later).
        """
        values = np.asarray(degrees).reshape(-1)
        if values.shape != (N_SERVOS,) or values.dtype.kind not in "iu":
            raise ValueError(f"a command is {N_SERVOS} integer servo degrees, got {degrees!r}")
        self._targets = [clamp_degrees(v) for v in values.tolist()]
        self.accepted_commands += 1

    # -- the loop ------------------------------------------------------------------------------------
    def loop(self, n: int = 1) -> int:
        """Run ``n`` loop periods: slew, sample the inputs, parse, print.

        Returns the number of status lines printed: ``n`` for our firmware;
        fewer for the original while its parser waits for bytes (a stalled
        loop resumes its parse in the next period, and prints when it ends).
        """
        printed = 0
        period_s = 1.0 / self.behaviour.rate_hz
        for _ in range(int(n)):
            self.ticks += 1
            if not self._stalled:
                self._angles = [a + (t > a) - (t < a) for a, t in zip(self._angles, self._targets)]
                self._pots, self._digital = self._pins_pots, self._pins_digital
            commands, done = self._parser.parse_loop(self._received, self.behaviour.max_bytes_per_loop, period_s)
            for targets in commands:
                self._targets = list(targets)
                self.accepted_commands += 1
            self._stalled = not done
            if done:
                self.loops += 1
                printed += 1
        return printed

    @property
    def stalled(self) -> bool:
        """The last loop period ended inside a parse waiting for bytes (no status line printed)."""
        return self._stalled

    def status(self) -> Status:
        """The last loop's status: slewed angles, sampled counts and inputs, in the behaviour's format."""
        return Status(tuple(self._angles), self._pots, self._digital, self.behaviour.status_version)

    def status_line(self) -> bytes:
        """The status line the last loop printed (CRLF-terminated bytes)."""
        return encode_status(self.status())

    # -- reading the state ------------------------------------------------------------------------------
    @property
    def angles(self) -> tuple[int, ...]:
        """The six slewed servo angles (degrees), what the servos are driven to."""
        return tuple(self._angles)

    @property
    def targets(self) -> tuple[int, ...]:
        """The six targets (degrees) of the last accepted command."""
        return tuple(self._targets)

    @property
    def pot_counts(self) -> tuple[int, ...]:
        """The potentiometer counts the last loop sampled."""
        return self._pots

    @property
    def digital(self) -> tuple[int, ...]:
        """The digital inputs the last loop sampled."""
        return self._digital

    @property
    def dropped_lines(self) -> int:
        """Lines the parser threw away as malformed."""
        return self._parser.dropped_lines

    @property
    def pending_bytes(self) -> int:
        """Received bytes not parsed yet."""
        return len(self._received)

    def __repr__(self) -> str:
        return f"FirmwareModel({self.behaviour.name!r}, loops={self.loops}, angles={list(self._angles)})"


def _check_index(index: int, n: int, what: str) -> int:
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < n:
        raise ValueError(f"{what} index must be an integer 0..{n - 1}, got {index!r}")
    return int(index)


def _check_counts(counts) -> tuple[int, ...]:
    if type(counts) in (list, tuple) and len(counts) == N_POTENTIOMETERS \
            and all(type(v) is int and 0 <= v <= ADC_MAX_COUNTS for v in counts):
        return tuple(counts)  # plain ints, checked without NumPy: the simulated board's per-step path
    values = np.asarray(counts).reshape(-1)
    if values.shape != (N_POTENTIOMETERS,) or values.dtype.kind not in "iu" \
            or np.any(values < 0) or np.any(values > ADC_MAX_COUNTS):
        raise ValueError(
            f"potentiometer levels must be {N_POTENTIOMETERS} integer ADC counts 0..{ADC_MAX_COUNTS}, got {counts!r}"
        )
    return tuple(int(v) for v in values)


def _check_digital(values) -> tuple[int, ...]:
    arr = np.asarray(values).reshape(-1)
    if arr.shape != (N_DIGITAL_INPUTS,) or arr.dtype.kind not in "biu" or not np.isin(arr, (0, 1)).all():
        raise ValueError(
            f"digital inputs must be {N_DIGITAL_INPUTS} values, each 0 (closed) or 1 (open), got {values!r}"
        )
    return tuple(int(v) for v in arr)
