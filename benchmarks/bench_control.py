"""One control step (FK + Jacobians + QP), ours vs a DQ Robotics + quadprog reference.

Run by hand (not a timed test)::

    env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE .venv/bin/python benchmarks/bench_control.py

The reference step is what the original example did: DQ Robotics'
``DQ_SerialManipulatorDH.fkm`` and ``pose_jacobian``, ``DQ_Kinematics``'s
translation and rotation Jacobians, the switching error with DQ algebra,
``H`` and ``f`` of ``docs/robot-facts.md#as-a-qp`` in numpy, and ``quadprog.solve_qp``.

Ours and the reference are **interleaved call by call** (the order alternates),
each pair on a fresh random configuration ``q`` within the limits (no cache
hits), so a change of machine load (the machine is shared) hits both alike.
Printed: the median CPU time of each (this thread's, so preemption by other
processes does not count), and the min, 10th percentile and median of the per-pair ratios
ours / reference (target for ``QPController.step``: <= 0.75, issue 31), for a fixed target
(a regulation task: the target changes less often than ``q``), for a fresh
random target every call, and with quadprog forced at every step (ours skips it
when the unconstrained minimiser satisfies every row, and tries it first only
after a step where no row bound; the share of steps where a row binds is printed).
"""
from __future__ import annotations

import statistics
import time

import numpy as np

from umirobot_edu.control import QPController
from umirobot_edu.maths import UMIRobot

T = 0.008


def make_reference_step(robot, alpha=0.999, lam=0.01, eta=4.0):
    import dqrobotics as dq
    import quadprog
    from dqrobotics.robot_modeling import DQ_Kinematics, DQ_SerialManipulatorDH

    dh = robot.dh
    ref = DQ_SerialManipulatorDH(np.array([dh.theta, dh.d, dh.a, dh.alpha, [0.0] * 5]))
    q_lo, q_hi = robot.q_min, robot.q_max   # the paper's limit rows, gain 1: QPController's default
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
        b = np.concatenate([q_lo - q, q - q_hi])
        return quadprog.solve_qp(H, -f, C, b, 0)[0]

    return step


def interleaved(ours, reference, args: list[tuple], ref_args: list[tuple]) -> tuple[list[float], list[float]]:
    """CPU seconds of this thread per call of each, call by call, alternating which goes first.

    Thread CPU time, not wall time: on a shared machine a call that is preempted would
    otherwise count the other processes' time too.
    """
    clock = time.thread_time
    t_ours, t_ref = [], []
    for i, (a, b) in enumerate(zip(args, ref_args)):
        if i % 2:
            t0 = clock(); reference(*b); t1 = clock(); ours(*a); t2 = clock()  # noqa: E702
            t_ref.append(t1 - t0); t_ours.append(t2 - t1)
        else:
            t0 = clock(); ours(*a); t1 = clock(); reference(*b); t2 = clock()  # noqa: E702
            t_ours.append(t1 - t0); t_ref.append(t2 - t1)
    return t_ours, t_ref


def report(label: str, t_ours: list[float], t_ref: list[float], target: str = "") -> None:
    ratios = sorted(o / max(r, 1e-9) for o, r in zip(t_ours, t_ref))  # a CPU clock can tick coarsely
    print(f"{label:<40}{1e6 * statistics.median(t_ours):>9.1f}{1e6 * statistics.median(t_ref):>9.1f}"
          f"{ratios[0]:>8.2f}{ratios[len(ratios) // 10]:>8.2f}{statistics.median(ratios):>8.2f}   {target}")


def needs_quadprog(ctrl: QPController, q, t_d, r_d) -> bool:
    """Whether a row ``W u <= w`` binds at this state, so that the step runs quadprog."""
    fused = ctrl._quadprog
    H, a, _, _, qa = fused.objective(q, t_d, r_d)
    return fused.unconstrained_if_feasible(H, a, qa, None, None) is None  # no extra rows here


def main(n: int = 20000) -> None:
    robot = UMIRobot()
    rng = np.random.default_rng(0)
    qs = rng.uniform(robot.q_min, robot.q_max, size=(n, 5))
    targets = [robot.fkine(q) for q in rng.uniform(-1.2, 1.2, size=(n, 5))]
    t_d, r_d = targets[0].translation.copy(), targets[0].rotation.copy()

    reference = make_reference_step(robot)
    fast = QPController(robot)

    # the same optimum (by cost) before timing anything
    worst = 0.0
    for q in qs[:300]:
        u, u_ref = fast.step(q, t_d, r_d), reference(q, np.array([0.0, *t_d]), r_d)
        c, c_ref = fast.cost(q, t_d, r_d, u), fast.cost(q, t_d, r_d, u_ref)
        worst = max(worst, abs(c - c_ref) / c_ref)

    print(f"{'one control step, ours vs reference':<40}{'ours':>9}{'ref':>9}{'ratio':>8}{'ratio':>8}{'ratio':>8}")
    print(f"{'':<40}{'[us]':>9}{'[us]':>9}{'min':>8}{'p10':>8}{'median':>8}")
    for _ in range(2):  # warm up, then measure
        fixed = interleaved(fast.step, reference, [(q, t_d, r_d) for q in qs],
                            [(q, np.array([0.0, *t_d]), r_d) for q in qs])
    report("QPController.step, fixed target", *fixed, "(target <= 0.75)")
    moving = interleaved(fast.step, reference, [(q, p.translation, p.rotation) for q, p in zip(qs, targets)],
                         [(q, np.array([0.0, *p.translation]), p.rotation) for q, p in zip(qs, targets)])
    report("QPController.step, new target each call", *moving)

    forced = QPController(robot)
    forced._quadprog.dposv = lambda H, a: (None, None, 1)  # no unconstrained shortcut: quadprog at every step
    always = interleaved(forced.step, reference, [(q, t_d, r_d) for q in qs],
                         [(q, np.array([0.0, *t_d]), r_d) for q in qs])
    report("quadprog at every step, fixed target", *always)

    readable = QPController(robot, solver="cvxpy")
    readable.step(qs[0], t_d, r_d)  # the first solve compiles the problem (~30 ms)
    cvx = interleaved(readable.step, reference, [(q, t_d, r_d) for q in qs[:300]],
                      [(q, np.array([0.0, *t_d]), r_d) for q in qs[:300]])
    report(f"solver=cvxpy ({readable._cvx.solver_name})", *cvx, "(target < 2000 us)")
    print(f"largest relative cost difference ours vs reference: {worst:.1e}")
    # ours skips quadprog when the unconstrained minimiser satisfies every row (then it is the solution)
    binding = sum(needs_quadprog(fast, q, t_d, r_d) for q in qs[:2000])
    print(f"steps that needed quadprog (a row binds), fixed target: {binding / 20:.1f} %")


if __name__ == "__main__":
    main()
