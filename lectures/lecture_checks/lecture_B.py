"""On-demand lecture B (angular velocity, the geometric Jacobian): the exercises' references and mistakes.

Conventions of lecture 07: a turn about a base-frame axis multiplies from the left, so
r_dot = 1/2 omega r and omega = 2 r_dot r*; the geometric Jacobian stacks [t_dot; omega].
"""
from __future__ import annotations

import math

import numpy as np

from umirobot_edu.course.selfcheck import Exercise, Mistake

__all__ = ["EXERCISES", "EXAMPLE_INPUTS", "omega_from_rate", "elbow_column", "manipulability_6x5", "turn_in_place"]

# exercise 1: r = rz(0.8) and its rate
R_EX1 = np.array([math.cos(0.4), 0.0, 0.0, math.sin(0.4)])
R_DOT_EX1 = np.array([-0.1, 0.3, -0.2, 0.25])
Q_EX2 = np.array([0.4, 0.2, -0.3, 0.5, 0.1])
Q_EX3 = np.array([0.0, 0.3, 1.2, 0.2, 0.4])
Q_EX4 = np.array([0.2, 0.4, 0.3, 0.3, 0.6])
EXAMPLE_INPUTS = {"B.1": {"r": R_EX1, "r_dot": R_DOT_EX1}}


def _hamilton(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def _tangent(r, r_dot):
    """The part of r_dot that keeps ||r|| = 1 (what a real motion of a unit quaternion has)."""
    r, r_dot = np.asarray(r, float), np.asarray(r_dot, float)
    return r_dot - (r @ r_dot) * r


def omega_from_rate(r=R_EX1, r_dot=R_DOT_EX1, order: str = "rate first", factor: float = 2.0) -> np.ndarray:
    """omega = 2 vec3(r_dot r*) (base frame); ``order="conjugate first"`` is 2 r* r_dot, the flange-frame one."""
    r = np.asarray(r, float)
    conj = r * np.array([1.0, -1.0, -1.0, -1.0])
    rate = _tangent(r, r_dot)
    product = _hamilton(rate, conj) if order == "rate first" else _hamilton(conj, rate)
    return factor * product[1:]


def elbow_column(q=Q_EX2, slip: str = "") -> np.ndarray:
    """Column 2 of the geometric Jacobian, [z_2 x (t - p_2); z_2], from the DH frames (frame 2 = q2's axis)."""
    from umirobot_edu.maths.umirobot import UMIRobot

    F = UMIRobot().frames(q)
    t = F[5, :3, 3]
    i = 3 if slip == "next frame" else 2
    z, p = F[i, :3, 2], F[i, :3, 3]
    v = np.cross(z, p - t) if slip == "lever reversed" else np.cross(z, t - p)
    return np.concatenate([v, z])


def manipulability_6x5(q=Q_EX3, which: str = "full") -> float:
    """sqrt(det(J^T J)) of the 6 x 5 geometric Jacobian (``which="position"``: sqrt(det(J_v J_v^T)), 3 x 5)."""
    from umirobot_edu.maths.umirobot import UMIRobot

    J = UMIRobot().geometric_jacobian(q)
    if which == "position":
        return math.sqrt(max(np.linalg.det(J[:3] @ J[:3].T), 0.0))
    if which == "no root":
        return float(np.linalg.det(J.T @ J))
    return math.sqrt(max(np.linalg.det(J.T @ J), 0.0))


def turn_in_place(q=Q_EX4, rate: float = 0.5, rows: str = "all") -> np.ndarray:
    """Least-squares joint speeds for t_dot = 0, omega = (0, 0, rate): lstsq of J q_dot = [0, 0, 0, 0, 0, rate]."""
    from umirobot_edu.maths.umirobot import UMIRobot

    J = UMIRobot().geometric_jacobian(q)
    target = np.array([0.0, 0.0, 0.0, 0.0, 0.0, rate])
    if rows == "omega only":
        return np.linalg.lstsq(J[3:], target[3:], rcond=None)[0]
    return np.linalg.lstsq(J, target, rcond=None)[0]


EXERCISES = (
    Exercise(
        id="B.1", title="omega from r and r_dot",
        reference=lambda r=R_EX1, r_dot=R_DOT_EX1: omega_from_rate(r, r_dot), quantity="angular_speed_rad_s",
        mistakes=(
            Mistake("flange frame", lambda ref, r=R_EX1, r_dot=R_DOT_EX1: omega_from_rate(r, r_dot, "conjugate first"),
                    "2 r* r_dot is the angular velocity in the flange's frame; in the base frame r* goes on the right: "
                    "omega = 2 r_dot r*."),
            Mistake("no factor 2", lambda ref, r=R_EX1, r_dot=R_DOT_EX1: omega_from_rate(r, r_dot, factor=1.0),
                    "r_dot = 1/2 omega r: omega is twice r_dot r*."),
            Mistake("negated", lambda ref, **_: -ref,
                    "Negated: check the conjugate, r* = w - x i - y j - z k, and the order of the product."),
        ),
        hint="omega = 2 r_dot r*: multiply r_dot = 1/2 omega r by r* on the right and keep the vector part.",
    ),
    Exercise(
        id="B.2", title="column 2 (the elbow) of the geometric Jacobian",
        reference=lambda: elbow_column(), up_to_sign=False,
        mistakes=(
            Mistake("the next frame's axis", lambda ref: elbow_column(slip="next frame"),
                    "Joint q2 turns about the z axis of frame 2 (frame 0 is the base): the 1-based z_{i-1} is our z_i."),
            Mistake("lever reversed", lambda ref: elbow_column(slip="lever reversed"),
                    "The lever runs from the joint to the flange: z_2 x (t - p_2)."),
            Mistake("translation only", lambda ref: np.concatenate([ref[:3], np.zeros(3)]),
                    "The lower half is the angular velocity a joint gives at 1 rad/s: its axis z_2."),
        ),
        hint="Take z_2 and p_2 from robot.frames(q)[2] and t from frame 5; the column is [z_2 x (t - p_2); z_2].",
    ),
    Exercise(
        id="B.3", title="manipulability of the 6 x 5 geometric Jacobian",
        reference=lambda: manipulability_6x5(),
        mistakes=(
            Mistake("the position rows only", lambda ref: manipulability_6x5(which="position"),
                    "That is lecture 09's w of the three position rows; the exercise asks for the whole 6 x 5 J."),
            Mistake("no square root", lambda ref: manipulability_6x5(which="no root"),
                    "w is the square root of det(J^T J): the product of the singular values."),
            Mistake("J J^T", lambda ref: 0.0,
                    "J J^T is 6 x 6 of rank 5: its determinant is always zero. With more rows than columns use J^T J."),
        ),
        hint="w = sqrt(det(J^T J)) = the product of J's five singular values (np.linalg.svd).",
    ),
    Exercise(
        id="B.4", title="joint speeds turning the gripper about z in place",
        reference=lambda: turn_in_place(), quantity="angular_speed_rad_s", atol=1e-6,
        mistakes=(
            Mistake("rotation rows only", lambda ref: turn_in_place(rows="omega only"),
                    "Those speeds turn the gripper but move the flange too: ask for t_dot = 0 as well (all six rows)."),
            Mistake("negated", lambda ref: -ref, "That turns the other way: omega = (0, 0, +0.5) rad/s."),
        ),
        hint="Solve J q_dot = [0, 0, 0, 0, 0, 0.5] in the least-squares sense (np.linalg.lstsq), J = geometric_jacobian(q).",
    ),
)
