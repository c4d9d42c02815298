"""Lecture 09 (differential kinematics): the exercises' references and likely mistakes.

Joints count q0..q4 (the paper's joint 1 is our q0). ``J_t`` and ``J_r`` are the 4 x 5
Jacobians of ``vec4(t)`` and ``vec4(r)``; the flange velocity is rows 1..3 of ``J_t q_dot``.
The references use the library's Jacobians, which the lecture checks against sympy and
central differences.
"""
from __future__ import annotations

import math

import numpy as np

from umirobot_edu.course.selfcheck import Exercise, Mistake

__all__ = ["EXERCISES", "Q_EX2", "Q_EX4", "Q_D_EX4", "manipulability", "error_jacobian"]

Q_EX2 = (0.0, 0.3, 0.6, 0.0, 0.0)          # q0..q4 [rad] of exercises 2 and 3
RATE_EX2_DEG_S = 10.0                      # q1's speed in exercise 2 [deg/s]
Q_EX4 = (0.2, 0.3, 0.6, -0.4, 0.5)         # the arm's configuration in exercise 4 [rad]
Q_D_EX4 = (0.0, 0.4, 0.5, 0.3, 0.0)        # r_d of exercise 4 is the flange orientation here [rad]


def _robot():
    from umirobot_edu.maths.umirobot import UMIRobot

    return UMIRobot()


def _column(q, j: int) -> np.ndarray:
    return _robot().translation_jacobian(np.asarray(q, dtype=float))[1:, j]


def manipulability(q, rows=slice(1, 4)) -> float:
    """Yoshikawa's ``w = sqrt(det(J J^T))`` of the translational rows of ``J_t``."""
    J = _robot().translation_jacobian(np.asarray(q, dtype=float))[rows]
    return math.sqrt(max(np.linalg.det(J @ J.T), 0.0))


def error_jacobian(q=Q_EX4, q_d=Q_D_EX4, left: str = "minus", conjugate: bool = True) -> np.ndarray:
    """``J_e = H-(r_d) C4 J_r``: the Jacobian of ``vec4(r* r_d)``; the options make the likely slips."""
    from umirobot_edu.maths import quaternion as Q

    robot = _robot()
    r_d = robot.fkine(np.asarray(q_d, dtype=float)).rotation
    H = Q.hamilton_minus(r_d) if left == "minus" else Q.hamilton_plus(r_d)
    C = Q.C4 if conjugate else np.eye(4)
    return H @ C @ robot.rotation_jacobian(np.asarray(q, dtype=float))


def _rate() -> float:
    return math.radians(RATE_EX2_DEG_S)


COLUMNS_FROM_Q0 = ("That is another joint's column: columns count from q0, so q1's is the second column "
                   "(the paper's joint 2).")

EXERCISES = (
    Exercise(
        id="09.1", title="flange velocity when only q0 turns at 1 rad/s, at q = 0",
        reference=lambda: _column(np.zeros(5), 0), by_hand=True, quantity="speed_m_s",
        mistakes=(
            Mistake("lever arm reversed", lambda ref: -ref,
                    "Negated: the velocity is z0 x (t - p0), the axis crossed with the lever from the joint to the flange."),
            Mistake("per degree", lambda ref: ref * math.pi / 180,
                    "The joint turns at 1 rad/s, not 1 degree per second."),
        ),
        hint="Joint q0 turns about the base's z axis through the origin: v = z0 x (t - p0), with t the flange at q = 0.",
    ),
    Exercise(
        id="09.2", title="flange velocity when only q1 turns at 10 deg/s",
        reference=lambda: _column(Q_EX2, 1) * _rate(), quantity="speed_m_s",
        mistakes=(
            Mistake("degrees for radians", lambda ref: _column(Q_EX2, 1) * RATE_EX2_DEG_S,
                    "The Jacobian takes joint speeds in rad/s: convert the degrees per second first."),
            Mistake("column of q0", lambda ref: _column(Q_EX2, 0) * _rate(), COLUMNS_FROM_Q0),
            Mistake("column of q2", lambda ref: _column(Q_EX2, 2) * _rate(), COLUMNS_FROM_Q0),
            Mistake("negated", lambda ref: -ref, "Negated: J_t q_dot with q_dot positive in q1 only."),
            Mistake("per rad/s", lambda ref: _column(Q_EX2, 1),
                    "That is the velocity per rad/s (the bare column); multiply by q1's speed."),
        ),
        hint="Take column 1 of translation_jacobian(q) (rows x, y, z) and multiply by q1's speed in rad/s.",
    ),
    Exercise(
        id="09.3", title="manipulability w at q = (0, 0.3, 0.6, 0, 0)",
        reference=lambda: manipulability(Q_EX2),
        mistakes=(
            Mistake("forgot the square root", lambda ref: ref ** 2, "That is det(J J^T) = w squared: take the square root."),
            Mistake("kept the zero row", lambda ref: 0.0,
                    "With the zero first row of J_t, J_t J_t^T is singular at every q: use rows x, y, z only."),
            Mistake("smallest singular value", lambda ref: float(np.linalg.svd(
                _robot().translation_jacobian(np.asarray(Q_EX2))[1:], compute_uv=False)[-1]),
                "That is the smallest singular value alone; w is the product of all three."),
        ),
        hint="w = sqrt(det(J J^T)) with J = J_t[1:4, :] (3 x 5), or the product of J's singular values.",
    ),
    Exercise(
        id="09.4", title="the Jacobian J_e of the rotation error",
        reference=lambda: error_jacobian(),
        mistakes=(
            Mistake("J_r alone", lambda ref: _robot().rotation_jacobian(np.asarray(Q_EX4)),
                    "That is J_r, the Jacobian of r itself. The error is the product r* r_d: differentiate it, "
                    "with H- for the fixed right factor and C4 for the conjugate."),
            Mistake("forgot C4", lambda ref: error_jacobian(conjugate=False),
                    "r appears conjugated in the error: the conjugation matrix C4 is missing."),
            Mistake("H+ for H-", lambda ref: error_jacobian(left="plus"),
                    "r_d is the right factor of r* r_d: vec4(a b) = H-(b) vec4(a), so use H-(r_d), not H+(r_d)."),
            Mistake("negated", lambda ref: -ref, "Negated: check the signs of C4 = diag(1, -1, -1, -1)."),
        ),
        atol=1e-6,
        hint="vec4(r* r_d) = H-(r_d) vec4(r*) = H-(r_d) C4 vec4(r); its Jacobian multiplies J_r by the same matrices.",
    ),
)
