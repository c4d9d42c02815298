"""Lecture 06 (rotations): the exercises' references and likely mistakes.

Elementary rotations act on column vectors (``R v``); Z-Y-X Euler angles are
``R = Rz(psi) Ry(theta) Rx(phi)``, as in the lecture.
"""
from __future__ import annotations

import math

import numpy as np

from umirobot_edu.course.selfcheck import Exercise, Mistake
from umirobot_edu.maths import quaternion as Q

__all__ = ["EXERCISES", "Rx", "Ry", "Rz", "euler_zyx"]

Q_EX3_DEG = (20, 30, -40, 10, 50)     # q0..q4 of exercise 3
HALF_TURN = math.pi / 2


def Rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def Ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def Rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def euler_zyx(R: np.ndarray) -> np.ndarray:
    """(psi, theta, phi) in radians with ``R = Rz(psi) Ry(theta) Rx(phi)``, -pi/2 <= theta <= pi/2."""
    return np.array([math.atan2(R[1, 0], R[0, 0]), -math.asin(np.clip(R[2, 0], -1, 1)), math.atan2(R[2, 1], R[2, 2])])


def _euler_xyz(R: np.ndarray) -> np.ndarray:
    # the other common convention, R = Rx(a) Ry(b) Rz(c)
    return np.array([math.atan2(-R[1, 2], R[2, 2]), math.asin(np.clip(R[0, 2], -1, 1)), math.atan2(-R[0, 1], R[0, 0])])


def _flange_rotation() -> np.ndarray:
    from umirobot_edu.maths.umirobot import UMIRobot

    return Q.to_rotation_matrix(UMIRobot().fkine(np.deg2rad(Q_EX3_DEG)).rotation)


def _axis_angle(R: np.ndarray) -> tuple[np.ndarray, float]:
    return Q.to_axis_angle(Q.from_rotation_matrix(R))


R_ZY = Rz(HALF_TURN) @ Ry(HALF_TURN)
DEGREES_NOT_RADIANS = "The answer is asked in degrees; that looks like radians."


def _yaw_at_lock() -> float:
    # at theta = 90 degrees, Rz(x) Ry(90) has R[0, 1] = -sin x and R[1, 1] = cos x
    R = Rz(math.radians(40)) @ Ry(HALF_TURN) @ Rx(math.radians(10))
    return math.degrees(math.atan2(-R[0, 1], R[1, 1]))


EXERCISES = (
    Exercise(
        id="06.1", title="Rz(90) Ry(90)",
        reference=lambda: R_ZY,
        mistakes=(
            Mistake("wrong order", lambda ref: Ry(HALF_TURN) @ Rz(HALF_TURN),
                    "That is Ry(90) Rz(90): rotations do not commute; keep Rz on the left."),
            Mistake("transposed", lambda ref: ref.T,
                    "That is the transpose (the inverse rotation): the new axes are the columns, not the rows."),
            Mistake("sign of Ry", lambda ref: Rz(HALF_TURN) @ Ry(-HALF_TURN),
                    "Check the signs in Ry: +sin in row 0, -sin in row 2 (the other way round from Rx and Rz)."),
        ),
        hint="Multiply the two matrices, or follow the axes: the columns of the product are where x, y, z go.",
    ),
    Exercise(
        id="06.2a", title="angle of Rz(90) Ry(90)",
        reference=lambda: math.degrees(_axis_angle(R_ZY)[1]), by_hand=True, quantity="angle_deg",
        mistakes=(
            Mistake("radians", lambda ref: math.radians(ref), DEGREES_NOT_RADIANS),
            Mistake("forgot the - 1", lambda ref: math.degrees(math.acos(np.trace(R_ZY) / 2)),
                    "cos(angle) = (trace - 1)/2: the - 1 is missing."),
            Mistake("half angle", lambda ref: ref / 2,
                    "That is half the angle (a quaternion's w is cos of half the angle; or the sign of "
                    "(trace - 1)/2 is lost)."),
        ),
        hint="cos(angle) = (trace R - 1)/2, with the angle between 0 and 180 degrees.",
    ),
    Exercise(
        id="06.2b", title="axis of Rz(90) Ry(90)",
        reference=lambda: _axis_angle(R_ZY)[0], by_hand=True,
        mistakes=(
            Mistake("negated", lambda ref: -ref,
                    "That axis points the other way (the transpose's axis): take the skew part of R - R^T, "
                    "(R[2,1] - R[1,2], R[0,2] - R[2,0], R[1,0] - R[0,1])."),
            Mistake("not unit", lambda ref: ref * 2 * math.sin(_axis_angle(R_ZY)[1]),
                    "Normalise the axis: divide by 2 sin(angle), or by its length."),
        ),
        hint="The axis is the skew part of R - R^T divided by 2 sin(angle); it is a unit vector.",
    ),
    Exercise(
        id="06.3", title="Z-Y-X angles of the flange",
        reference=lambda: np.rad2deg(euler_zyx(_flange_rotation())), quantity="angle_deg",
        atol=1e-2,   # degrees: two decimals of a hand answer
        mistakes=(
            Mistake("radians", lambda ref: np.deg2rad(ref), DEGREES_NOT_RADIANS),
            Mistake("reversed order", lambda ref: ref[::-1],
                    "Give them in the order [psi, theta, phi]: the yaw about z first."),
            Mistake("transposed", lambda ref: np.rad2deg(euler_zyx(_flange_rotation().T)),
                    "Those are the angles of the transpose (the inverse rotation): use R_ours itself."),
            Mistake("other convention", lambda ref: np.rad2deg(_euler_xyz(_flange_rotation())),
                    "Those are X-Y-Z angles (R = Rx Ry Rz); the exercise asks for R = Rz(psi) Ry(theta) Rx(phi)."),
        ),
        hint="From R = Rz(psi) Ry(theta) Rx(phi): theta from R[2,0], psi from column 0, phi from row 2.",
    ),
    Exercise(
        id="06.4", title="yaw with zero roll at gimbal lock",
        reference=_yaw_at_lock, quantity="angle_deg",
        atol=0.05,   # degrees
        mistakes=(
            Mistake("added", lambda ref: 40 + 10,
                    "At theta = 90 degrees only psi - phi matters in this convention: you added them."),
            Mistake("negated", lambda ref: -ref, "Check the sign: psi - phi, not phi - psi."),
            Mistake("kept the yaw", lambda ref: 40.0,
                    "The roll does not vanish: at gimbal lock it moves into the yaw."),
            Mistake("radians", lambda ref: math.radians(ref), DEGREES_NOT_RADIANS),
        ),
        hint="Write R_lock with theta = 90 degrees: which combination of psi and phi is left?",
    ),
)
