"""Finding the arm: the computer's serial ports, and which of them look like an Arduino UNO.

>>> from umirobot_edu.arms.serial.ports import find_unos
>>> find_unos()          # doctest: +SKIP
['/dev/ttyACM0']
"""
from __future__ import annotations

import sys
from dataclasses import dataclass

from serial.tools import list_ports

__all__ = ["SerialPortInfo", "list_serial_ports", "find_unos", "port_hint", "port_names", "GUIDE"]

#: the page that says, for Linux, macOS and Windows, how the arm's port is named and found
GUIDE = "docs/serial-ports.md"

# USB vendor ids of UNOs and their usual clones' USB-serial chips
_UNO_VENDORS = {
    0x2341: "Arduino",
    0x2A03: "Arduino (arduino.org)",
    0x1A86: "CH340 clone",
    0x0403: "FTDI clone",
}


@dataclass(frozen=True)
class SerialPortInfo:
    """One serial port as :func:`serial.tools.list_ports.comports` describes it."""

    device: str
    description: str
    vid: int | None
    pid: int | None
    manufacturer: str | None
    serial_number: str | None
    kind: str  # "Arduino", "CH340 clone", "FTDI clone", ... or "" if not an UNO suspect

    @property
    def likely_uno(self) -> bool:
        return bool(self.kind)


def list_serial_ports() -> list[SerialPortInfo]:
    """Every serial port of this computer (Linux, macOS, Windows), sorted by device name."""
    ports = []
    for p in list_ports.comports():
        ports.append(
            SerialPortInfo(
                device=p.device,
                description=p.description,
                vid=p.vid,
                pid=p.pid,
                manufacturer=p.manufacturer,
                serial_number=p.serial_number,
                kind=_UNO_VENDORS.get(p.vid, "") if p.vid is not None else "",
            )
        )
    return sorted(ports, key=lambda p: p.device)


def find_unos() -> list[str]:
    """Device names of the ports that look like an Arduino UNO, genuine boards first.

    Genuine Arduino boards (USB vendor 0x2341, 0x2A03) come before the usual
    clones' USB-serial chips (CH340 0x1A86, FTDI 0x0403).
    """
    order = list(_UNO_VENDORS)
    unos = [p for p in list_serial_ports() if p.likely_uno]
    unos.sort(key=lambda p: (order.index(p.vid), p.device))
    return [p.device for p in unos]


def port_hint() -> str:
    """A hint naming the ports that look like an UNO, to append to an error message ("" if none can be listed)."""
    try:
        unos = find_unos()
    except Exception:  # listing ports must never hide the real error
        return ""
    if unos:
        return f" Ports that look like an Arduino: {', '.join(unos)}."
    names = port_names()
    return (f" No Arduino-like USB port is visible.{' ' + names if names else ''} "
            f"umirobot_edu.arms.serial.ports.list_serial_ports() lists every port; {GUIDE} says more.")


def port_names(platform: str | None = None) -> str:
    """One sentence: the names this system (``sys.platform`` by default) gives a genuine UNO and a CH340 clone.

    Linux, macOS (``darwin``) and Windows (``win32``); ``""`` for any other system.
    """
    platform = sys.platform if platform is None else platform
    if platform == "darwin":
        return ("On macOS a genuine UNO is /dev/cu.usbmodem..., a CH340 clone /dev/cu.usbserial-... "
                "(macOS's own driver) or /dev/cu.wchusbserial... (WCH's driver, which older macOS "
                "versions need); use the cu. device, not the tty. one.")
    if platform == "win32":
        return ("On Windows the arm is a COM port (COM3, COM4, ...): Device Manager lists it under "
                "Ports (COM & LPT); a CH340 clone listed under Other devices needs WCH's CH340 driver.")
    if platform.startswith("linux"):
        return ("On Linux a genuine UNO is /dev/ttyACM0 (ttyACM1, ...), a CH340 clone /dev/ttyUSB0 "
                "(ttyUSB1, ...); opening one needs membership of its group (dialout on Debian and Ubuntu; "
                "ls -l names it).")
    return ""
