"""What stands between a share client and the arm: the port it sees, and the commands that pass.

:class:`GuardedPort` is the serial port as pyserial's RFC 2217
``PortManager`` sees it: the settings (baud rate, framing, DTR/RTS, break) are
the server's, so a client is told the real 115200 8N1 and cannot reset the
UNO (DTR resets it). :class:`CommandFilter` turns the client's data bytes
into complete, valid command lines; the rest never reaches the firmware.
"""
from __future__ import annotations

import serial

from .protocol import ProtocolError, decode_command, encode_command

__all__ = ["GuardedPort", "CommandFilter", "MAX_COMMAND_BYTES"]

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
