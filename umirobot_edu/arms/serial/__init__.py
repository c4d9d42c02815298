"""The arm on a USB serial line: the driver, its link, the pacing rule, the ports and their errors.

:class:`~umirobot_edu.arms.serial.driver.SerialArm` is the driver (``connect("/dev/ttyACM0")``);
:mod:`.link` owns the port and its reconnection, :mod:`.pacing` what is sent when,
:mod:`.ports` and :mod:`.usb_identity` find the kit among the computer's ports,
:mod:`.errors` says what went wrong in words a student can act on.

Nothing is imported here, so importing one module of the family costs only that module.
"""
