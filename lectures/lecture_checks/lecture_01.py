"""Lecture 01 (welcome and the kit): the exercises' references and likely mistakes.

Exercise 1 has a closed form: with every joint at 0 but q2 the flange's height is
``z = d0 + a1 + d3 sin q2`` (lecture 08's FK; DH rows counted from 0). Exercises 2 and 3
run the simulated arm and the control panel as the lecture does: one degree per
firmware cycle at ``FIRMWARE_RATE_HZ`` (docs/robot-facts.md#firmware-loop-and-line-rate).
"""
from __future__ import annotations

import math

import numpy as np

from umirobot_edu.course.selfcheck import Exercise, Mistake
from umirobot_edu.maths.description import TABLE_TOP_Z_M
from umirobot_edu.maths.umirobot import UMIROBOT_DH

__all__ = ["EXERCISES", "elbow_for_height", "arrival_time_s", "base_after_stop_deg"]

D0, A1, D3 = float(UMIROBOT_DH.d[0]), float(UMIROBOT_DH.a[1]), float(UMIROBOT_DH.d[3])
GOAL_DEG = (45, 30, -20, 0, 10)


def elbow_for_height(z_m: float = 0.15) -> float:
    """The q2 (radians) that puts the flange at height ``z_m`` in the base frame, the other joints at 0."""
    return math.asin((z_m - D0 - A1) / D3)


def arrival_time_s(goal_deg=GOAL_DEG) -> float:
    """Simulated time until every joint reached ``goal_deg`` from q = 0 (one degree per cycle)."""
    from umirobot_edu import connect

    with connect("sim", realtime=False) as arm:
        arm.set_targets(np.deg2rad(goal_deg))
        while not np.array_equal(arm.read().servo_degrees[:5], goal_deg):
            arm.stepping.step(1)
        return float(arm.read().time)


def base_after_stop_deg() -> int:
    """The base's angle after: command 60 degrees, 25 cycles, emergency stop, 50 more cycles."""
    from umirobot_edu import connect
    from umirobot_edu.ui.panel import ControlPanel

    panel = ControlPanel(connect("sim", realtime=False), refresh_hz=0)
    try:
        panel.set_joint_slider(0, 60)
        panel.arm.stepping.step(25)
        panel.emergency_stop()
        panel.arm.stepping.step(50)
        return int(panel.arm.read().servo_degrees[0])
    finally:
        panel.close()


def _rate_hz() -> float:
    from umirobot_edu.arms.firmware.board import FIRMWARE_RATE_HZ

    return FIRMWARE_RATE_HZ


EXERCISES = (
    Exercise(
        id="01.1", title="elbow angle for z = 0.15 m",
        reference=elbow_for_height, quantity="angle_rad",
        mistakes=(
            Mistake("degrees", lambda ref: math.degrees(ref), "The answer is asked in radians; that looks like degrees."),
            Mistake("above the table", lambda ref: elbow_for_height(0.15 + TABLE_TOP_Z_M),
                    "That puts the flange 0.15 m above the table top; the exercise asks for z = 0.15 m in the base frame."),
            Mistake("negated", lambda ref: -ref,
                    "With that sign the forearm points down: z grows with q2 (see the side view)."),
        ),
        hint="z = d_0 + a_1 + d_3 sin(q2) with the others at 0: solve for q2, or bisect robot.fkine(q).translation[2].",
    ),
    Exercise(
        id="01.2", title="time until every joint arrived",
        reference=arrival_time_s, quantity="time_s",
        rtol=1e-2, atol=0.006,   # seconds: one firmware cycle is 0.012 s
        mistakes=(
            Mistake("one after the other", lambda ref: sum(abs(g) for g in GOAL_DEG) / _rate_hz(),
                    "The servos move at the same time, not one after the other: only the longest move counts."),
            Mistake("cycles", lambda ref: ref * _rate_hz(),
                    "That is a number of firmware cycles; the question asks for seconds."),
            Mistake("milliseconds", lambda ref: 1000 * ref, "Give it in seconds, not milliseconds."),
        ),
        hint="Every servo moves one degree per cycle, all at once: how many cycles does the longest move take, "
             "at the firmware's cycle rate?",
    ),
    Exercise(
        id="01.3", title="base angle after the emergency stop",
        reference=base_after_stop_deg, quantity="angle_deg",
        rtol=0, atol=0,   # a whole number of degrees
        mistakes=(
            Mistake("kept going", lambda ref: 60,
                    "The emergency stop holds the arm where it is at that moment: the 60-degree target is dropped."),
            Mistake("moved after the stop", lambda ref: ref + 50,
                    "After the stop no command reaches the arm: it does not move in the 50 cycles."),
            Mistake("never moved", lambda ref: 0,
                    "The base moved before the stop, one degree per cycle: count those cycles."),
        ),
        hint="Count the degrees moved before the stop; after it the arm holds its angle.",
    ),
)
