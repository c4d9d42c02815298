"""Lecture 13 (task-space teleoperation and the challenge): the exercises' references and likely mistakes.

The master's ranges are the lecture's (section 1); the firmware's loop rate and
its one degree per loop are the firmware's (docs/robot-facts.md,
``umirobot_edu.arms.firmware.board``).
"""
from __future__ import annotations

import math

import numpy as np

from umirobot_edu.arms.firmware.board import FIRMWARE_RATE_HZ, ORIGINAL_FIRMWARE_RATE_HZ
from umirobot_edu.course.selfcheck import Exercise, Mistake

__all__ = ["EXERCISES", "EXAMPLE_INPUTS", "RANGE_M", "KNOBS", "Q_EX4"]

#: the lecture's translation ranges rho (m) and the knob positions of exercise 1
RANGE_M = np.array([0.06, 0.08, 0.05])
KNOBS = np.array([0.75, 0.5, 0.2, 0.5, 0.5, 0.5])
#: exercise 2: the jump of a joint's target (degrees); exercise 3: speed (mm/s) and one-way delay (s)
JUMP_DEG = 30
#: exercise 4's recording (rad): its smallest margin is to a lower limit, so the upper margins alone are wrong
Q_EX4 = np.array([[0.1, -0.5, 1.2, 0.0, -1.4], [0.3, -0.6, 1.3, 0.1, -1.52], [0.2, -0.4, 1.45, 0.0, -1.3]])
SPEED_MM_S, DELAY_S = 40.0, 0.120


def _t_d(t_home, s) -> np.ndarray:
    return np.asarray(t_home, dtype=float) + np.asarray(s)[:3] * RANGE_M


def _margin(q) -> float:
    q = np.asarray(q, dtype=float)
    return float(np.min(np.minimum(q + math.pi / 2, math.pi / 2 - q)))


EXERCISES = (
    Exercise(
        id="13.1", title="desired translation t_d",
        reference=lambda t_home: _t_d(t_home, 2 * KNOBS - 1), by_hand=True, quantity="length_m",
        mistakes=(
            Mistake("z for s", lambda ref, t_home: _t_d(t_home, KNOBS),
                    "Use s = 2z - 1 (centred knobs ask for the home pose), not the knob position z itself."),
            Mistake("forgot the home", lambda ref, t_home: (2 * KNOBS[:3] - 1) * RANGE_M,
                    "That is the offset only: add the home translation t_home."),
            Mistake("half the range", lambda ref, t_home: _t_d(t_home, KNOBS - 0.5),
                    "s = 2z - 1 runs from -1 to 1: you used z - 1/2, half the offset."),
        ),
        hint="t_d = t_home + s * rho element by element, with s = 2z - 1 for the first three knobs.",
    ),
    Exercise(
        id="13.2", title=f"slew time for {JUMP_DEG} degrees",
        reference=lambda: JUMP_DEG / FIRMWARE_RATE_HZ, by_hand=True, quantity="time_s",
        mistakes=(
            Mistake("loops, not seconds", lambda ref: float(JUMP_DEG),
                    "That is the number of loops (one degree each); divide by the loops per second."),
            Mistake("the original firmware's rate", lambda ref: JUMP_DEG / ORIGINAL_FIRMWARE_RATE_HZ,
                    "That is at the original firmware's loop rate; ours runs FIRMWARE_RATE_HZ loops a second."),
            Mistake("radians", lambda ref: math.radians(JUMP_DEG) / FIRMWARE_RATE_HZ,
                    "The firmware slews one degree (not one radian) per loop: count the jump in degrees."),
        ),
        hint="One degree per loop: the jump in degrees is a number of loops; divide by the loop rate.",
    ),
    Exercise(
        id="13.3", title="tracking error from the delay [mm]",
        reference=lambda: SPEED_MM_S * DELAY_S, by_hand=True, quantity="length_mm",
        mistakes=(
            Mistake("the round trip", lambda ref: 2 * ref,
                    "The commands are late by the one-way delay given; you doubled it (a round trip)."),
            Mistake("divided", lambda ref: SPEED_MM_S / DELAY_S,
                    "The distance behind is speed times delay, not speed divided by delay."),
        ),
        hint="While moving, the delayed arm is where the undelayed one was a delay ago: distance = speed x delay.",
    ),
    Exercise(
        id="13.4", title="smallest joint-limit margin",
        reference=lambda q=Q_EX4: _margin(q), quantity="angle_rad",
        mistakes=(
            Mistake("upper limits only", lambda ref, q=Q_EX4: float(np.min(math.pi / 2 - np.asarray(q))),
                    "A joint can be close to its lower limit too: take min(q - q_min, q_max - q)."),
            Mistake("the angle, not the margin", lambda ref, q=Q_EX4: float(np.max(np.abs(q))),
                    "That is the largest angle; the margin is how far it is from the limit pi/2."),
        ),
        hint="For every sample and joint take min(q - q_min, q_max - q), then the smallest of them all.",
    ),
)

EXAMPLE_INPUTS = {
    "13.1": {"t_home": np.array([0.165, 0.0, 0.0585])},
    "13.4": {"q": Q_EX4},
}
