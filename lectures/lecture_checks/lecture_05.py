"""Lecture 05 (CAD for grippers): the exercises' references and likely mistakes.

The STL layout is the format's (80-byte header, a uint32 count, 50 bytes per
triangle); g = 9.81 m/s^2 and 1 kgf cm = 9.81/100 N m as in the lecture.
"""
from __future__ import annotations

from typing import Callable

from umirobot_edu.course.selfcheck import Exercise, Mistake

__all__ = ["EXERCISES", "EXAMPLE_INPUTS", "largest_payload_g"]

G = 9.81
KGF_CM = G / 100
TRIANGLES = 24                       # exercise 1: two cubes of 12 triangles
MASS_KG, LEVER_M = 0.060, 0.20       # exercise 2: the gripper and its lever arm


def _stl_size(triangles: int, header: int = 80, count: int = 4, record: int = 50) -> int:
    return header + count + record * triangles


def largest_payload_g(shoulder_worst: Callable[[int], float], limit_nm: float, most_g: int = 1000) -> int:
    """The largest whole payload p (g) with ``shoulder_worst(p) <= limit_nm`` (bisection: the worst torque grows with p)."""
    if shoulder_worst(0) > limit_nm:
        return -1
    lo, hi = 0, most_g
    if shoulder_worst(hi) <= limit_nm:
        return hi
    while hi - lo > 1:                # shoulder_worst(lo) <= limit < shoulder_worst(hi)
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if shoulder_worst(mid) <= limit_nm else (lo, mid)
    return lo


def _tau_nm() -> float:
    return MASS_KG * G * LEVER_M


EXERCISES = (
    Exercise(
        id="05.1", title="size of a 24-triangle binary STL",
        reference=lambda: _stl_size(TRIANGLES), rtol=0, atol=0.5,
        mistakes=(
            Mistake("no header", lambda ref: _stl_size(TRIANGLES, header=0),
                    "Count the 80-byte header at the start of the file too."),
            Mistake("no count", lambda ref: _stl_size(TRIANGLES, count=0),
                    "After the header comes the triangle count, a 4-byte uint32: count it."),
            Mistake("no attribute", lambda ref: _stl_size(TRIANGLES, record=48),
                    "Each triangle record ends with 2 bytes of 'attribute': a record is 12 floats plus those."),
            Mistake("one cube", lambda ref: _stl_size(TRIANGLES // 2),
                    "Two cubes: the file holds the triangles of both."),
        ),
        hint="header + count + (bytes per triangle) x (number of triangles); see the table in section 2.",
    ),
    Exercise(
        id="05.2", title="shoulder torque of the 60 g gripper [N m]",
        reference=_tau_nm,
        mistakes=(
            Mistake("grams as kilograms", lambda ref: 1000 * ref, "The mass is 60 g = 0.060 kg: convert grams to kilograms."),
            Mistake("forgot g", lambda ref: ref / G, "Torque is force times lever arm: the force is m g, not m."),
            Mistake("centimetres", lambda ref: 100 * ref, "The lever arm is 0.20 m; you used it in centimetres."),
        ),
        hint="tau = m g r, in kg, m/s^2 and m.",
    ),
    Exercise(
        id="05.2b", title="the same in kgf cm",
        reference=lambda: _tau_nm() / KGF_CM,
        mistakes=(
            Mistake("still N m", lambda ref: ref * KGF_CM, "That is the torque in N m; divide by the N m of one kgf cm."),
            Mistake("multiplied", lambda ref: ref * KGF_CM ** 2,
                    "Convert the other way: kgf cm = (N m) / (9.81 / 100)."),
            Mistake("kgf m", lambda ref: ref / 100, "1 kgf cm is 9.81 N times 0.01 m: that is kgf m, not kgf cm."),
        ),
        hint="1 kgf cm = 9.81 N x 0.01 m; divide the N m by that.",
    ),
    Exercise(
        id="05.3", title="largest payload within a third of the shoulder's stall torque",
        reference=lambda shoulder_worst, stall_nm: largest_payload_g(shoulder_worst, stall_nm / 3),
        rtol=0, atol=0.5,
        mistakes=(
            Mistake("half of stall", lambda ref, shoulder_worst, stall_nm: largest_payload_g(shoulder_worst, stall_nm / 2),
                    "The budget is a third of the stall torque, not half of it."),
            Mistake("the stall torque", lambda ref, shoulder_worst, stall_nm: largest_payload_g(shoulder_worst, stall_nm),
                    "That is the payload at stall; stay within a third of it."),
            Mistake("one gram over", lambda ref, shoulder_worst, stall_nm: ref + 1,
                    "With that payload the worst case is already above a third of stall: the largest that stays within."),
        ),
        hint="Try payloads p and keep the largest for which the shoulder's worst |torque| stays <= stall / 3.",
    ),
)

EXAMPLE_INPUTS = {"05.3": {"shoulder_worst": lambda p: 0.15 + 0.0024 * p, "stall_nm": 9.4 * KGF_CM}}
