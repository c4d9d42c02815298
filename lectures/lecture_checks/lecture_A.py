"""On-demand lecture A (inverse kinematics): the exercises' references and likely mistakes.

The lengths are the working table's (docs/robot-facts.md#kinematics): shoulder height
d0 = 0.0245 m, upper arm a1 = 0.0813 m, forearm d3 = 0.16519 m; every joint +/- pi/2.
"""
from __future__ import annotations

import math

import numpy as np

from umirobot_edu.course.selfcheck import Exercise, Mistake

__all__ = ["EXERCISES", "EXAMPLE_INPUTS", "elbow_angle", "base_angle", "pitch_for_down", "damped_step"]

D0, A1, D3 = 0.0245, 0.0813, 0.16519
P_EX1 = np.array([0.12, 0.05, 0.08])      # wrist target of exercise 1 [m]
P_EX2 = np.array([-0.06, 0.1, 0.2])       # a target behind the base [m]
P_EX3 = np.array([0.14, 0.0, 0.06])       # flange position for exercise 3 [m], the gripper pointing down
Q_EX4 = np.array([0.1, 0.2, 0.3, 0.0, 0.0])
P_EX4 = np.array([0.16, 0.04, 0.09])
EXAMPLE_INPUTS = {"A.4": {"q": Q_EX4, "p_d": P_EX4}}


def elbow_angle(p=P_EX1, height: str = "shoulder") -> float:
    """q2 of the branch inside the limits: sin q2 = (r^2 + h^2 - a1^2 - d3^2) / (2 a1 d3), h from the shoulder."""
    h = p[2] - D0 if height == "shoulder" else p[2]
    s = (p[0] ** 2 + p[1] ** 2 + h ** 2 - A1 ** 2 - D3 ** 2) / (2 * A1 * D3)
    return math.asin(s)


def base_angle(p=P_EX2, branch: str = "inside") -> float:
    """q0 of the branch inside +/- pi/2: atan2(y, x), or that minus/plus pi (reaching back over the top)."""
    toward = math.atan2(p[1], p[0])
    if branch == "toward":
        return toward
    return toward - math.pi if toward > 0 else toward + math.pi


def pitch_for_down(p=P_EX3) -> float:
    """q4 with the flange at p and the gripper pointing down (the approach_ik branch inside the limits)."""
    from umirobot_edu.maths.umirobot import UMIRobot

    (q,) = UMIRobot().approach_ik(p, [0.0, 0.0, -1.0], within_limits=True)
    return float(q[4])


def damped_step(q=Q_EX4, p_d=P_EX4, lam: float = 0.05, damping: str = "squared", sign: float = 1.0) -> np.ndarray:
    """One damped Gauss-Newton step dq = J^T (J J^T + lam^2 I)^-1 (p_d - p), J the rows x, y, z of J_t."""
    from umirobot_edu.maths.umirobot import UMIRobot

    robot = UMIRobot()
    J = robot.translation_jacobian(q)[1:]
    e = sign * (np.asarray(p_d, float) - robot.fkine(q).translation)
    d = lam ** 2 if damping == "squared" else (lam if damping == "linear" else 0.0)
    return J.T @ np.linalg.solve(J @ J.T + d * np.eye(3), e)


EXERCISES = (
    Exercise(
        id="A.1", title="elbow angle q2 for the wrist at (0.12, 0.05, 0.08) m",
        reference=lambda: elbow_angle(), quantity="angle_rad",
        mistakes=(
            Mistake("height from the base", lambda ref: elbow_angle(height="base"),
                    "The two links start at the shoulder, d0 above the base frame: use h = z - d0."),
            Mistake("the other elbow", lambda ref: math.pi - ref,
                    "That is the other elbow branch, pi - asin(s): it is outside +/- pi/2."),
            Mistake("negated", lambda ref: -ref,
                    "Check the sign: r^2 + h^2 = a1^2 + d3^2 + 2 a1 d3 sin q2."),
        ),
        hint="Add the squares of r and h: r^2 + h^2 = a1^2 + d3^2 + 2 a1 d3 sin q2, with h measured from the shoulder.",
    ),
    Exercise(
        id="A.2", title="base angle q0 for a target behind the base",
        reference=lambda: base_angle(), quantity="angle_rad",
        mistakes=(
            Mistake("turned toward the target", lambda ref: base_angle(branch="toward"),
                    "That turns the base toward the target, beyond +/- 90 degrees; the branch inside the limits "
                    "turns away by pi and reaches back over the top (r < 0)."),
            Mistake("x and y swapped", lambda ref: math.atan2(P_EX2[0], P_EX2[1]),
                    "numpy's atan2 takes (y, x)."),
        ),
        hint="Two branches: q0 = atan2(y, x) with r > 0, or q0 +/- pi with r < 0; keep the one inside +/- pi/2.",
    ),
    Exercise(
        id="A.3", title="wrist pitch q4 with the gripper pointing down",
        reference=lambda: pitch_for_down(), quantity="angle_rad",
        mistakes=(
            Mistake("negated", lambda ref: -ref,
                    "That is the other wrist branch (q3 + pi, -q4): its q3 is outside the limits."),
            Mistake("angle to the vertical", lambda ref: math.copysign(math.pi / 2 - abs(ref), ref),
                    "cos q4 is the component of the approach along the forearm, a . f, not a . z."),
        ),
        hint="q4 = atan2(|a_perp|, a . f) with the forearm axis f = z3 of the wrist_ik branch; or use robot.approach_ik.",
    ),
    Exercise(
        id="A.4", title="one damped Gauss-Newton step with lambda = 0.05",
        reference=lambda q=Q_EX4, p_d=P_EX4: damped_step(q, p_d), quantity="angle_rad", atol=1e-6,
        mistakes=(
            Mistake("undamped", lambda ref, q=Q_EX4, p_d=P_EX4: damped_step(q, p_d, damping="none"),
                    "That is the undamped step J^+ e: add lambda^2 I to J J^T."),
            Mistake("lambda, not lambda squared", lambda ref, q=Q_EX4, p_d=P_EX4: damped_step(q, p_d, damping="linear"),
                    "Damped least squares adds lambda squared: J^T (J J^T + lambda^2 I)^-1 e."),
            Mistake("error the wrong way", lambda ref, q=Q_EX4, p_d=P_EX4: damped_step(q, p_d, sign=-1.0),
                    "The step must move toward the target: e = p_d - p(q)."),
        ),
        hint="J is rows x, y, z of translation_jacobian(q); e = p_d - fkine(q).translation; dq = J^T (J J^T + lambda^2 I)^-1 e.",
    ),
)
