"""Lecture 04 (master interfaces): the exercises' references and likely mistakes.

The correct map is the library's ``ChannelCalibration``; the original host
program's map (no ``- v_min``, no clamp) is the one quoted in docs/robot-facts.md.
"""
from __future__ import annotations

import math

from umirobot_edu.arms.base import counts_to_volts
from umirobot_edu.course.selfcheck import Exercise, Mistake

__all__ = ["EXERCISES"]

V_MIN_COUNTS, V_MAX_COUNTS, READING_COUNTS = 100, 900, 340   # the sweep and the reading of exercises 1-2
SPAN_COUNTS = V_MAX_COUNTS - V_MIN_COUNTS


def correct_deg(counts: float, inverted: bool = False) -> float:
    """The calibrated target (degrees) of ``counts`` for the 100..900 sweep onto -90..90 degrees."""
    from umirobot_edu.teleop.calibration import ChannelCalibration   # here: every lecture imports this file

    channel = ChannelCalibration(counts_to_volts(V_MIN_COUNTS), counts_to_volts(V_MAX_COUNTS), inverted=inverted)
    return math.degrees(float(channel.angle(counts_to_volts(counts))))


def original_deg(counts: float) -> float:
    """The original host program's target: ``q_min + v / (v_max - v_min) (q_max - q_min)``, unclamped."""
    return -90 + counts / SPAN_COUNTS * 180


def _low_pass(a: float, x: float, n: int) -> float:
    y = 0.0
    for _ in range(n):
        y += a * (x - y)
    return y


RADIANS = Mistake("radians", lambda ref: math.radians(ref), "The answer is asked in degrees; that looks like radians.")

EXERCISES = (
    Exercise(
        id="04.1", title="calibrated angle for 340 counts",
        reference=lambda: correct_deg(READING_COUNTS), quantity="angle_deg",
        mistakes=(
            RADIANS,
            Mistake("the original map", lambda ref: original_deg(READING_COUNTS),
                    "That is the original host program's map: subtract v_min before dividing by the span."),
            Mistake("divided by v_max", lambda ref: -90 + (READING_COUNTS - V_MIN_COUNTS) / V_MAX_COUNTS * 180,
                    "Divide by the span v_max - v_min, not by v_max."),
            Mistake("forgot q_min", lambda ref: (READING_COUNTS - V_MIN_COUNTS) / SPAN_COUNTS * 180,
                    "The joint range starts at q_min = -90 degrees: add q_min to f (q_max - q_min)."),
            Mistake("inverted", lambda ref: correct_deg(READING_COUNTS, inverted=True),
                    "That is the inverted channel's angle (or the sign is flipped): f = 0 at v_min gives q_min."),
        ),
        hint="f = (v - v_min)/(v_max - v_min), then q = q_min + f (q_max - q_min), in degrees.",
    ),
    Exercise(
        id="04.2a", title="original map for 340 counts",
        reference=lambda: original_deg(READING_COUNTS), quantity="angle_deg",
        mistakes=(
            RADIANS,
            Mistake("the correct map", lambda ref: correct_deg(READING_COUNTS),
                    "That is the correct map; the original host program did not subtract v_min."),
            Mistake("forgot q_min", lambda ref: READING_COUNTS / SPAN_COUNTS * 180,
                    "The original map adds q_min = -90 degrees too: q_min + v/(v_max - v_min) (q_max - q_min)."),
        ),
        hint="Use the reading itself, v = 340 counts, over the span v_max - v_min, then q_min + f (q_max - q_min).",
    ),
    Exercise(
        id="04.2b", title="offset of the original map",
        reference=lambda: original_deg(READING_COUNTS) - correct_deg(READING_COUNTS), quantity="angle_deg",
        up_to_sign=True,   # "by how many degrees": either order of the difference
        mistakes=(
            RADIANS,
            Mistake("a fraction", lambda ref: V_MIN_COUNTS / SPAN_COUNTS,
                    "That is the offset of the fraction f; multiply by the joint range (q_max - q_min) for degrees."),
            Mistake("divided by v_max", lambda ref: V_MIN_COUNTS / V_MAX_COUNTS * 180,
                    "The missing term is v_min/(v_max - v_min), over the span, not over v_max."),
        ),
        hint="The original fraction is the right one plus a constant: which one, in degrees?",
    ),
    Exercise(
        id="04.3", title="inverted and clamped",
        reference=lambda: correct_deg(950, inverted=True), quantity="angle_deg",
        mistakes=(
            RADIANS,
            Mistake("not clamped", lambda ref: -90 + (1 - (950 - V_MIN_COUNTS) / SPAN_COUNTS) * 180,
                    "Clamp f to [0, 1] first: the knob went past the end of its sweep."),
            Mistake("not inverted", lambda ref: correct_deg(950),
                    "The channel is inverted: use 1 - f."),
        ),
        hint="Clamp f to [0, 1], invert it (1 - f), then q = q_min + f (q_max - q_min).",
    ),
    Exercise(
        id="04.4", title="y_3 of the low-pass",
        reference=lambda: _low_pass(0.25, 8.0, 3),
        mistakes=(
            Mistake("one step short", lambda ref: _low_pass(0.25, 8.0, 2),
                    "That is y_2: apply the update three times, starting from y_0."),
            Mistake("one step too many", lambda ref: _low_pass(0.25, 8.0, 4),
                    "That is y_4: y_0 is the start, so three updates give y_3."),
            Mistake("a and 1 - a swapped", lambda ref: _low_pass(0.75, 8.0, 3),
                    "The new input is weighted by a, the old output by 1 - a: you swapped them."),
        ),
        hint="Apply y_k = y_(k-1) + a (x - y_(k-1)) three times, from y_0 = 0.",
    ),
)
