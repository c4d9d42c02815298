"""Lecture 08 (DH and forward kinematics): the exercises' references and likely mistakes.

Standard (distal) DH, ``A_i = Rz(theta_i + q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``, rows 0..4 as
the code counts them (the paper's row i is our row i - 1; docs/robot-facts.md#joint-numbering).
The table top is ``umirobot_edu.maths.description.TABLE_TOP_Z_M`` below the base origin.

With only q1 moving the flange's height is ``z = d0 + a1 cos q1 - d3 sin q1``
= ``d0 + R cos(q1 + phi)``, ``R = hypot(a1, d3)``, ``phi = atan2(d3, a1)``: exercises 3 and 4
have closed forms.
"""
from __future__ import annotations

import math

import numpy as np

from umirobot_edu.course.selfcheck import Exercise, Mistake
from umirobot_edu.maths.description import TABLE_TOP_Z_M
from umirobot_edu.maths.umirobot import UMIROBOT_DH, UMIROBOT_PAPER_DH

__all__ = ["EXERCISES", "dh", "shoulder_height", "shoulder_angle_at"]

D0, A1, D3 = float(UMIROBOT_DH.d[0]), float(UMIROBOT_DH.a[1]), float(UMIROBOT_DH.d[3])
D0_PAPER = float(UMIROBOT_PAPER_DH.d[0])
THETA1, ALPHA1 = float(UMIROBOT_DH.theta[1]), float(UMIROBOT_DH.alpha[1])


def _rz(p: float) -> np.ndarray:
    c, s = math.cos(p), math.sin(p)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _rx(p: float) -> np.ndarray:
    c, s = math.cos(p), math.sin(p)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _t(x: float = 0.0, z: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[0, 3], T[2, 3] = x, z
    return T


def dh(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """Standard DH: ``Rz(theta) Tz(d) Tx(a) Rx(alpha)``."""
    return _rz(theta) @ _t(z=d) @ _t(x=a) @ _rx(alpha)


def shoulder_height(q1: float, d0: float = D0) -> float:
    """Flange z in the base frame with every joint at 0 but q1."""
    return d0 + A1 * math.cos(q1) - D3 * math.sin(q1)


def shoulder_angle_at(z: float, d0: float = D0) -> float:
    """The q1 (radians, within +/- pi/2) at which the flange is at height ``z`` (others at 0)."""
    R, phi = math.hypot(A1, D3), math.atan2(D3, A1)
    return math.acos((z - d0) / R) - phi


HIGHEST_ABOVE_TABLE = D0 + math.hypot(A1, D3) - TABLE_TOP_Z_M

EXERCISES = (
    Exercise(
        id="08.1", title="flange z of the paper's table at q = 0",
        reference=lambda: D0_PAPER + A1, by_hand=True, quantity="length_m",
        mistakes=(
            Mistake("the working table", lambda ref: D0 + A1,
                    "That is the working code's table (robot.dh); use the paper's, paper.dh, whose d_0 dropped a zero."),
            Mistake("above the table", lambda ref: ref - TABLE_TOP_Z_M,
                    "That is the height above the table top; the exercise asks for z in the base frame."),
            Mistake("forgot the upper arm", lambda ref: D0_PAPER,
                    "At q = 0 the upper arm (a_1, row 1) stands vertical: add its length to d_0."),
        ),
        hint="At q = 0 the upper arm is vertical and the forearm horizontal: z = d_0 + a_1 with the paper's d_0.",
    ),
    Exercise(
        id="08.2", title="A_1 at q1 = 0",
        reference=lambda: dh(THETA1, 0.0, A1, ALPHA1), by_hand=True,
        mistakes=(
            Mistake("forgot the offset", lambda ref: dh(0.0, 0.0, A1, ALPHA1),
                    "The joint angle is theta_1 + q_1: row 1 has the offset theta_1 = -pi/2, so Rz is not the identity."),
            Mistake("offset sign", lambda ref: dh(-THETA1, 0.0, A1, ALPHA1),
                    "Check the sign of the offset: theta_1 is -pi/2, a quarter turn clockwise about z."),
            Mistake("modified convention", lambda ref: _rx(ALPHA1) @ _t(x=A1) @ _rz(THETA1),
                    "That is the modified (proximal) order Rx Tx Rz Tz; the course uses standard DH, Rz Tz Tx Rx."),
            Mistake("a along the old x", lambda ref: _t(x=A1) @ _rz(THETA1) @ _rx(ALPHA1),
                    "Tx(a) slides along the new x, after Rz has turned it: the translation is Rz applied to (a, 0, 0)."),
            Mistake("transposed", lambda ref: ref.T,
                    "Transposed: the translation goes in the last column, and the bottom row is [0, 0, 0, 1]."),
        ),
        hint="Multiply Rz(theta_1) Tz(0) Tx(a_1) Rx(alpha_1) with theta_1 = -pi/2, alpha_1 = pi; or read the "
             "closed form of A_i in part 1.",
    ),
    Exercise(
        id="08.3", title="highest flange above the table moving only q1",
        reference=lambda: HIGHEST_ABOVE_TABLE, by_hand=True, quantity="length_m",
        mistakes=(
            Mistake("base frame", lambda ref: ref + TABLE_TOP_Z_M,
                    "That is z in the base frame; the table top is TABLE_TOP_Z_M below the base origin."),
            Mistake("links lined up", lambda ref: D0 + A1 + D3 - TABLE_TOP_Z_M,
                    "Upper arm and forearm are at right angles at q2 = 0, so they never line up: the most they add "
                    "is hypot(a_1, d_3), not a_1 + d_3."),
            Mistake("at q1 = 0", lambda ref: D0 + A1 - TABLE_TOP_Z_M,
                    "That is the height at q1 = 0; leaning the shoulder back (q1 < 0) raises the forearm."),
        ),
        hint="z = d_0 + a_1 cos q1 - d_3 sin q1 with only q1 moving: maximise it over the limits, then add the "
             "table's depth below the base origin.",
    ),
    Exercise(
        id="08.4", title="shoulder angle at which the flange reaches the table",
        reference=lambda: math.degrees(shoulder_angle_at(TABLE_TOP_Z_M)),
        rtol=1e-3, atol=0.05,   # degrees: a grid or a bisection to a twentieth of a degree
        by_hand=True, quantity="angle_deg",
        mistakes=(
            Mistake("the base origin", lambda ref: math.degrees(shoulder_angle_at(0.0)),
                    "That is where the flange reaches z = 0, the base origin; the table top is lower, at TABLE_TOP_Z_M."),
            Mistake("negated", lambda ref: -ref,
                    "Leaning back raises the flange: at q1 = 0 a positive q1 lowers it (dz/dq1 = -d_3)."),
            Mistake("the paper's table", lambda ref: math.degrees(shoulder_angle_at(TABLE_TOP_Z_M, D0_PAPER)),
                    "That is with the paper's d_0; use the working table (robot)."),
        ),
        hint="Solve d_0 + a_1 cos q1 - d_3 sin q1 = TABLE_TOP_Z_M for q1 in the limits (a grid of robot.fkine, "
             "or R cos(q1 + phi)).",
    ),
)
