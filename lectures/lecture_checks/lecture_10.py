"""Lecture 10 (task-space control): the exercises' references and likely mistakes.

The sampling time and gain are the original example's (T = 0.008 s, eta = 4 1/s;
docs/robot-facts.md); exercise 2's damped least squares is the lecture's
``[J; lambda I] u = [v; 0]``.
"""
from __future__ import annotations

import math

import numpy as np

from umirobot_edu.course.selfcheck import Exercise, Mistake

__all__ = ["EXERCISES", "steps_below", "dls_velocity"]

T_S = 0.008          # sampling time [s]
ETA = 4.0            # gain [1/s]
Q_EX2 = np.array([0.2, -0.4, 0.5, 0.0, 0.0])      # q0..q4 [rad]
T_D_EX2 = np.array([0.15, 0.05, 0.12])            # desired flange position [m]


def steps_below(fraction: float, eta: float = ETA, t_s: float = T_S) -> int:
    """The first k with (1 - eta T)^k < fraction."""
    return math.ceil(math.log(fraction) / math.log(1 - eta * t_s))


def dls_velocity(lam: float, eta: float = ETA, q=Q_EX2, t_d=T_D_EX2, normal_damping: str = "squared") -> np.ndarray:
    """Damped-least-squares joint velocity toward ``t_d``: argmin ||J u - v||^2 + lam^2 ||u||^2, v = -eta (t - t_d).

    ``normal_damping="linear"`` is the common slip ``(J^T J + lam I)^-1 J^T v``.
    """
    from umirobot_edu.maths.umirobot import UMIRobot

    robot = UMIRobot()
    J = robot.translation_jacobian(q)[1:]            # rows x, y, z of vec4(t)'s Jacobian
    v = -eta * (robot.fkine(q).translation - t_d)
    damping = lam ** 2 if normal_damping == "squared" else lam
    return np.linalg.solve(J.T @ J + damping * np.eye(J.shape[1]), J.T @ v)


EXERCISES = (
    Exercise(
        id="10.1", title="steps until the error is below 1 %",
        reference=lambda: steps_below(0.01),
        rtol=0, atol=1e-9,   # a whole number of steps
        mistakes=(
            Mistake("continuous time", lambda ref: math.ceil(math.log(100) / (ETA * T_S)),
                    "That is the continuous-time estimate ln(100)/(eta T); the discrete loop multiplies by "
                    "(1 - eta T) each step: solve (1 - eta T)^k < 0.01."),
            Mistake("rounded down", lambda ref: ref - 1,
                    "After that many steps the error is still just above 1 %: round up."),
            Mistake("seconds", lambda ref: ref * T_S,
                    "That is a time in seconds; the question asks for the number of steps."),
        ),
        hint="Solve (1 - eta T)^k < 0.01 for the smallest whole k (take logarithms).",
    ),
    Exercise(
        id="10.2", title="DLS velocity with lambda = 0.05",
        reference=lambda: dls_velocity(0.05), quantity="angular_speed_rad_s",
        atol=1e-6,
        mistakes=(
            Mistake("the other damping", lambda ref: dls_velocity(0.01),
                    "That is with the smaller damping; the exercise asks for lambda = 0.05."),
            Mistake("lambda, not lambda squared", lambda ref: dls_velocity(0.05, normal_damping="linear"),
                    "The stacked least squares [J; lambda I] damps with lambda squared: (J^T J + lambda^2 I)^-1 J^T v."),
            Mistake("negated", lambda ref: -ref,
                    "Negated: the velocity must reduce the error, v = -eta (t - t_d)."),
            Mistake("forgot eta", lambda ref: ref / ETA,
                    "The desired flange velocity is -eta (t - t_d): the gain eta is missing."),
        ),
        hint="Use the rows x, y, z of translation_jacobian(q) and v = -eta (t - t_d); stack [J; lambda I].",
    ),
    Exercise(
        id="10.3", title="largest gain without overshoot",
        reference=lambda: 1 / T_S,
        mistakes=(
            Mistake("the stability bound", lambda ref: 2 / T_S,
                    "That is where the error starts to grow; without flipping sign the factor 1 - eta T must "
                    "stay >= 0."),
            Mistake("the sampling time", lambda ref: T_S,
                    "eta is a rate in 1/s: the bound is on the product eta T."),
            Mistake("per millisecond", lambda ref: 1 / (1000 * T_S),
                    "That is in 1/ms; the answer is asked in 1/s."),
        ),
        hint="The error is multiplied by 1 - eta T each step: when does that factor stay >= 0?",
    ),
)
