"""The command parsers of the two UMIRobot firmwares, for :mod:`umirobot_edu.arms.firmware.model`.

* :class:`LineCommandParser`: OUR firmware's (``firmware/UMIRobot/umirobot_core.cpp``):
  whole lines, a malformed one dropped whole, never waits.
* :class:`OriginalCommandParser`: the ORIGINAL UMIRobot firmware's (Arduino library
  22.4.x), written here from its measured behaviour (``docs/robot-facts.md#original-firmware-quirks``),
  not from its code: six calls of Arduino's ``Stream::parseInt`` (each waiting up to
  1 s for a byte), then one non-blocking read that must return ``'\\n'``.

A parser runs inside one firmware loop through :meth:`CommandParser.parse_loop`:
it takes bytes from the receive buffer and says which commands it accepted and
whether the loop got to its status line (the original's loop waits inside
``parseInt``: a stall prints no status line).
"""
from __future__ import annotations

from abc import ABC, abstractmethod

from umirobot_edu.arms.firmware.board import N_SERVOS, SERVO_LIMIT_DEG

__all__ = ["CommandParser", "LineCommandParser", "OriginalCommandParser", "clamp_degrees", "PARSE_INT_TIMEOUT_S"]

#: Arduino's ``Stream`` timeout: how long ``parseInt`` waits for each byte (the original never changes it).
PARSE_INT_TIMEOUT_S = 1.0


def clamp_degrees(value: int) -> int:
    """The firmware's clamp of one servo command to ``[-90, 90]`` degrees."""
    return max(-SERVO_LIMIT_DEG, min(SERVO_LIMIT_DEG, int(value)))


class CommandParser(ABC):
    """A firmware's command parser: bytes in, accepted commands out."""

    #: lines thrown away as malformed since construction (diagnostics, tests)
    dropped_lines: int = 0

    @abstractmethod
    def reset(self) -> None:
        """Forget a partially received command."""

    @abstractmethod
    def parse_loop(self, rx: bytearray, limit: int | None, period_s: float) -> tuple[list[tuple[int, ...]], bool]:
        """The parse step of one firmware loop.

        Parameters
        ----------
        rx : bytearray
            The receive buffer; the parser removes the bytes it reads.
        limit : int or None
            Bytes this loop may read at most (``None``: no bound).
        period_s : float
            The loop's length in seconds (a waiting parser counts its wait in these).

        Returns
        -------
        commands : list of tuple of 6 int
            The clamped targets of every command accepted, oldest first.
        done : bool
            The parse step finished and the loop prints its status line;
            ``False``: the firmware is still waiting for bytes (stalled).
        """


class LineCommandParser(CommandParser):
    """Our firmware's parser (``umirobot::CommandParser`` in ``umirobot_core.cpp``).

    A line is applied when it holds exactly six integers (optional ``+``/``-``
    sign, at most 5 digits) separated by blanks (spaces or tabs), ends in LF
    (a CR before it is allowed) and is at most 48 bytes long before the LF.
    Anything else (a float, five or seven numbers, letters, an over-long line)
    is dropped whole and counted in ``dropped_lines``; the next line starts
    clean. Empty lines (``\\n``, ``\\r\\n``) are ignored, not counted. It never
    waits: the bytes not yet received wait for the next loop.
    """

    #: bytes of a line kept before its LF (a line of six "-90" with single spaces is 23)
    MAX_LINE_BYTES = 48
    #: digits of one number ("00090" is 90, "123456" is malformed)
    MAX_DIGITS = 5

    def __init__(self) -> None:
        self._line = bytearray()
        self._overflowed = False
        self.dropped_lines = 0

    def reset(self) -> None:
        self._line.clear()
        self._overflowed = False

    def parse_loop(self, rx: bytearray, limit: int | None, period_s: float) -> tuple[list[tuple[int, ...]], bool]:
        take = len(rx) if limit is None else min(limit, len(rx))
        chunk = bytes(rx[:take])
        del rx[:take]
        commands = [t for t in map(self.feed, chunk) if t is not None]
        return commands, True

    def feed(self, byte: int) -> tuple[int, ...] | None:
        """Take one received byte; the six clamped targets when it completes a command, else ``None``."""
        if byte != 0x0A:
            if self._overflowed:
                return None  # skip the rest of an over-long line
            if len(self._line) >= self.MAX_LINE_BYTES:
                self._overflowed = True
                return None
            self._line.append(byte)
            return None
        targets = None
        if self._overflowed:
            self.dropped_lines += 1
        elif self._line and self._line != b"\r":
            targets = self._parse(bytes(self._line))
            if targets is None:
                self.dropped_lines += 1
        self.reset()
        return targets

    @classmethod
    def _parse(cls, line: bytes) -> tuple[int, ...] | None:
        if line.endswith(b"\r"):  # CRLF line ending
            line = line[:-1]
        # the C++ walks the bytes; splitting on blanks gives the same tokens
        tokens = line.replace(b"\t", b" ").split(b" ")
        values = []
        for token in tokens:
            if not token:
                continue  # runs of blanks
            if len(values) == N_SERVOS:
                return None  # a seventh number (or junk)
            digits = token[1:] if token[:1] in (b"+", b"-") else token
            if not digits or len(digits) > cls.MAX_DIGITS or not all(0x30 <= b <= 0x39 for b in digits):
                return None  # "-", "x", "1.5", "3x", "123456", "1\r2"
            value = int(digits)
            values.append(clamp_degrees(-value if token[:1] == b"-" else value))
        return tuple(values) if len(values) == N_SERVOS else None


def _int16(value: int) -> int:
    """C's conversion of a ``long`` to the UNO's 16-bit ``int``: keep the low 16 bits, two's complement."""
    value &= 0xFFFF
    return value - 0x10000 if value >= 0x8000 else value


def _int32(value: int) -> int:
    """The 32-bit ``long`` that ``parseInt`` accumulates in (it overflows silently too)."""
    value &= 0xFFFFFFFF
    return value - 0x100000000 if value >= 0x80000000 else value


class OriginalCommandParser(CommandParser):
    """The original firmware's parser, modelled from its measured behaviour.

    In a loop where the receive buffer is not empty it calls ``parseInt`` six
    times, then reads one byte (without waiting) and applies the six values,
    each wrapped to 16 bits and clamped to +/-90, only if that byte is ``'\\n'``.
    ``parseInt`` skips every byte that is not a digit or ``-``, then takes
    digits; it waits up to ``timeout_s`` for each byte it looks at, and a
    timeout ends the number (0 if no digit came). Hence
    (``docs/robot-facts.md#original-firmware-quirks``):

    * ``1 2 3 4 5\\n`` stalls the loop one timeout (the sixth number), ``10 20\\n``
      four; neither is applied;
    * CRLF or a trailing space leaves one byte that is not ``'\\n'``: not
      applied, and the ``'\\n'`` left behind starts a parse of six timeouts;
    * ``1.5 2.5 ...`` is read as integers split at the dots;
    * a parse that started in the middle of a command (after a receive-buffer
      overflow, or a stray short line) stays out of step with the lines for
      as long as a full command follows each one.
    """

    #: what a ``parseInt`` call is doing: skipping to a number, or inside its digits
    _SKIP, _DIGITS = "skip", "digits"

    def __init__(self, timeout_s: float = PARSE_INT_TIMEOUT_S) -> None:
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be a positive number of seconds, got {timeout_s!r}")
        self.timeout_s = float(timeout_s)
        self.dropped_lines = 0
        self.reset()

    def reset(self) -> None:
        self._active = False  # a parse (six parseInt calls and one read) is in progress
        self._values: list[int] = []
        self._phase = self._SKIP
        self._negative = False
        self._number = 0
        self._waited_s = 0.0

    @property
    def stalled(self) -> bool:
        """A parse is waiting for bytes (the loop prints nothing meanwhile)."""
        return self._active

    def parse_loop(self, rx: bytearray, limit: int | None, period_s: float) -> tuple[list[tuple[int, ...]], bool]:
        if not self._active:
            if not rx:
                return [], True  # `if (Serial.available() > 0)` is false: no parse this loop
            self.reset()
            self._active = True
        else:
            self._waited_s += period_s  # one more loop's length spent waiting inside parseInt
        while True:
            if len(self._values) == N_SERVOS:
                return self._finish(rx), True
            if rx:
                self._waited_s = 0.0  # each byte has its own timeout
                self._take(rx)
            elif self._waited_s >= self.timeout_s - 1e-9:
                self._waited_s = 0.0  # this parseInt times out: it returns what it has
                self._end_number()
            else:
                return [], False

    def _take(self, rx: bytearray) -> None:
        byte = rx[0]
        is_digit = 0x30 <= byte <= 0x39
        if self._phase == self._SKIP:
            del rx[0]
            if byte == 0x2D:  # '-'
                self._negative, self._phase = True, self._DIGITS
            elif is_digit:
                self._number, self._phase = byte - 0x30, self._DIGITS
            return
        if is_digit:
            del rx[0]
            self._number = _int32(self._number * 10 + byte - 0x30)
        else:
            self._end_number()  # the byte after the digits stays in the buffer (it was only peeked at)

    def _end_number(self) -> None:
        value = -self._number if self._negative else self._number
        self._values.append(clamp_degrees(_int16(_int32(value))))
        self._phase, self._negative, self._number = self._SKIP, False, 0

    def _finish(self, rx: bytearray) -> list[tuple[int, ...]]:
        values = tuple(self._values)
        terminator = rx.pop(0) if rx else -1  # Serial.read(): -1 when nothing is there, never waits
        self.reset()
        if terminator == 0x0A:
            return [values]
        self.dropped_lines += 1
        return []
