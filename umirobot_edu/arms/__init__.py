"""The arms layer: one :class:`Arm` interface and every backend behind it.

``connect()`` is the only place that knows every backend; everything above
this package is written against :class:`Arm` and its capabilities.
"""
from __future__ import annotations

from umirobot_edu.arms.base import Arm, ArmDisconnected, ArmError, ArmState

__all__ = ["Arm", "ArmDisconnected", "ArmError", "ArmState", "connect"]


def connect(target: str = "sim", **options) -> Arm:
    """Open an arm.

    Parameters
    ----------
    target : str
        ``"sim"`` for a :class:`~umirobot_edu.arms.sim.SimulatedArm`; ``"emulated"``
        for our firmware running on an emulated UNO (simavr); otherwise a
        serial device (``/dev/ttyACM0``, ``/dev/cu.usbmodem1101``, ``COM3``: see
        ``docs/serial-ports.md``) or a pyserial URL
        (``loop://``, ``socket://host:port``, ``rfc2217://host:port``) for the
        real arm's serial driver.
    **options
        Passed to the backend's constructor; ``token=...`` for an ``rfc2217://``
        share is the token ``umirobot-edu share`` printed (same as ``?token=...``
        in the URL).
    """
    if not isinstance(target, str) or not target:
        raise ValueError("connect() needs a target string such as 'sim', or the arm's serial port: "
                         "'/dev/ttyACM0' on Linux, '/dev/cu.usbmodem1101' on macOS, 'COM3' on Windows "
                         f"(docs/serial-ports.md); got {target!r}")
    if target == "sim":
        from umirobot_edu.arms.sim import SimulatedArm

        return SimulatedArm(**options)
    if target == "emulated":
        from umirobot_edu.arms.firmware.emulator import connect_emulated

        return connect_emulated(**options)
    if "token" in options:
        from umirobot_edu.arms.remote.token import with_token

        token = options.pop("token")
        if not target.startswith("rfc2217://"):
            raise ValueError(f"token= is for an 'rfc2217://HOST:PORT' share, not {target!r}")
        if token is not None:
            target = with_token(target, token)
    from umirobot_edu.arms.serial.driver import SerialArm

    return SerialArm(target, **options)
