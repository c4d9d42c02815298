"""The fused quadprog step (control/qp_fast.py) against the readable QP (QPController.qp_matrices).

Random states: q within the limits, random targets (some unreachable, some with
-r_d), several alpha, lambda, eta and limit gains, with and without extra rows
(a fixed speed limit, the table plane). H, f, W, w must agree to 1e-12; u to a
tolerance scaled by H's condition number, against quadprog run on the readable
matrices (and, for box constraints only, against an exact active-set solution in
test_control.py).
"""
import numpy as np
import pytest
import quadprog
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from umirobot_edu.control import QPController, SolverError, table_plane_constraint
from umirobot_edu.maths import UMIRobot

ROBOT = UMIRobot()


def random_state(rng):
    q = rng.uniform(ROBOT.q_min, ROBOT.q_max)
    t_d = rng.uniform(-0.3, 0.3, 3)
    r_d = rng.normal(size=4)
    r_d *= rng.choice([1.0, -1.0, 3.0, 0.2]) / np.linalg.norm(r_d)  # not normalised: the controller does it
    return q, t_d, r_d


def with_extra_rows(ctrl, kind):
    if kind == "speed":
        ctrl.add_constraint(np.vstack([np.eye(5), -np.eye(5)]), np.full(10, 2.0))
    elif kind == "table":
        ctrl.add_constraint(table_plane_constraint(-0.05, sampling_time=ctrl.sampling_time))
    elif kind == "both":
        ctrl.add_constraint(np.array([[1.0, 1.0, 0, 0, 0]]), [0.5])
        ctrl.keep_above_table(-0.05)
    return ctrl


EXTRA_KINDS = ("none", "speed", "table", "both")


def check_one_state(ctrl, q, t_d, r_d) -> bool:
    """The fused matrices equal the readable ones; the fused step equals quadprog on them (or both refuse).

    Returns whether the state was solvable (the table plane can make one infeasible).
    """
    H, f, W, w = ctrl.qp_matrices(q, t_d, r_d)
    H_fast, f_fast, W_fast, w_fast = ctrl._quadprog.matrices(q, t_d, r_d)
    for name, ours, readable in (("H", H_fast, H), ("f", f_fast, f), ("W", W_fast, W), ("w", w_fast, w)):
        assert ours.shape == readable.shape, name
        np.testing.assert_allclose(ours, readable, rtol=1e-12, atol=1e-12, err_msg=name)
    try:
        u_readable = quadprog.solve_qp(H, -f, -W.T, -w, 0)[0]
    except ValueError:  # infeasible: the fused step must refuse it as well
        with pytest.raises(SolverError, match="quadprog"):
            ctrl.step(q, t_d, r_d)
        return False
    u = ctrl.step(q, t_d, r_d)
    tol = 1e-12 * np.linalg.cond(H) * (1.0 + np.linalg.norm(u))
    assert np.linalg.norm(u - u_readable) <= tol, (q, t_d, r_d)
    assert np.all(W @ u <= w + 1e-9 * np.maximum(1.0, np.abs(w)))
    return True


SOLVED: list[bool] = []


@settings(max_examples=240, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(alpha=st.sampled_from((0.0, 0.5, 0.999, 1.0)) | st.floats(0.0, 1.0),
       damping=st.floats(1e-3, 0.3), gain=st.floats(0.5, 20.0),
       limit_gain=st.sampled_from((1.0, 125.0)) | st.floats(1.0, 125.0),  # k: the paper's 1, and 1/T
       extra=st.sampled_from(EXTRA_KINDS), seed=st.integers(0, 2**32 - 1))
def test_fast_matrices_and_solution_match_the_readable_qp(alpha, damping, gain, limit_gain, extra, seed):
    """One property over every parameter and every kind of extra row (derandomized: the same examples
    on every run and machine), each example a random state within the limits."""
    ctrl = with_extra_rows(QPController(ROBOT, alpha=alpha, damping=damping, gain=gain, limit_gain=limit_gain),
                           extra)
    q, t_d, r_d = random_state(np.random.default_rng(seed))
    SOLVED.append(check_one_state(ctrl, q, t_d, r_d))


def test_the_property_solved_most_of_its_states():
    """Run after the property (same file, same worker): most random states are feasible, so the
    comparison of solutions, not only of matrices, was exercised."""
    if not SOLVED:
        pytest.skip("the property did not run in this process (run the file as a whole)")
    assert sum(SOLVED) >= 0.5 * len(SOLVED), f"{sum(SOLVED)} of {len(SOLVED)} solvable"


def test_fast_step_follows_changes_of_r_d_and_constraints():
    # the r_d cache must not serve a stale H-(r_d) C4, nor a removed constraint stay
    ctrl = QPController(ROBOT)
    rng = np.random.default_rng(5)
    q, t_d, r_d = random_state(rng)
    r_d = r_d / np.linalg.norm(r_d)
    for target in (r_d, -r_d, r_d[[1, 0, 3, 2]], r_d):
        np.testing.assert_allclose(ctrl._quadprog.matrices(q, t_d, target)[1], ctrl.qp_matrices(q, t_d, target)[1],
                                   rtol=1e-12, atol=1e-12)
    plane = ctrl.keep_above_table(0.0)
    assert ctrl._quadprog.matrices(q, t_d, r_d)[2].shape == (11, 5)
    ctrl.remove_constraint(plane)
    assert ctrl._quadprog.matrices(q, t_d, r_d)[2].shape == (10, 5)


def test_fast_step_does_not_keep_references_to_its_result():
    ctrl = QPController(ROBOT)
    rng = np.random.default_rng(6)
    q, t_d, r_d = random_state(rng)
    u = ctrl.step(q, t_d, r_d)
    kept = u.copy()
    ctrl.step(*random_state(rng))
    assert np.array_equal(u, kept)


def test_both_ways_of_solving_are_exercised_and_agree(monkeypatch):
    """The unconstrained Cholesky solve when no row binds, quadprog otherwise: both give the QP's solution."""
    calls = {"quadprog": 0, "steps": 0}
    solve_qp = quadprog.solve_qp

    def counting(*args):
        calls["quadprog"] += 1
        return solve_qp(*args)

    monkeypatch.setattr(quadprog, "solve_qp", counting)
    rng = np.random.default_rng(7)
    for ctrl in (QPController(ROBOT), QPController(ROBOT, limit_gain=125.0)):
        for _ in range(60):
            q, t_d, r_d = random_state(rng)
            H, f, W, w = ctrl.qp_matrices(q, t_d, r_d)
            u_readable = solve_qp(H, -f, -W.T, -w, 0)[0]
            u = ctrl.step(q, t_d, r_d)
            calls["steps"] += 1
            assert np.linalg.norm(u - u_readable) <= 1e-12 * np.linalg.cond(H) * (1.0 + np.linalg.norm(u))
    assert 10 <= calls["quadprog"] <= calls["steps"] - 10, calls
