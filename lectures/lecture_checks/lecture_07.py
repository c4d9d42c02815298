"""Lecture 07 (quaternions): the exercises' references and likely mistakes.

Quaternions are ``[w, x, y, z]``; a rotation by ``phi`` about the unit axis ``n`` is
``cos(phi/2) + sin(phi/2) n`` and ``r``, ``-r`` are the same rotation, so the quaternion
answers are checked up to sign. The references are written here from the formulas, not
with ``umirobot_edu.maths.quaternion``, so they check the library too.
"""
from __future__ import annotations

import math

import numpy as np

from umirobot_edu.course.selfcheck import Exercise, Mistake

__all__ = ["EXERCISES", "axis_angle", "product", "slerp", "R0_EX4", "R1_EX4", "S_EX4", "R_EX2", "AXIS_EX1"]

R_EX2 = (-0.6, 0.0, 0.8, 0.0)                              # exercise 2's quaternion [w, x, y, z]
R0_EX4 = (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0)        # exercise 4: 90 degrees about x
R1_EX4 = (-math.sqrt(0.5), 0.0, -math.sqrt(0.5), 0.0)      # ... and minus 90 degrees about y
S_EX4 = 0.25                                               # the interpolation parameter


def axis_angle(axis, angle_rad: float) -> np.ndarray:
    """``cos(phi/2) + sin(phi/2) n`` with ``n = axis / ||axis||``."""
    n = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.concatenate([[math.cos(angle_rad / 2)], math.sin(angle_rad / 2) * n])


def product(a, b) -> np.ndarray:
    """The Hamilton product ``a b`` in vector form."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return np.concatenate([[a[0] * b[0] - a[1:] @ b[1:]], a[0] * b[1:] + b[0] * a[1:] + np.cross(a[1:], b[1:])])


def slerp(r0, r1, s: float, shortest: bool = True) -> np.ndarray:
    """``sin((1-s) W)/sin W r0 + sin(s W)/sin W r1`` with ``cos W = r0 . r1`` (``r1`` flipped for the short way)."""
    r0, r1 = np.asarray(r0, dtype=float), np.asarray(r1, dtype=float)
    if shortest and r0 @ r1 < 0:
        r1 = -r1
    omega = math.acos(max(-1.0, min(1.0, float(r0 @ r1))))
    return (math.sin((1 - s) * omega) * r0 + math.sin(s * omega) * r1) / math.sin(omega)


def _shortest_angle_deg(r) -> float:
    w, v = r[0], np.linalg.norm(r[1:])
    return math.degrees(2 * math.atan2(v, abs(w)))


def _lerp(normalise: bool) -> np.ndarray:
    r0, r1 = np.asarray(R0_EX4), -np.asarray(R1_EX4)     # the short way
    h = (1 - S_EX4) * r0 + S_EX4 * r1
    return h / np.linalg.norm(h) if normalise else h


HALF_ANGLE = "Use half the angle: r = cos(phi/2) + sin(phi/2) n."
RADIANS = "The angle went in as degrees: math.cos and np.sin take radians."
X, Z = (1, 0, 0), (0, 0, 1)
QUARTER = math.pi / 2
#: exercise 1's axis: its entries differ, so an answer written [x, y, z, w] cannot pass as [w, x, y, z]
AXIS_EX1 = (1, 2, 2)

EXERCISES = (
    Exercise(
        id="07.1", title="quaternion of 120 degrees about (1, 2, 2)",
        reference=lambda: axis_angle(AXIS_EX1, math.radians(120)),
        up_to_sign=True, by_hand=True,
        mistakes=(
            Mistake("w last", lambda ref: np.roll(ref, -1),
                    "That is [x, y, z, w], the scalar last (SciPy's order): the course writes [w, x, y, z], "
                    "the scalar part first."),
            Mistake("forgot the half angle", lambda ref: axis_angle(AXIS_EX1, 2 * math.radians(120)), HALF_ANGLE),
            Mistake("axis not normalised", lambda ref: np.concatenate([[ref[0]], ref[1:] * np.linalg.norm(AXIS_EX1)]),
                    "Normalise the axis first: n = (1, 2, 2)/||(1, 2, 2)||, so that r is a unit quaternion."),
            Mistake("degrees for radians", lambda ref: np.concatenate(
                [[math.cos(60)], math.sin(60) * np.asarray(AXIS_EX1) / np.linalg.norm(AXIS_EX1)]), RADIANS),
        ),
        hint="r = cos(phi/2) + sin(phi/2) n with the unit axis n; the answer is [w, x, y, z] and has norm one.",
    ),
    Exercise(
        id="07.2", title="the shortest rotation angle of r = (-0.6, 0, 0.8, 0)",
        reference=lambda: _shortest_angle_deg(R_EX2), quantity="angle_deg",
        mistakes=(
            Mistake("the long way", lambda ref: 360 - ref,
                    "That is the angle of r itself, more than half a turn. -r is the same rotation: "
                    "give the angle of the shorter of the two (at most 180 degrees)."),
            Mistake("forgot the factor two", lambda ref: math.degrees(math.acos(R_EX2[0])),
                    "w = cos(phi/2): the angle is twice the arc cosine of w."),
            Mistake("half of the shortest", lambda ref: ref / 2,
                    "That is half of it: w = cos(phi/2), so phi is twice the arc cosine of |w|."),
        ),
        hint="phi = 2 atan2(||(x, y, z)||, w); r and -r are one rotation, so take the representative with w >= 0.",
    ),
    Exercise(
        id="07.3", title="90 degrees about the base's z, then 90 degrees about the base's x",
        reference=lambda: product(axis_angle(X, QUARTER), axis_angle(Z, QUARTER)),
        up_to_sign=True,
        mistakes=(
            Mistake("wrong order", lambda ref: product(axis_angle(Z, QUARTER), axis_angle(X, QUARTER)),
                    "That is r_z r_x: first about z, then about the NEW x axis. A second rotation about a fixed "
                    "(base) axis multiplies from the left."),
            Mistake("the inverse", lambda ref: ref * np.array([1, -1, -1, -1]),
                    "That is the conjugate, the inverse rotation: check the order and the signs of the axes."),
            Mistake("forgot the half angle", lambda ref: product(axis_angle(X, 2 * QUARTER), axis_angle(Z, 2 * QUARTER)),
                    HALF_ANGLE),
            Mistake("added", lambda ref: axis_angle(X, QUARTER) + axis_angle(Z, QUARTER),
                    "Rotations compose by the Hamilton product, not by adding quaternions."),
        ),
        hint="Write r_z and r_x from the axis-angle formula and multiply them; mind which one is on the left.",
    ),
    Exercise(
        id="07.4", title="slerp a quarter of the way from r0 to r1",
        reference=lambda: slerp(R0_EX4, R1_EX4, S_EX4),
        up_to_sign=True,
        mistakes=(
            Mistake("the long way", lambda ref: slerp(R0_EX4, R1_EX4, S_EX4, shortest=False),
                    "That interpolates the long way round: r0 . r1 < 0, so use -r1 (the same orientation) first."),
            Mistake("normalised lerp", lambda ref: _lerp(normalise=True),
                    "That is the normalised straight line (nlerp): close, but it does not turn at a constant rate. "
                    "Use the sines of (1 - s) W and s W."),
            Mistake("lerp", lambda ref: _lerp(normalise=False),
                    "That is the straight line between the quaternions: it is not a unit quaternion."),
            Mistake("s reversed", lambda ref: slerp(R0_EX4, R1_EX4, 1 - S_EX4),
                    "That is a quarter of the way from r1: at s = 0 slerp gives r0."),
        ),
        hint="slerp(r0, r1, s) = (sin((1 - s) W) r0 + sin(s W) r1)/sin W with cos W = r0 . r1, after making r0 . r1 >= 0.",
    ),
)
