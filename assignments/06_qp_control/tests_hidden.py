"""Hidden tests of assignment 06 (run by the grader, never shipped to students).

The QP is badly conditioned (smallest Hessian eigenvalue ~7e-4), so solutions
are compared by their cost, evaluated here from the reference's Jacobians,
not element by element.
"""
import numpy as np

from umirobot_edu.instructor.grading.checks import Failure, as_array, expect, fmt

LIMIT = np.pi / 2
ALPHA, LAM, ETA = 0.999, 0.01, 4.0


def _cost(u, e_t, e_r, Jt, Je, alpha=ALPHA, lam=LAM, eta=ETA):
    return (alpha * np.sum((Jt @ u + eta * e_t) ** 2) + (1 - alpha) * np.sum((Je @ u + eta * e_r) ** 2)
            + lam ** 2 * np.sum(u ** 2))


def _goal(rng, spread=1.2):
    return rng.uniform(-spread, spread, size=5)


def _check_limits(u, q, q_min, q_max, call):
    over = np.flatnonzero((u > q_max - q + 1e-6) | (-u > q - q_min + 1e-6))
    if over.size:
        i = int(over[0])
        raise Failure(f"{call}: u[{i}] = {u[i]:.6g} breaks the constraint {q_min[i] - q[i]:.6g} <= u[{i}] <= "
                      f"{q_max[i] - q[i]:.6g}")


def _expect_optimal_or_better(student, ref, q, td, rd, call):
    """The student's u at a valid state, required to cost no more than the optimum (so that a u of zeros
    or an identity cannot earn the limit tests; an unconstrained u costs less and fails the rows); returns it."""
    u = as_array(student.qp_control(q, td, rd), call, (5,))
    terms = ref.task_errors_and_jacobians(q, td, rd)
    mine, best = _cost(u, *terms), _cost(as_array(ref.qp_control(q, td, rd), "reference", (5,)), *terms)
    expect(mine <= best + 1e-6 * max(1.0, best),
           f"{call}: the cost of your u = {fmt(u)} is {mine:.9g}, the optimum is {best:.9g}")
    return u


def test_qp_is_optimal(student, ref, rng):
    for _ in range(4):
        q, q_goal = rng.uniform(-1.3, 1.3, size=5), _goal(rng)
        td, rd, _, _ = ref.pose_and_jacobians(q_goal)
        call = f"qp_control({fmt(q)}, {fmt(td)}, {fmt(rd)})"
        u = as_array(student.qp_control(q, td, rd), call, (5,))
        u_ref = as_array(ref.qp_control(q, td, rd), "reference", (5,))
        terms = ref.task_errors_and_jacobians(q, td, rd)
        mine, best = _cost(u, *terms), _cost(u_ref, *terms)
        expect(mine <= best + 1e-6 * max(1.0, best),
               f"{call}: the cost of your u = {fmt(u)} is {mine:.9g}, the optimum is {best:.9g}")


def test_qp_respects_limits_near_them(student, ref, rng):
    q_min, q_max = -LIMIT * np.ones(5), LIMIT * np.ones(5)
    for _ in range(4):
        q = rng.uniform(-LIMIT, LIMIT, size=5)
        q[rng.integers(0, 5, size=2)] = rng.choice([-LIMIT, LIMIT], size=2) * (1 - 1e-4)
        td, rd, _, _ = ref.pose_and_jacobians(-q)  # a goal on the far side pushes toward the limits
        call = f"qp_control({fmt(q)}, ...)"
        # at least as good as the optimum (an unconstrained u is better, and breaks a row), then the rows
        _check_limits(_expect_optimal_or_better(student, ref, q, td, rd, call), q, q_min, q_max, call)


def test_qp_custom_limits_and_weights(student, ref, rng):
    q_min, q_max = -0.6 * np.ones(5), 0.8 * np.ones(5)
    for _ in range(3):
        q = rng.uniform(-0.6, 0.8, size=5)
        td, rd, _, _ = ref.pose_and_jacobians(_goal(rng))
        args = (q, td, rd, 0.9, 0.05, 2.0, q_min, q_max)
        call = f"qp_control({fmt(q)}, td, rd, alpha=0.9, lam=0.05, eta=2.0, q_min=-0.6, q_max=0.8)"
        u = as_array(student.qp_control(*args), call, (5,))
        _check_limits(u, q, q_min, q_max, call)
        terms = ref.task_errors_and_jacobians(q, td, rd)
        mine = _cost(u, *terms, alpha=0.9, lam=0.05, eta=2.0)
        best = _cost(as_array(ref.qp_control(*args), "reference", (5,)), *terms, alpha=0.9, lam=0.05, eta=2.0)
        expect(mine <= best + 1e-6 * max(1.0, best), f"{call}: cost {mine:.9g}, optimum {best:.9g}")


def test_closed_loop_never_crosses_limits(student, ref, rng):
    # an unreachable goal far outside the workspace: the joints run into their limits
    q = rng.uniform(-0.5, 0.5, size=5)
    td, rd = np.array([0.6, 0.4, -0.3]), np.array([0.0, 1.0, 0.0, 0.0])
    _expect_optimal_or_better(student, ref, q, td, rd, f"qp_control({fmt(q)}, ...) at step 0")  # no u = 0
    for step in range(40):
        u = as_array(student.qp_control(q, td, rd), f"qp_control({fmt(q)}, ...) at step {step}", (5,))
        q = q + 0.05 * u
        expect(np.all(np.abs(q) <= LIMIT + 1e-6),
               f"after step {step} of q += 0.05 u toward an unreachable goal, q = {fmt(q)} left [-pi/2, pi/2]")
        q = np.clip(q, -LIMIT, LIMIT)  # within solver tolerance


def test_closed_loop_converges(student, ref, rng):
    q_goal = _goal(rng, 0.9)
    td, rd, _, _ = ref.pose_and_jacobians(q_goal)
    q = q_goal + rng.uniform(-0.2, 0.2, size=5)
    for step in range(60):
        q = np.clip(q + 0.05 * as_array(student.qp_control(q, td, rd), f"qp_control at step {step}", (5,)),
                    -LIMIT, LIMIT)
    t = ref.pose_and_jacobians(q)[0]
    expect(np.linalg.norm(t - td) < 2e-3, f"toward the pose of q={fmt(q_goal)}, 60 steps of q += 0.05 u ended "
           f"{np.linalg.norm(t - td) * 1000:.3g} mm from the goal (expected < 2 mm)")


def test_rejects_q_outside_limits(student, ref, rng):
    td, rd, _, _ = ref.pose_and_jacobians(np.zeros(5))
    q = rng.uniform(-1.0, 1.0, size=5)
    _expect_optimal_or_better(student, ref, q, td, rd, f"qp_control({fmt(q)}, ...) inside the limits")  # first a value
    student.raises("ValueError", "qp_control", np.array([2.0, 0, 0, 0, 0]), td, rd)
