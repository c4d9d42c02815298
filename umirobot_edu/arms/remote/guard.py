"""What stands between a share client and the arm: the port it sees, and the commands that pass.

:class:`GuardedPort` is the serial port as pyserial's RFC 2217
``PortManager`` sees it: the settings (baud rate, framing, DTR/RTS, break) are
the server's, so a client is told the real 115200 8N1 and cannot reset the
UNO (DTR resets it). :class:`CommandFilter` turns the client's data bytes
into complete, valid command lines; the rest never reaches the firmware.
:class:`LatestCommand` sends them as the driver does: the latest one, once per
status line, so no client's burst reaches the firmware.
"""
from __future__ import annotations

import threading

import serial

from umirobot_edu.arms.protocol import ProtocolError, decode_command, encode_command
from umirobot_edu.arms.serial.pacing import CommandPacer

__all__ = ["GuardedPort", "CommandFilter", "LatestCommand", "MAX_COMMAND_BYTES"]

#: A command line is ~25 bytes; a longer run without '\n' is garbage.
MAX_COMMAND_BYTES = 64


class GuardedPort:
    """The real port, read-only for the RFC 2217 PortManager.

    Reads of the settings give the real values; writes of them are ignored,
    so the client is told 115200 8N1 whatever it asked (pyserial's client
    then refuses to open with another baud rate). Modem lines that a device
    cannot report (ptys) read as inactive instead of raising. Purges do
    nothing: the server drains the port itself.

    Parameters
    ----------
    port : serial.SerialBase
        The open port the share serves.
    """

    _SETTINGS = ("baudrate", "bytesize", "parity", "stopbits", "xonxoff", "rtscts", "dsrdtr",
                 "dtr", "rts", "break_condition")

    def __init__(self, port: serial.SerialBase) -> None:
        object.__setattr__(self, "port", port)

    def __getattr__(self, name: str):
        if name in ("cts", "dsr", "ri", "cd"):
            try:
                return bool(getattr(self.port, name))
            except (OSError, serial.SerialException, NotImplementedError, AttributeError):
                return False
        if name in self._SETTINGS:
            return getattr(self.port, name)
        raise AttributeError(f"the shared port does not show clients {name!r}")

    def __setattr__(self, name: str, value) -> None:
        if name in self._SETTINGS:
            return  # the client does not reconfigure or reset the arm
        raise AttributeError(f"the shared port does not let clients set {name!r}")

    def reset_input_buffer(self) -> None:
        pass

    def reset_output_buffer(self) -> None:
        pass


class CommandFilter:
    """Client data bytes -> complete, valid command lines (canonical encoding); the rest is dropped.

    A line is forwarded only when it is six integers within -90..90 ending in
    ``\\n``. The half line a vanished client leaves is forgotten with this
    object (one per client), so it cannot corrupt the next client's first command.

    Attributes
    ----------
    forwarded, dropped : int
        Lines passed on and lines (or over-long runs) dropped.
    """

    def __init__(self) -> None:
        self.buffer = bytearray()
        self.dropped = 0
        self.forwarded = 0

    def feed(self, data: bytes) -> list[bytes]:
        """The complete, valid command lines that ``data`` finishes."""
        out = []
        self.buffer += data
        while True:
            end = self.buffer.find(b"\n")
            if end < 0:
                break
            line = bytes(self.buffer[: end + 1])
            del self.buffer[: end + 1]
            try:
                out.append(encode_command(decode_command(line)))  # six ints, each -90..90
                self.forwarded += 1
            except (ProtocolError, ValueError):
                self.dropped += 1
        if len(self.buffer) > MAX_COMMAND_BYTES:
            self.buffer.clear()
            self.dropped += 1
        return out


class LatestCommand:
    """The command the share sends the arm next: the latest valid one a client gave.

    The driver's pacing rule (:class:`~umirobot_edu.arms.serial.pacing.CommandPacer`),
    applied for every client, whatever it sends: at most one command per status
    line, the latest, never two within ~11 ms. A burst from a client (another
    host program, a held-up script) would overflow the original firmware's
    64-byte receive buffer and put its parser out of step.

    Attributes
    ----------
    superseded : int
        Commands replaced by a newer one before a status line came to send them.

    Examples
    --------
    >>> box = LatestCommand()
    >>> box.offer(b"1 0 0 0 0 0"); box.offer(b"2 0 0 0 0 0")
    >>> box.take(now=0.0), box.superseded
    (b'2 0 0 0 0 0', 1)
    >>> box.take(now=0.0119) is None  # nothing new to send
    True
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._pending: bytes | None = None
        self._pacer = CommandPacer()
        self.superseded = 0

    def offer(self, line: bytes) -> None:
        """Make ``line`` (a checked command line) the one to send next; an unsent older one is dropped."""
        with self._lock:
            if self._pending is not None:
                self.superseded += 1
            self._pending = line

    def take(self, now: float) -> bytes | None:
        """At a status line received at ``now``: the command to write then, or ``None``."""
        with self._lock:
            line = self._pending
            if line is None or not self._pacer.may_write(now):
                return None
            self._pending = None
            self._pacer.wrote(now)
            return line
