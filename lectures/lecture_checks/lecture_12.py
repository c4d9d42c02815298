"""Lecture 12 (constrained control as a QP): the exercises' references and likely mistakes.

The joint-limit rows ``w = k [q - q_min; q_max - q]`` (the paper's k = 1 by default,
the discrete-time bound k = 1/T) and the table-plane row are the library's
(``umirobot_edu.control``; docs/robot-facts.md#joint-limit-rows); the toy QP is the
lecture's section 1.
"""
from __future__ import annotations

import math

import numpy as np

from umirobot_edu.course.selfcheck import Exercise, Mistake

__all__ = ["EXERCISES", "upper_limit_velocity", "toy_minimiser", "table_row_rhs"]

T_S = 0.008                                        # sampling time [s]
Q_EX1 = 1.5                                        # joint angle [rad], below q_max = pi/2
Q_EX3 = (0.0, 0.9, -0.2, 0.0, 0.0)                 # q0..q4 [rad]
H_EX3 = 0.04                                       # table height [m]
# the toy QP of section 1: min (x - x*)' P (x - x*)  s.t.  G x <= h
TOY_P = ((2.0, 0.6), (0.6, 1.0))
TOY_X_STAR = (2.0, 1.5)
TOY_G = ((1.0, 1.0), (0.0, 1.0), (-1.0, 0.0))
TOY_H = (2.0, 1.2, 0.0)


def upper_limit_velocity(limit_gain: float = 1 / T_S, q0: float = Q_EX1) -> float:
    """The largest u_0 the upper joint-limit row allows at q_0 = ``q0``, from the library's rows (rad/s)."""
    from umirobot_edu.control.qp import QPController
    from umirobot_edu.maths.umirobot import UMIRobot

    ctrl = QPController(UMIRobot(), sampling_time=T_S, limit_gain=limit_gain)
    w = ctrl.qp_matrices(np.array([q0, 0.0, 0.0, 0.0, 0.0]), [0.15, 0.0, 0.1], [1.0, 0.0, 0.0, 0.0])[3]
    return float(w[5])                             # row 5: u_0 <= k (q_max - q_0)


def toy_minimiser(hessian_scale: float = 2.0, a_sign: float = 1.0, row_sign: float = -1.0) -> np.ndarray:
    """quadprog on the toy QP: G = 2P, a = -f = 2P x*, C = -W', b = -w (or a likely slip of one of them)."""
    import quadprog

    P, x_star = np.array(TOY_P), np.array(TOY_X_STAR)
    G, h = np.array(TOY_G), np.array(TOY_H)
    return quadprog.solve_qp(hessian_scale * P, a_sign * 2 * P @ x_star, row_sign * G.T, row_sign * h, 0)[0]


def table_row_rhs(height: float = H_EX3, per_step: bool = True) -> float:
    """The right-hand side (z - h) / T of the table-plane row at Q_EX3, from the library (m/s)."""
    from umirobot_edu.control.constraints import table_plane_constraint
    from umirobot_edu.maths.umirobot import UMIRobot

    robot = UMIRobot()
    q = np.array(Q_EX3)
    pose, J_t, _ = robot.fkine_and_jacobians(q)
    rhs = float(table_plane_constraint(height, sampling_time=T_S).rows(q, pose, J_t)[1][0])
    return rhs if per_step else rhs * T_S


EXERCISES = (
    Exercise(
        id="12.1", title="largest q0 velocity at q0 = 1.5 rad with k = 1/T",
        reference=lambda: upper_limit_velocity(), quantity="angular_speed_rad_s",
        mistakes=(
            Mistake("the paper's gain", lambda ref: upper_limit_velocity(limit_gain=1.0),
                    "That is the row with the paper's k = 1 (the library's default); the exercise asks for the "
                    "discrete-time bound k = 1/T."),
            Mistake("times T", lambda ref: (math.pi / 2 - Q_EX1) * T_S,
                    "k = 1/T divides the distance to the limit by T; that multiplied by it."),
            Mistake("the distance from q = 0", lambda ref: (math.pi / 2) / T_S,
                    "The row bounds u by the distance from the current q to the limit, not from zero."),
        ),
        hint="The upper row reads u <= k (q_max - q): put in k = 1/T, q_max = pi/2 and the joint's q.",
    ),
    Exercise(
        id="12.2", title="the toy QP's minimiser by quadprog",
        reference=lambda: toy_minimiser(),
        atol=1e-6,
        mistakes=(
            Mistake("the unconstrained minimiser", lambda ref: np.array(TOY_X_STAR),
                    "That is the unconstrained minimiser x*, which breaks a constraint: pass the rows to quadprog."),
            Mistake("H = P", lambda ref: toy_minimiser(hessian_scale=1.0),
                    "Expanding (x - x*)' P (x - x*) gives 1/2 x' (2P) x + ...: quadprog's G is 2P when a = 2P x*."),
            Mistake("the sign of a", lambda ref: toy_minimiser(a_sign=-1.0),
                    "quadprog minimises 1/2 x'Gx - a'x: a = -f, the opposite sign of the linear term."),
            Mistake("the rows' sign", lambda ref: toy_minimiser(row_sign=1.0),
                    "quadprog wants C'x >= b: W x <= w becomes (-W) x >= -w, so C = -W' and b = -w."),
        ),
        hint="Write the cost as 1/2 x'Hx + f'x (H = 2P, f = -2P x*), then G = H, a = -f, C = -W', b = -w.",
    ),
    Exercise(
        id="12.3", title="table-plane right-hand side",
        reference=lambda: table_row_rhs(), quantity="speed_m_s",
        mistakes=(
            Mistake("forgot 1/T", lambda ref: table_row_rhs(per_step=False),
                    "That is the height difference z - h itself; the row bounds a velocity: divide by T."),
            Mistake("negated", lambda ref: -ref,
                    "The sign is flipped: the row is -J_tz u <= (z - h) / T, with z the flange's height now."),
            Mistake("height from the table top", lambda ref: table_row_rhs(height=0.0),
                    "Use the plane's height h = 0.04 m, not z = 0."),
        ),
        hint="Compute the flange height z = fkine(q).translation[2], then (z - h) / T.",
    ),
)
