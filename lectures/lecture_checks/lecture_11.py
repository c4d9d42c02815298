"""Lecture 11 (quaternion errors): the exercises' references and likely mistakes.

The switching error and its Jacobian are the library's
(``umirobot_edu.control.errors``; docs/robot-facts.md#task-space-controller);
exercise 4 is the printed rotation term's growth at ``r_d = 1``
(docs/robot-facts.md#rotation-term-printed-vs-working).
"""
from __future__ import annotations

import math

import numpy as np

from umirobot_edu.course.selfcheck import Exercise, Mistake

__all__ = ["EXERCISES", "switching_error_of", "error_jacobian"]

ETA = 4.0                                          # the course's gain [1/s]
T_S = 0.008                                        # sampling time [s]
Q_EX3 = (0.1, 0.2, -0.3, 0.4, 0.5)                 # q0..q4 [rad]


def switching_error_of(angle_deg: float = 300.0, branch: str = "switching", conjugate: bool = True,
                       half_angle: bool = True) -> np.ndarray:
    """vec4(e) for r a rotation by ``angle_deg`` about z and r_d = 1 (optionally as a likely mistake)."""
    half = math.radians(angle_deg) / (2 if half_angle else 1)
    r = np.array([math.cos(half), 0.0, 0.0, math.sin(half)])
    p = r * ([1, -1, -1, -1] if conjugate else 1)  # r* r_d with r_d = 1
    if branch == "switching":
        branch = "-" if p[0] >= 0 else "+"
    return p + [1.0, 0, 0, 0] if branch == "+" else p - [1.0, 0, 0, 0]


def error_jacobian(kind: str = "J_e", q=Q_EX3, angle_rad: float = math.pi / 2) -> np.ndarray:
    """J_e = H-(r_d) C4 J_r at ``q`` for r_d = rotation by ``angle_rad`` about x, or a likely mistake."""
    from umirobot_edu.maths import quaternion as Q
    from umirobot_edu.maths.umirobot import UMIRobot

    r_d = Q.from_axis_angle([1, 0, 0], angle_rad)
    J_r = UMIRobot().rotation_jacobian(np.asarray(q, dtype=float))
    maps = {"J_e": Q.hamilton_minus(r_d) @ Q.C4, "J_r": np.eye(4), "no C4": Q.hamilton_minus(r_d),
            "H+": Q.hamilton_plus(r_d) @ Q.C4}
    return maps[kind] @ J_r


EXERCISES = (
    Exercise(
        id="11.1", title="switching error for 300 deg about z",
        reference=lambda: switching_error_of(),
        atol=1e-6, by_hand=True,
        mistakes=(
            Mistake("the other branch", lambda ref: switching_error_of(branch="-"),
                    "That is e- = r* r_d - 1; its norm is the larger one here. The real part of r* r_d is "
                    "negative, so the switching error takes the other branch."),
            Mistake("no conjugate", lambda ref: switching_error_of(conjugate=False),
                    "The error starts from r* r_d: conjugate r (flip the sign of its vector part) first."),
            Mistake("full angle", lambda ref: switching_error_of(half_angle=False),
                    "A rotation by theta is the quaternion cos(theta/2) + sin(theta/2) n: use half the angle."),
            Mistake("degrees for radians", lambda ref: switching_error_of(angle_deg=math.degrees(300.0)),
                    "The angle went in as degrees where radians were expected (math.radians)."),
        ),
        hint="Write r = cos(theta/2) + sin(theta/2) k, form r* r_d with r_d = 1, and pick the branch by the sign "
             "of its real part.",
    ),
    Exercise(
        id="11.2", title="angle where the error switches",
        reference=lambda: 180.0, quantity="angle_deg",
        mistakes=(
            Mistake("the quaternion's angle", lambda ref: ref / 2,
                    "That is the half angle inside the quaternion; the question asks for the rotation angle phi."),
            Mistake("the period", lambda ref: 2 * ref,
                    "At that angle the rotation is the identity again and e- is at its largest, not equal to e+."),
        ),
        hint="||e-||^2 = 2 - 2w and ||e+||^2 = 2 + 2w with w = cos(phi/2): when are they equal?",
    ),
    Exercise(
        id="11.3", title="error Jacobian J_e",
        reference=lambda: error_jacobian(),
        atol=1e-9,
        mistakes=(
            Mistake("J_r, the printed form", lambda ref: error_jacobian("J_r"),
                    "That is J_r, the rotation's Jacobian (what the paper prints); the error r* r_d has its own, "
                    "H-(r_d) C4 J_r."),
            Mistake("forgot C4", lambda ref: error_jacobian("no C4"),
                    "vec4(r*) = C4 vec4(r): the conjugation matrix C4 is missing."),
            Mistake("H+ for H-", lambda ref: error_jacobian("H+"),
                    "r_d multiplies from the right in r* r_d: that is H-(r_d), not H+(r_d)."),
            Mistake("degrees for radians", lambda ref: error_jacobian(angle_rad=90.0),
                    "The angle of r_d went in as degrees where from_axis_angle takes radians: use math.pi / 2."),
            Mistake("-r_d", lambda ref: -ref,
                    "Negated, which is what J_e built with -r_d gives. -r_d is the same orientation, but not the same "
                    "quaternion, and the error e = r* r_d - 1 (with H-(r_d), linear in r_d) depends on the "
                    "sign: use r_d as Q.from_axis_angle([1, 0, 0], math.pi / 2) gives it (w = cos 45 degrees > 0)."),
        ),
        hint="vec4(r* r_d) = H-(r_d) C4 vec4(r): multiply robot.rotation_jacobian(q) by that 4 x 4 matrix.",
    ),
    Exercise(
        id="11.4", title="growth rate of the printed form's error at r_d = 1",
        reference=lambda: ETA,
        mistakes=(
            Mistake("read C4 as the identity", lambda ref: -ref,
                    "That would be a decay, as the form intends; but C4 flips the sign of the vector part, so "
                    "-eta C4 acts on it with the opposite sign."),
            Mistake("per step", lambda ref: ref * T_S,
                    "That is the change per sampling step; give the rate s in exp(s t), in 1/s."),
            Mistake("the real part", lambda ref: 0.0 * ref,
                    "The real part of e hardly moves near the target; the question is about the vector part."),
        ),
        hint="With r_d = 1, H-(r_d) = I: write d/dt vec4(e) = -eta C4 vec4(e) row by row for the vector part.",
    ),
)
