"""The UMIRobot's board: the one definition of each of its constants.

An Arduino UNO (ATmega328P, 16 MHz) with the kit's shield (``docs/robot-facts.md``):
six hobby servos, six potentiometers and five digital inputs, a serial line to
the host. Everything in the arms layer (the firmware model, the simulated arm,
the serial driver, the emulator) and the tests' fakes take these numbers from
here; the joint limit in radians is a fact of the robot's description and comes
from :mod:`umirobot_edu.maths.description`.

>>> N_SERVOS, N_POTENTIOMETERS, N_DIGITAL_INPUTS, SERVO_LIMIT_DEG
(6, 6, 5, 90)
>>> pulse_width_us([-90, 0, 90]).tolist()
[544, 1472, 2400]
"""
from __future__ import annotations

import math

import numpy as np

from umirobot_edu.maths.description import GRIPPER_LIMIT_RAD, JOINT_LIMIT_RAD, N_JOINTS

__all__ = [
    "N_JOINTS", "N_SERVOS", "N_POTENTIOMETERS", "N_DIGITAL_INPUTS", "GRIPPER_INDEX",
    "SERVO_LIMIT_DEG", "JOINT_LIMIT_RAD", "GRIPPER_LIMIT_RAD",
    "ADC_MAX_COUNTS", "ADC_REFERENCE_V", "BAUDRATE",
    "FIRMWARE_RATE_HZ", "ORIGINAL_FIRMWARE_RATE_HZ", "FIRMWARE_LOOP_DELAY_S",
    "SERVO_PINS", "POTENTIOMETER_PINS", "DIGITAL_INPUT_PINS",
    "SERVO_WRITE_OFFSET_DEG", "PULSE_MIN_US", "PULSE_MAX_US", "pulse_width_us",
    "GRIPPER_OPEN_RAD", "GRIPPER_CLOSED_RAD",
]

# -- what is on the board ------------------------------------------------------------
#: Five joints plus the gripper (servo index 5).
N_SERVOS = N_JOINTS + 1
#: The gripper's index among the servos (commands, status lines).
GRIPPER_INDEX = N_JOINTS
#: One potentiometer per servo (the master device), on A0..A5.
N_POTENTIOMETERS = 6
#: Buttons or switches with pull-ups.
N_DIGITAL_INPUTS = 5

#: The firmware clamps every servo command to +/- this many degrees (joint angle == servo angle).
SERVO_LIMIT_DEG = 90

# -- analog inputs: 10-bit ADC against the 5 V supply ---------------------------------------
ADC_MAX_COUNTS = 1023
ADC_REFERENCE_V = 5.0

# -- the serial line ------------------------------------------------------------------------
#: 8N1, no handshake, for every UMIRobot firmware (ours and the original).
BAUDRATE = 115200

# -- the firmware loop ------------------------------------------------------------------------
#: The ``delay()`` at the end of every loop of both firmwares.
FIRMWARE_LOOP_DELAY_S = 0.010
#: Status lines (firmware loops) per second of OUR firmware (``firmware/UMIRobot``), measured in
#: the emulated UNO (simavr): ~84, i.e. the 10 ms delay plus ~1.9 ms of the loop's own work.
FIRMWARE_RATE_HZ = 84.0
#: The original UMIRobot firmware (22.4.x) measured the same way: ~75 lines a second. A kit's
#: rate is probably 75-85 (not measured).
ORIGINAL_FIRMWARE_RATE_HZ = 75.0

# -- pins (Arduino numbering) -------------------------------------------------------------------
#: Servo i's signal pin; index 5 is the gripper.
SERVO_PINS: tuple[int, ...] = (3, 5, 6, 9, 10, 11)
POTENTIOMETER_PINS: tuple[str, ...] = ("A0", "A1", "A2", "A3", "A4", "A5")
#: Digital inputs with ``INPUT_PULLUP`` (1 = open, 0 = closed to ground).
DIGITAL_INPUT_PINS: tuple[int, ...] = (2, 4, 7, 8, 12)

# -- servo pulses ---------------------------------------------------------------------------------
#: A command of c degrees is ``Servo.write(c + 90)``: Servo angle 0..180.
SERVO_WRITE_OFFSET_DEG = 90
#: Servo.h's default pulse range: angle 0 -> 544 us, angle 180 -> 2400 us.
PULSE_MIN_US = 544
PULSE_MAX_US = 2400


def pulse_width_us(degrees) -> np.ndarray:
    """The pulse width our firmware sends for servo commands, in whole microseconds.

    ``w = 544 + round((2400 - 544) * (c + 90) / 180)`` after clamping ``c`` to
    +/-90, in the firmware's integer arithmetic (``umirobot_core.cpp``).

    Parameters
    ----------
    degrees : int or array_like of int
        Servo commands in degrees.

    Returns
    -------
    ndarray of int
        The widths, same shape as ``degrees``.
    """
    c = np.clip(np.asarray(degrees, dtype=np.int64), -SERVO_LIMIT_DEG, SERVO_LIMIT_DEG)
    span = PULSE_MAX_US - PULSE_MIN_US
    # + 90 rounds the division by 180 to the nearest microsecond, as the firmware does
    return PULSE_MIN_US + (span * (c + SERVO_WRITE_OFFSET_DEG) + 90) // 180


# -- the gripper -----------------------------------------------------------------------------------
#: Servo 5's (the gripper's) convention here (the viewer draws it so): a larger angle opens the fingers wider.
#: A kit whose gripper linkage is mirrored inverts the gripper channel instead.
GRIPPER_OPEN_RAD = math.radians(75.0)
GRIPPER_CLOSED_RAD = math.radians(-75.0)
