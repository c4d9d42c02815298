"""Finding the same board again after a replug, and naming the program that holds a port.

A replugged UNO may come back under another name (``/dev/ttyACM0`` becomes
``/dev/ttyACM1``, ``COM3`` becomes ``COM5``). What stays is its USB identity
from :func:`serial.tools.list_ports.comports`: vendor and product id and, on
genuine boards, a serial number. Clone boards with a CH340 chip report no
serial number; for them the USB location (which hub port it sits in) stands
in, so the same board in the same socket is found. When several ports match,
nothing is guessed: the error lists them.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from serial.tools import list_ports

from umirobot_edu.arms.base import ArmError

__all__ = ["UsbIdentity", "identity_of", "find_same_board", "port_holders"]


@dataclass(frozen=True)
class UsbIdentity:
    """What identifies one USB serial board across a replug.

    Attributes
    ----------
    device : str
        The name it had when it was opened.
    vid, pid : int
        USB vendor and product id.
    serial_number : str or None
        The chip's serial number (``None`` on CH340 clones).
    location : str or None
        The USB path (``"1-1.2:1.0"``), used when there is no serial number.
    """

    device: str
    vid: int
    pid: int
    serial_number: str | None
    location: str | None

    def describe(self) -> str:
        """``"USB 2341:0043 serial 8573..."`` or ``"USB 1a86:7523 at location 1-1.2"``, for messages."""
        where = f"serial {self.serial_number}" if self.serial_number else f"at USB location {self.location}"
        return f"USB {self.vid:04x}:{self.pid:04x} {where}"

    def matches(self, port) -> bool:
        """Whether a ``list_ports`` entry is this board."""
        if (port.vid, port.pid) != (self.vid, self.pid):
            return False
        if self.serial_number:
            return port.serial_number == self.serial_number
        return self.location is not None and port.location == self.location


def _same_device(a: str, b: str) -> bool:
    try:
        return os.path.realpath(a) == os.path.realpath(b)
    except (OSError, ValueError):
        return a == b


def identity_of(device: str) -> UsbIdentity | None:
    """The USB identity of the port ``device`` (a path or ``COM3``), ``None`` if it is not a USB port."""
    try:
        ports = list_ports.comports()
    except Exception:  # listing must never stop an arm from opening
        return None
    for p in ports:
        if p.vid is not None and (p.device == device or _same_device(p.device, device)):
            return UsbIdentity(p.device, p.vid, p.pid, p.serial_number or None, p.location or None)
    return None


def find_same_board(identity: UsbIdentity, prefer: str | None = None) -> str:
    """The device name the board of ``identity`` has now (``prefer`` if that name still leads to it).

    Raises
    ------
    ArmError
        If no port, or more than one, matches (never a guess).
    """
    matches = [p for p in list_ports.comports() if identity.matches(p)]
    if len(matches) == 1:
        found = matches[0].device
        return prefer if prefer is not None and _same_device(prefer, found) else found
    if not matches:
        raise ArmError(
            f"the board ({identity.describe()}, was {identity.device}) is not plugged in. "
            "Plug it back in (the same USB socket, for a clone board), then call arm.reconnect() again."
        )
    names = ", ".join(sorted(p.device for p in matches))
    raise ArmError(
        f"several ports match the board ({identity.describe()}): {names}. Not guessing: "
        "call arm.reconnect(port=...) with the one to use."
    )


def port_holders(device: str) -> list[str]:
    """Other processes that have ``device`` open, as ``"python3 (pid 1234)"`` (Linux; else ``[]``).

    Reads ``/proc/*/fd``; processes of other users are not visible.
    """
    proc = Path("/proc")
    if not proc.is_dir():
        return []
    try:
        target = os.path.realpath(device)
    except (OSError, ValueError):
        return []
    holders = []
    for entry in proc.iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            fds = list((entry / "fd").iterdir())
        except OSError:
            continue
        for fd in fds:
            try:
                if os.readlink(fd) == target:
                    name = (entry / "comm").read_text().strip() or "?"
                    holders.append(f"{name} (pid {entry.name})")
                    break
            except OSError:
                continue
    return holders
