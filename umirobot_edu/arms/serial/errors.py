"""The serial driver's error messages: what went wrong and what to do about it.

Each function builds the exception :class:`~umirobot_edu.arms.serial.driver.SerialArm`
raises, so the wording lives in one place and the driver stays about the link.
"""
from __future__ import annotations

from umirobot_edu.arms.base import ArmDisconnected, ArmError
from umirobot_edu.arms.serial.ports import port_hint
from umirobot_edu.arms.serial.usb_identity import port_holders

__all__ = ["open_failed", "no_first_line", "unplugged", "silent", "never_connected", "SHOWN_BYTES"]

#: Bytes of a failed start shown in its message.
SHOWN_BYTES = 120
_EBUSY = 16


def _holders(port: str, exc: BaseException) -> str:
    """Who holds the port, when opening failed because it is taken (an exclusive lock, or EBUSY)."""
    text = str(exc).lower()
    if "://" in port or not ("lock" in text or "busy" in text or getattr(exc, "errno", None) == _EBUSY):
        return ""
    holders = port_holders(port)
    who = ", ".join(holders) if holders else "another program (the Arduino IDE's serial monitor?)"
    return f". The port is in use by {who}: close the port there (or quit it) first."


def open_failed(port: str, exc: BaseException) -> ArmError:
    """The port could not be opened."""
    return ArmError(f"cannot open the serial port {port!r}: {exc}{_holders(port, exc)}{port_hint()}")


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
