"""The UMIRobot wire protocol as pure functions: no port, no I/O, no threads.

The serial driver uses these, and so can tests and lectures, on plain strings.

Board -> host, one status line per firmware loop (~84 a second, ``board.FIRMWARE_RATE_HZ``), every
value followed by one space, CRLF::

    22.4.x:  "6 q0 q1 q2 q3 q4 q5 6 p0 p1 p2 p3 p4 p5 5 d0 d1 d2 d3 d4 UMI\\r\\n"
    21.4.x:  "q0 q1 q2 q3 q4 q5 p0 p1 p2 p3 p4 p5 UMI\\r\\n"

``q`` are the firmware's commanded (slewed) servo angles in integer degrees
-90..90, ``p`` the raw 10-bit potentiometer reads 0..1023, ``d`` the five
digital inputs with pull-ups (1 = open). The old format has no digital
inputs; they are reported as all 1 (open).

Host -> board: six signed integer degrees, single spaces, LF only, no
trailing space::

    "qd0 qd1 qd2 qd3 qd4 qd5\\n"

The original firmware applies a command only if the byte after the sixth
integer is ``'\\n'``, so anything else (a float, a trailing space, CRLF)
would be dropped or misread; :func:`encode_command` makes only exact lines.
"""
from __future__ import annotations

import math
import numbers
import re
from dataclasses import dataclass

from umirobot_edu.arms.firmware.board import (
    ADC_MAX_COUNTS,
    BAUDRATE,  # noqa: F401  (part of the protocol; defined in board.py)
    N_DIGITAL_INPUTS,
    N_POTENTIOMETERS,
    N_SERVOS,
    SERVO_LIMIT_DEG,
)

VERSION_CURRENT = "22.4"
VERSION_OLD = "21.4"
TERMINATOR = "UMI"
#: A 22.4.x status line is at most ~90 bytes; anything much longer is garbage.
MAX_LINE_BYTES = 256

_INT = re.compile(r"-?[0-9]{1,6}", re.ASCII)
_N_TOKENS_CURRENT = 3 + N_SERVOS + N_POTENTIOMETERS + N_DIGITAL_INPUTS + 1  # 21
_N_TOKENS_OLD = N_SERVOS + N_POTENTIOMETERS + 1  # 13


class ProtocolError(ValueError):
    """A line that is not valid UMIRobot protocol."""


@dataclass(frozen=True)
class Status:
    """One decoded status line.

    Attributes
    ----------
    servo_degrees : tuple of 6 int
        Commanded, slewed servo angles in degrees (-90..90); index 5 is the
        gripper. ``np.asarray`` gives a (6,) int array.
    pot_counts : tuple of 6 int
        Raw potentiometer reads, 0..1023.
    digital : tuple of 5 int
        Digital inputs, 1 = open (pull-up), 0 = closed; all 1 for 21.4.x.
    version : str
        ``"22.4"`` or ``"21.4"``: which format the line was in.
    """

    servo_degrees: tuple[int, ...]
    pot_counts: tuple[int, ...]
    digital: tuple[int, ...] = (1,) * N_DIGITAL_INPUTS
    version: str = VERSION_CURRENT


# -- host -> board ---------------------------------------------------------------
def _as_degree(value, index: int) -> int:
    """One servo command as a Python int, or a ValueError saying what is wrong."""
    if isinstance(value, (bool, str, bytes)) or not isinstance(value, numbers.Real):
        raise ValueError(f"servo command {index} must be an integer number of degrees, got {value!r}")
    if not isinstance(value, numbers.Integral):
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"servo command {index} must be a finite integer number of degrees, got {value!r}")
        if not v.is_integer():
            raise ValueError(
                f"servo command {index} must be an integer number of degrees, got {value!r} "
                "(round it first; the firmware only understands integers)"
            )
    deg = int(value)
    if not -SERVO_LIMIT_DEG <= deg <= SERVO_LIMIT_DEG:
        raise ValueError(
            f"servo command {index} is {deg} degrees, outside -{SERVO_LIMIT_DEG}..{SERVO_LIMIT_DEG}"
        )
    return deg


def encode_command(degrees) -> bytes:
    """Encode six servo targets as one command line, ``b"qd0 qd1 qd2 qd3 qd4 qd5\\n"``.

    Parameters
    ----------
    degrees : sequence of 6 integers
        Servo targets in degrees, each within -90..90 (index 5 = gripper).
        Integral floats such as ``3.0`` are accepted; ``3.5``, NaN, infinities,
        booleans and strings are not.

    Raises
    ------
    ValueError
        If there are not six values, or one is not an integer in -90..90.
    """
    try:
        values = list(degrees)
    except TypeError:
        raise ValueError(f"a command needs six servo degrees, got {degrees!r}") from None
    if len(values) != N_SERVOS:
        raise ValueError(f"a command needs exactly {N_SERVOS} servo degrees, got {len(values)}: {values!r}")
    ints = [_as_degree(v, i) for i, v in enumerate(values)]
    return (" ".join(str(d) for d in ints) + "\n").encode("ascii")


def decode_command(line: bytes | str) -> tuple[int, ...]:
    """Decode a command line (the board's side), the inverse of :func:`encode_command`.

    Accepts exactly six signed integers separated by single spaces, with an
    optional LF (or CRLF) at the end. Values are returned as sent, not
    clamped (clamping to +/-90 is the firmware's job).

    Raises
    ------
    ProtocolError
        If the line is anything else.
    """
    text = _as_text(line)
    body = text[:-2] if text.endswith("\r\n") else text[:-1] if text.endswith("\n") else text
    tokens = body.split(" ")
    if len(tokens) != N_SERVOS or not all(_INT.fullmatch(t) for t in tokens):
        raise ProtocolError(
            f"not a command: expected six integers separated by single spaces, got {_show(line)}"
        )
    return tuple(int(t) for t in tokens)


# -- board -> host ---------------------------------------------------------------
def encode_status(status: Status) -> bytes:
    """The status line a firmware of ``status.version`` sends for ``status`` (CRLF-terminated)."""
    q, p, d = status.servo_degrees, status.pot_counts, status.digital
    if status.version == VERSION_CURRENT:
        values = [N_SERVOS, *q, N_POTENTIOMETERS, *p, N_DIGITAL_INPUTS, *d]
    elif status.version == VERSION_OLD:
        values = [*q, *p]
    else:
        raise ValueError(f"unknown status version {status.version!r}; expected '22.4' or '21.4'")
    return ("".join(f"{int(v)} " for v in values) + TERMINATOR + "\r\n").encode("ascii")


def decode_status(line: bytes | str) -> Status:
    """Decode one status line of the 22.4.x or the 21.4.x firmware.

    Parameters
    ----------
    line : bytes or str
        One line, with or without its ``\\r\\n``.

    Returns
    -------
    Status

    Raises
    ------
    ProtocolError
        If the line is not a complete status line of either format, or a value
        is out of range (angles -90..90, counts 0..1023, digital 0/1).
    """
    tokens = _as_text(line).rstrip("\r\n").split()
    if not tokens or tokens[-1] != TERMINATOR:
        raise ProtocolError(f"not a UMIRobot status line (no final 'UMI'): {_show(line)}; {_EXPECTED}")
    if len(tokens) == _N_TOKENS_CURRENT:
        counts = _ints(tokens[:-1], line)
        groups = []
        i = 0
        for expected in (N_SERVOS, N_POTENTIOMETERS, N_DIGITAL_INPUTS):
            if counts[i] != expected:
                raise ProtocolError(
                    f"status line announces {counts[i]} values where {expected} were expected: {_show(line)}"
                )
            groups.append(tuple(counts[i + 1 : i + 1 + expected]))
            i += 1 + expected
        q, p, d = groups
        version = VERSION_CURRENT
    elif len(tokens) == _N_TOKENS_OLD:
        values = _ints(tokens[:-1], line)
        q, p, d = tuple(values[:N_SERVOS]), tuple(values[N_SERVOS:]), (1,) * N_DIGITAL_INPUTS
        version = VERSION_OLD
    else:
        raise ProtocolError(f"status line has {len(tokens)} fields: {_show(line)}; {_EXPECTED}")
    _check_range(q, -SERVO_LIMIT_DEG, SERVO_LIMIT_DEG, "servo angle", line)
    _check_range(p, 0, ADC_MAX_COUNTS, "potentiometer count", line)
    _check_range(d, 0, 1, "digital input", line)
    return Status(q, p, d, version)


_EXPECTED = (
    "expected '6 q0..q5 6 p0..p5 5 d0..d4 UMI' (firmware 22.4.x) or 'q0..q5 p0..p5 UMI' (21.4.x)"
)


def _ints(tokens: list[str], line) -> list[int]:
    for t in tokens:
        if not _INT.fullmatch(t):
            raise ProtocolError(f"status line field {t!r} is not an integer: {_show(line)}")
    return [int(t) for t in tokens]


def _check_range(values, low: int, high: int, what: str, line) -> None:
    for v in values:
        if not low <= v <= high:
            raise ProtocolError(f"{what} {v} outside {low}..{high} in status line {_show(line)}")


def _as_text(line: bytes | str) -> str:
    if isinstance(line, (bytes, bytearray, memoryview)):
        try:
            return bytes(line).decode("ascii")
        except UnicodeDecodeError:
            raise ProtocolError(f"line contains non-ASCII bytes: {_show(line)}") from None
    if isinstance(line, str):
        if not line.isascii():
            raise ProtocolError(f"line contains non-ASCII characters: {_show(line)}")
        return line
    raise TypeError(f"a protocol line must be bytes or str, got {type(line).__name__}")


def _show(line, limit: int = 80) -> str:
    """A short printable form of a (possibly garbage) line for error messages."""
    r = repr(bytes(line) if isinstance(line, (bytearray, memoryview)) else line)
    return r if len(r) <= limit else r[: limit - 3] + "..."


# -- splitting a byte stream into lines ------------------------------------------------
class LineSplitter:
    """Cut a serial byte stream into lines, tolerating boot garbage and partial lines.

    Bytes arrive in arbitrary chunks; :meth:`feed` returns the complete lines
    seen so far (without ``\\n`` and a trailing ``\\r``). Until the first
    ``\\n`` the splitter is *unsynchronised*: whatever precedes it (bootloader
    noise, or the tail of a line cut when the port was opened mid-stream) is
    dropped, because a truncated 22.4.x line can look like a valid 21.4.x one.
    A line longer than ``max_line`` bytes is dropped the same way.

    Parameters
    ----------
    max_line : int
        Longest line kept, in bytes.
    synced : bool
        ``True`` if the stream is known to start at a line boundary (a full
        capture), so the first line is kept.
    """

    def __init__(self, max_line: int = MAX_LINE_BYTES, synced: bool = False) -> None:
        self.max_line = int(max_line)
        self._synced = bool(synced)
        self._buffer = bytearray()
        #: bytes thrown away (before the first line break, or in over-long lines)
        self.dropped_bytes = 0

    def feed(self, data: bytes) -> list[bytes]:
        """Add received bytes; return the lines they completed."""
        self._buffer += data
        lines: list[bytes] = []
        while True:
            end = self._buffer.find(b"\n")
            if end < 0:
                break
            line = bytes(self._buffer[:end])
            del self._buffer[: end + 1]
            if not self._synced or len(line) > self.max_line:
                self.dropped_bytes += len(line) + 1
                self._synced = True
                continue
            lines.append(line[:-1] if line.endswith(b"\r") else line)
        if len(self._buffer) > self.max_line:
            # no line break in sight: garbage; resynchronise on the next one
            self.dropped_bytes += len(self._buffer)
            self._buffer.clear()
            self._synced = False
        return lines

    @property
    def pending(self) -> bytes:
        """Bytes received after the last line break (an incomplete line)."""
        return bytes(self._buffer)
