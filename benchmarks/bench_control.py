"""One full control step (FK + Jacobians + QP), ours vs a DQ Robotics + quadprog reference.

Run by hand:  .venv/bin/python benchmarks/bench_control.py

The reference step is what the original example did: DQ Robotics'
``DQ_SerialManipulatorDH.fkm`` and ``pose_jacobian``, ``DQ_Kinematics``'s
translation and rotation Jacobians, the switching error with DQ algebra,
``H`` and ``f`` of the facts page in numpy, and ``quadprog.solve_qp``.
Every step gets a new ``q`` (no cache hits). Prints microseconds per step and
ratios ours / reference (target: quadprog path <= 1.0, cvxpy path < 2 ms).
"""
from __future__ import annotations

import math
import time

import numpy as np

from umirobot_edu import QPController, UMIRobot
from umirobot_edu.control.qp import LIMIT_MARGIN

T = 0.008


def per_call(fns, args_list, rounds: int = 7) -> list[float]:
    """Best-of-``rounds`` mean seconds per call of each function over ``args_list``.

    The functions take turns within each round, so a change of machine load
    (the machine is shared) hits all of them alike.
    """
    best = [math.inf] * len(fns)
    for _ in range(rounds):
        for i, fn in enumerate(fns):
            t0 = time.perf_counter()
            for a in args_list:
                fn(a)
            best[i] = min(best[i], (time.perf_counter() - t0) / len(args_list))
    return best


def make_reference_step(robot, alpha=0.999, lam=0.01, eta=4.0):
    import dqrobotics as dq
    import quadprog
    from dqrobotics.robot_modeling import DQ_Kinematics, DQ_SerialManipulatorDH

    dh = robot.dh
    ref = DQ_SerialManipulatorDH(np.array([dh.theta, dh.d, dh.a, dh.alpha, [0.0] * 5]))
    q_lo, q_hi = robot.q_min + LIMIT_MARGIN, robot.q_max - LIMIT_MARGIN
    C = np.hstack([np.eye(5), -np.eye(5)])
    C4 = dq.C4()
    eye = lam**2 * np.eye(5)

    def step(q, t_d, r_d):
        x = ref.fkm(q)
        J = ref.pose_jacobian(q)
        Jt = DQ_Kinematics.translation_jacobian(J, x)
        Jr = DQ_Kinematics.rotation_jacobian(J)
        rd = dq.DQ(r_d)
        err = dq.conj(x.rotation()) * rd
        e_minus, e_plus = dq.vec4(err - 1), dq.vec4(err + 1)
        e = e_minus if np.linalg.norm(e_minus) <= np.linalg.norm(e_plus) else e_plus
        Je = dq.haminus4(rd) @ C4 @ Jr
        et = dq.vec4(x.translation() - dq.DQ(t_d))
        H = alpha * Jt.T @ Jt + (1 - alpha) * Je.T @ Je + eye
        f = eta * (alpha * Jt.T @ et + (1 - alpha) * Je.T @ e)
        b = np.concatenate([(q_lo - q) / T, (q - q_hi) / T])
        return quadprog.solve_qp(H, -f, C, b, 0)[0]

    return step


def main() -> None:
    robot = UMIRobot()
    rng = np.random.default_rng(0)
    qs = list(rng.uniform(-1.5, 1.5, size=(2000, 5)))
    t_d = np.array([0.12, 0.05, 0.10])
    r_d = np.array([0.9, 0.1, -0.3, 0.2])
    r_d /= np.linalg.norm(r_d)
    td4 = np.array([0.0, *t_d])

    reference = make_reference_step(robot)
    fast = QPController(robot)
    readable = QPController(robot, solver="cvxpy")
    readable.step(qs[0], t_d, r_d)  # the first solve compiles the problem (~30 ms)

    # same optimum (by cost) before timing anything
    worst = max(abs(fast.cost(q, t_d, r_d, reference(q, td4, r_d)) - fast.cost(q, t_d, r_d, fast.step(q, t_d, r_d)))
                / fast.cost(q, t_d, r_d, fast.step(q, t_d, r_d)) for q in qs[:200])

    ref_s, ours_s = per_call([lambda q: reference(q, td4, r_d), lambda q: fast.step(q, t_d, r_d)], qs)
    (ref_short_s, cvx_s) = per_call([lambda q: reference(q, td4, r_d), lambda q: readable.step(q, t_d, r_d)],
                                    qs[:200], rounds=3)
    ref_us, ours_us, cvx_us = ref_s * 1e6, ours_s * 1e6, cvx_s * 1e6
    ref_short_us = min(ref_us, ref_short_s * 1e6)

    print(f"{'one control step':<34}{'[us]':>10}{'ratio to reference':>20}")
    print(f"{'reference: DQ Robotics + quadprog':<34}{ref_us:>10.1f}{1.0:>20.2f}")
    print(f"{'ours, solver=quadprog':<34}{ours_us:>10.1f}{ours_us / ref_us:>20.2f}   (target <= 1.0)")
    print(f"{'ours, solver=cvxpy (' + readable._cvx.solver_name + ')':<34}{cvx_us:>10.1f}"
          f"{cvx_us / ref_short_us:>20.2f}   (target < 2000 us)")
    print(f"largest relative cost difference ours vs reference: {worst:.1e}")


if __name__ == "__main__":
    main()
