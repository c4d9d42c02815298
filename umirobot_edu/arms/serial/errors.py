"""The serial driver's error messages: what went wrong and what to do about it.

Each function builds the exception :class:`~umirobot_edu.arms.serial.driver.SerialArm`
raises, so the wording lives in one place and the driver stays about the link.
"""
from __future__ import annotations

import errno
import sys

from umirobot_edu.arms.base import ArmDisconnected, ArmError
from umirobot_edu.arms.serial.ports import port_hint
from umirobot_edu.arms.serial.usb_identity import port_holders

__all__ = ["open_failed", "no_first_line", "unplugged", "silent", "never_connected", "SHOWN_BYTES"]

#: Bytes of a failed start shown in its message.
SHOWN_BYTES = 120
_EBUSY = 16
#: a Linux name (the lectures' example) given on macOS or Windows
_LINUX_NAMES = ("/dev/ttyACM", "/dev/ttyUSB")


def _holders(port: str, exc: BaseException) -> str:
    """Who holds the port, when opening failed because it is taken (an exclusive lock, or EBUSY)."""
    text = str(exc).lower()
    if "://" in port or not ("lock" in text or "busy" in text or getattr(exc, "errno", None) == _EBUSY):
        return ""
    holders = port_holders(port)
    who = ", ".join(holders) if holders else "another program (the Arduino IDE's serial monitor?)"
    return f". The port is in use by {who}: close the port there (or quit it) first."


def _system_advice(port: str, exc: BaseException) -> str:
    """What this system (``sys.platform``) makes of the failure: the group on Linux, the cu. device on macOS,
    one program at a time on Windows, and a Linux name given on another system."""
    if "://" in port:
        return ""
    text = str(exc).lower()
    if sys.platform.startswith("linux"):
        if getattr(exc, "errno", None) == errno.EACCES or "permission denied" in text:
            return (". You may not open it: add yourself to its group (dialout on Debian and Ubuntu): "
                    "sudo usermod -aG dialout $USER, then log out and in again.")
        return ""
    system = {"darwin": "macOS", "win32": "Windows"}.get(sys.platform)
    if system and port.startswith(_LINUX_NAMES):
        return f". {port} is a Linux name; on {system} the port has another one."
    if sys.platform == "darwin" and port.startswith("/dev/tty."):
        return f". On macOS open the cu. device, {'/dev/cu.' + port[len('/dev/tty.'):]!r}, not the tty. one."
    if sys.platform == "win32" and ("access is denied" in text or "permissionerror" in text):
        return (". On Windows a port is open in one program at a time: close the Arduino IDE's Serial "
                "Monitor (or the notebook, share or other program that has it open) first.")
    return ""


def open_failed(port: str, exc: BaseException) -> ArmError:
    """The port could not be opened."""
    advice = _holders(port, exc) or _system_advice(port, exc)  # one cause named, the likelier first
    return ArmError(f"cannot open the serial port {port!r}: {exc}{advice}{port_hint()}")


def no_first_line(port: str, waited_s: float, received: bytes, baudrate: int) -> ArmError:
    """The port opened but no status line came (no firmware, the wrong port, the wrong speed)."""
    shown = repr(received[:SHOWN_BYTES]) + ("..." if len(received) > SHOWN_BYTES else "")
    return ArmError(
        f"no UMIRobot status line from {port!r} within {waited_s:.1f} s "
        "(opening the port restarts the board, and its bootloader takes about 2 s) "
        f"(received {len(received)} bytes: {shown}). Is the UMIRobot firmware flashed, "
        f"and is this the arm's port (baud {baudrate})?{port_hint()}"
    )


def unplugged(port: str, exc: BaseException) -> ArmDisconnected:
    """The port failed under the reader: a pulled cable, a board that lost power."""
    return ArmDisconnected(
        f"lost the connection to the arm on {port!r} ({exc}). "
        "Check the USB cable and the power, then call arm.reconnect()."
    )


def not_reconnected(port: str, exc: BaseException) -> ArmDisconnected:
    """A reconnection failed: the port stays closed until the next one succeeds."""
    return ArmDisconnected(
        f"not connected to the arm on {port!r}: reconnecting failed ({exc}). "
        "Plug the board in, then call arm.reconnect() (or wait, with auto_reconnect=True)."
    )


def silent(port: str, age_s: float, timeout_s: float) -> ArmDisconnected:
    """No status line for longer than allowed."""
    return ArmDisconnected(
        f"no status line from the arm on {port!r} for {age_s:.1f} s "
        f"(timeout {timeout_s} s): the board stopped sending (the original firmware also "
        "stalls for up to 6 s on a malformed command). "
        "Check the cable and the power, then call arm.reconnect()."
    )


def never_connected(port: str) -> ArmDisconnected:
    """``read()`` after a failed reconnection."""
    return ArmDisconnected(
        f"no status line from the arm on {port!r} since the last (re)connection failed; call arm.reconnect()"
    )
