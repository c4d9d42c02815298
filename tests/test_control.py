"""The QP controller (quadprog path), the switching error, constraints, joint-space control, simulation.

Independent references: an exhaustive active-set solution of the box-constrained
QP (exact, no solver), and a step built from DQ Robotics' kinematics and algebra.
"""
import itertools
import math

import numpy as np
import pytest

from conftest import reference_library

from umirobot_edu import QPController, UMIRobot, switching_rotation_error
from umirobot_edu.maths import quaternion as Q
from umirobot_edu.control import (
    LIMIT_MARGIN, JointSpaceController, LinearConstraint, SolverError, integrate, rotation_angle_error,
    simulate, switching_error_jacobian, table_plane_constraint, translation_error,
)
from umirobot_edu.control.joint_space import MAX_TRAJECTORY_STEPS

T = 0.008


@pytest.fixture(scope="module")
def robot():
    return UMIRobot()


@pytest.fixture(scope="module")
def ctrl(robot):
    return QPController(robot)


def random_unit(rng):
    r = rng.normal(size=4)
    return r / np.linalg.norm(r)


def random_states(n, seed, spread=1.5):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield rng.uniform(-spread, spread, 5), rng.uniform(-0.3, 0.3, 3), random_unit(rng)


def box_qp_by_enumeration(H, f, lo, hi):
    """Exact minimiser of ``u'Hu + 2f'u`` on ``lo <= u <= hi`` by trying all 3^n active sets (KKT)."""
    n = len(f)
    for pattern in itertools.product((0, -1, 1), repeat=n):  # free, at lo, at hi
        u = np.where(np.array(pattern) == -1, lo, hi)
        free = np.array(pattern) == 0
        if free.any():
            Hf = H[np.ix_(free, free)]
            u[free] = np.linalg.solve(Hf, -(f[free] + H[np.ix_(free, ~free)] @ u[~free]))
        if np.any(u < lo - 1e-12) or np.any(u > hi + 1e-12):
            continue
        g = H @ u + f  # half the gradient: >= 0 at a lower bound, <= 0 at an upper bound
        scale = 1e-9 * (1 + np.abs(g).max())
        p = np.array(pattern)
        if np.all(g[p == -1] >= -scale) and np.all(g[p == 1] <= scale):
            return u
    raise AssertionError("no KKT point found")


# -- the switching rotation error ---------------------------------------------------
def test_switching_error_is_the_shorter_of_the_two(robot):
    rng = np.random.default_rng(0)
    for _ in range(200):
        r, r_d = random_unit(rng), random_unit(rng)
        prod = Q.hamilton_product(Q.conjugate(r), r_d)
        candidates = [prod - Q.identity(), prod + Q.identity()]
        expected = min(candidates, key=np.linalg.norm)
        assert np.allclose(switching_rotation_error(r, r_d), expected, atol=1e-14)
        # the short way round: ||e||^2 = 2 - 2 cos(angle/2) with angle in [0, pi]
        angle = rotation_angle_error(r, r_d)
        assert np.isclose(np.linalg.norm(expected) ** 2, 2 - 2 * math.cos(angle / 2), atol=1e-12)
        assert np.isclose(np.linalg.norm(switching_rotation_error(r, -r_d)), np.linalg.norm(expected))


def test_switching_error_jacobian_matches_central_differences(robot):
    eps = 1e-6
    for q, _, r_d in random_states(20, seed=1):
        J_e = switching_error_jacobian(r_d, robot.rotation_jacobian(q))
        base = np.sign(switching_rotation_error(robot.fkine(q).rotation, r_d)[0] + 1.0)
        for j in range(5):
            dq = np.zeros(5)
            dq[j] = eps
            hi = switching_rotation_error(robot.fkine(q + dq).rotation, r_d)
            lo = switching_rotation_error(robot.fkine(q - dq).rotation, r_d)
            if np.sign(hi[0] + 1.0) == np.sign(lo[0] + 1.0) == base:  # no switch inside the stencil
                assert np.allclose((hi - lo) / (2 * eps), J_e[:, j], atol=1e-8)



def test_switching_error_jacobian_is_the_same_on_both_branches(robot):
    """e = r* r_d - 1 and e = r* r_d + 1 have one Jacobian: check each branch by central differences."""
    eps, seen = 1e-6, set()
    rng = np.random.default_rng(9)
    for _ in range(40):
        q = rng.uniform(-1.4, 1.4, 5)
        r = robot.fkine(q).rotation
        # a target near r (Re(r* r_d) > 0) or near -r (Re(r* r_d) < 0): both branches, far from the switch
        r_d = Q.normalize(rng.choice([1.0, -1.0]) * r + 0.3 * rng.normal(size=4))
        branch = float(Q.hamilton_product(Q.conjugate(r), r_d)[0]) >= 0.0
        J_e = switching_error_jacobian(r_d, robot.rotation_jacobian(q))
        for j in range(5):
            dq = np.zeros(5)
            dq[j] = eps
            hi = switching_rotation_error(robot.fkine(q + dq).rotation, r_d)
            lo = switching_rotation_error(robot.fkine(q - dq).rotation, r_d)
            assert np.allclose((hi - lo) / (2 * eps), J_e[:, j], atol=1e-8)
        seen.add(branch)
    assert seen == {True, False}


def test_translation_error_is_vec4_of_the_difference():
    assert translation_error([0.2, -0.1, 0.3], [0.1, 0.1, 0.1]).tolist() == pytest.approx([0.0, 0.1, -0.2, 0.2])
    with pytest.raises(ValueError, match="t_d"):
        translation_error([0.0, 0.0, 0.0], [0.1, 0.2])

# -- the QP: same optimum as independent references ----------------------------------
def test_qp_matrices_reproduce_the_cost(ctrl):
    rng = np.random.default_rng(2)
    for q, t_d, r_d in random_states(30, seed=2):
        H, f, W, w = ctrl.qp_matrices(q, t_d, r_d)
        c0 = ctrl.cost(q, t_d, r_d, np.zeros(5))
        for _ in range(3):
            u = rng.normal(size=5)
            assert np.isclose(ctrl.cost(q, t_d, r_d, u), u @ H @ u + 2 * f @ u + c0, rtol=1e-12, atol=1e-15)
        assert np.allclose(W, np.vstack([-np.eye(5), np.eye(5)]))
        assert np.array_equal(w, np.concatenate([q - ctrl.robot.q_min, ctrl.robot.q_max - q]))  # gain 1


def test_quadprog_matches_exhaustive_active_set_solution(ctrl):
    n_active = 0
    # spread 1.56: many states near a limit, so bounds are active in many of them
    for q, t_d, r_d in random_states(120, seed=3, spread=1.5707):
        H, f, W, w = ctrl.qp_matrices(q, t_d, r_d)
        lo, hi = -w[:5], w[5:]
        exact = box_qp_by_enumeration(H, f, lo, hi)
        u = ctrl.step(q, t_d, r_d)
        c_exact, c = ctrl.cost(q, t_d, r_d, exact), ctrl.cost(q, t_d, r_d, u)
        assert abs(c - c_exact) <= 1e-9 * c_exact + 1e-15
        n_active += bool(np.any(np.isclose(exact, lo) | np.isclose(exact, hi)))
    assert n_active >= 5, "the sample should exercise active joint limits"


def dq_reference_step(ref, dqr, q, t_d, r_d, q_min, q_max, alpha=0.999, lam=0.01, eta=4.0):
    """The controller rebuilt from DQ Robotics: fkm, Jacobians, H-(r_d) C4 J_r, H and f of docs/robot-facts.md#as-a-qp."""
    import dqrobotics as dq
    import quadprog

    x = ref.fkm(q)
    J = ref.pose_jacobian(q)
    Jt = dqr.DQ_Kinematics.translation_jacobian(J, x)
    Jr = dqr.DQ_Kinematics.rotation_jacobian(J)
    rd = dq.DQ(r_d)
    err = dq.conj(x.rotation()) * rd
    e_minus, e_plus = dq.vec4(err - 1), dq.vec4(err + 1)
    e = e_minus if np.linalg.norm(e_minus) <= np.linalg.norm(e_plus) else e_plus
    Je = dq.haminus4(rd) @ dq.C4() @ Jr
    et = dq.vec4(x.translation() - dq.DQ([0.0, *t_d]))
    H = alpha * Jt.T @ Jt + (1 - alpha) * Je.T @ Je + lam**2 * np.eye(5)
    f = eta * (alpha * Jt.T @ et + (1 - alpha) * Je.T @ e)
    lo, hi = q_min - q, q_max - q    # the paper's rows, gain 1
    return quadprog.solve_qp(H, -f, np.hstack([np.eye(5), -np.eye(5)]), np.concatenate([lo, -hi]), 0)[0]


def test_step_matches_a_dq_robotics_reference(robot, ctrl):
    dqr = reference_library("dqrobotics.robot_modeling")
    dh = robot.dh
    ref = dqr.DQ_SerialManipulatorDH(np.array([dh.theta, dh.d, dh.a, dh.alpha, [0.0] * 5]))
    for q, t_d, r_d in random_states(100, seed=4, spread=1.55):
        u_ref = dq_reference_step(ref, dqr, q, t_d, r_d, robot.q_min, robot.q_max)
        u = ctrl.step(q, t_d, r_d)
        c_ref, c = ctrl.cost(q, t_d, r_d, u_ref), ctrl.cost(q, t_d, r_d, u)
        assert abs(c - c_ref) <= 1e-9 * c_ref
        assert np.allclose(u, u_ref, atol=1e-6)


def test_r_d_and_minus_r_d_give_the_same_control(ctrl):
    for q, t_d, r_d in random_states(50, seed=5):
        assert np.allclose(ctrl.step(q, t_d, r_d), ctrl.step(q, t_d, -r_d), atol=1e-10)
        assert np.isclose(ctrl.cost(q, t_d, r_d, np.ones(5)), ctrl.cost(q, t_d, -r_d, np.ones(5)), rtol=1e-12)


def test_non_unit_r_d_is_normalised(ctrl):
    for q, t_d, r_d in random_states(10, seed=6):
        assert np.allclose(ctrl.step(q, t_d, 3.7 * r_d), ctrl.step(q, t_d, r_d), atol=1e-10)
        assert np.allclose(ctrl.step(q, t_d, list(1e-3 * r_d)), ctrl.step(q, t_d, r_d), atol=1e-10)


@pytest.mark.parametrize("r_d", [np.zeros(4), [np.nan, 0, 0, 1], [1, 0, np.inf, 0], [1, 0, 0], "abcd"])
def test_bad_r_d_raises_value_error(ctrl, r_d):
    with pytest.raises(ValueError, match="r_d"):
        ctrl.step(np.zeros(5), [0.1, 0, 0.1], r_d)


@pytest.mark.parametrize(
    "q, t_d, match",
    [(np.zeros(4), [0.1, 0, 0.1], "shape"), ([0, 0, np.nan, 0, 0], [0.1, 0, 0.1], "finite"),
     (np.zeros(5), [0.1, 0.0], "t_d"), (np.zeros(5), [0.1, np.nan, 0.0], "t_d")],
)
def test_bad_q_or_t_d_raises_value_error(ctrl, q, t_d, match):
    with pytest.raises(ValueError, match=match):
        ctrl.step(q, t_d, [1, 0, 0, 0])


@pytest.mark.parametrize("kwargs", [{"alpha": 1.5}, {"damping": -1}, {"gain": 0}, {"sampling_time": 0},
                                    {"solver": "gurobi"}, {"alpha": math.nan}, {"limit_gain": 200.0},
                                    {"limit_gain": 0.0}])
def test_bad_parameters_raise_value_error(robot, kwargs):
    with pytest.raises(ValueError):
        QPController(robot, **kwargs)


# -- constraints and solver failures ----------------------------------------------
def test_extra_rows_are_respected_and_cost_more(robot, ctrl):
    limited = QPController(robot)
    limited.add_constraint(np.array([[1.0, 0, 0, 0, 0], [0, -1.0, 0, 0, 0]]), [0.05, 0.05])
    binding = 0
    for q, t_d, r_d in random_states(40, seed=7):
        u, u_free = limited.step(q, t_d, r_d), ctrl.step(q, t_d, r_d)
        assert u[0] <= 0.05 + 1e-9 and -u[1] <= 0.05 + 1e-9
        assert limited.cost(q, t_d, r_d, u) >= ctrl.cost(q, t_d, r_d, u_free) * (1 - 1e-12)
        binding += u_free[0] > 0.05 or -u_free[1] > 0.05
    assert binding > 5


def test_table_plane_keeps_the_flange_above_the_table(robot):
    q0 = np.array([0.0, 0.3, 0.3, 0.0, 0.0])
    start = robot.fkine(q0)
    height = start.translation[2] - 0.02
    t_d = start.translation + [0.0, 0.0, -0.08]  # 8 cm down: through the table
    free = simulate(QPController(robot), q0, t_d, start.rotation, 2.0)
    assert free.translation_error[-1] < 1e-3  # without the table it goes there
    ctrl = QPController(robot)
    plane = ctrl.keep_above_table(height)
    assert ctrl.constraints == (plane,)
    res = simulate(ctrl, q0, t_d, start.rotation, 2.0)
    z = robot.fkine(res.q).translation[:, 2]
    assert z.min() >= height - 1e-5  # the linearised row holds up to second-order terms
    assert z[-1] < height + 1e-3  # and it does go down to the table
    ctrl.remove_constraint(plane)
    assert ctrl.constraints == ()


def test_table_plane_constraint_row(robot):
    c = table_plane_constraint(0.05, sampling_time=T)
    q = np.array([0.2, 0.1, -0.3, 0.4, 0.0])
    pose, J_t, _ = robot.fkine_and_jacobians(q)
    W, w = c.rows(q, pose, J_t)
    assert np.allclose(W, -J_t[3:4]) and np.allclose(w, (pose.translation[2] - 0.05) / T)


@pytest.mark.parametrize("bad", [(np.ones((2, 5)), np.ones(3)), (np.ones((1, 4)), np.ones(1)),
                                 (np.ones((1, 5)), [np.nan])])
def test_bad_constraint_rows_raise(ctrl, bad):
    with pytest.raises(ValueError):
        QPController(ctrl.robot).add_constraint(*bad)


def test_inconsistent_constraints_raise_solver_error_naming_quadprog(robot):
    ctrl = QPController(robot)
    ctrl.add_constraint(np.array([[1.0, 0, 0, 0, 0], [-1.0, 0, 0, 0, 0]]), [-1.0, -1.0])  # u0 <= -1, u0 >= 1
    with pytest.raises(SolverError, match="quadprog"):
        ctrl.step(np.zeros(5), [0.1, 0.0, 0.1], [1, 0, 0, 0])


def test_garbage_from_the_solver_is_refused(robot, monkeypatch):
    import quadprog

    ctrl = QPController(robot)
    # no unconstrained shortcut: every step goes to quadprog
    monkeypatch.setattr(ctrl._quadprog, "dposv", lambda H, a: (None, None, 1))
    monkeypatch.setattr(quadprog, "solve_qp", lambda *a: (np.full(5, np.nan),))
    with pytest.raises(SolverError, match="quadprog.*no usable solution"):
        ctrl.step(np.zeros(5), [0.1, 0.0, 0.1], [1, 0, 0, 0])
    monkeypatch.setattr(quadprog, "solve_qp", lambda *a: (np.full(5, 1e3),))  # far past the limits
    with pytest.raises(SolverError, match="quadprog.*violating"):
        ctrl.step(np.zeros(5), [0.1, 0.0, 0.1], [1, 0, 0, 0])


def test_garbage_from_the_cholesky_solve_falls_back_to_quadprog(robot, monkeypatch):
    ctrl, reference = QPController(robot), QPController(robot)
    monkeypatch.setattr(reference._quadprog, "dposv", lambda H, a: (None, None, 1))  # quadprog only
    for garbage in (np.full(5, np.nan), np.full(5, 1e3)):
        monkeypatch.setattr(ctrl._quadprog, "dposv", lambda H, a, g=garbage: (None, g.copy(), 0))
        for q, t_d, r_d in random_states(10, seed=12):
            assert np.allclose(ctrl.step(q, t_d, r_d), reference.step(q, t_d, r_d), atol=1e-12)


def test_zero_damping_singular_hessian_names_quadprog(robot):
    ctrl = QPController(robot, damping=0.0, alpha=1.0)  # J_t has rank <= 3 < 5: H singular
    with pytest.raises(SolverError, match="quadprog.*damping"):
        ctrl.step(np.zeros(5), [0.1, 0.0, 0.1], [1, 0, 0, 0])


# -- closed loop --------------------------------------------------------------------
def test_converges_to_reachable_targets(robot, ctrl):
    rng = np.random.default_rng(8)
    for _ in range(6):
        q_target = rng.uniform(-1.2, 1.2, 5)
        q0 = np.clip(q_target + rng.uniform(-0.5, 0.5, 5), -1.5, 1.5)
        pose = robot.fkine(q_target)
        res = simulate(ctrl, q0, pose.translation, pose.rotation, 8.0)
        assert res.translation_error[0] > 0.01
        assert res.translation_error[-1] < 1e-4  # 0.1 mm
        assert res.rotation_error[-1] < math.radians(0.5)
        assert np.all(np.diff(res.translation_error[: int(0.5 / T)]) < 1e-9)  # monotone at first


def test_simulate_result_shapes_and_moving_targets(robot, ctrl):
    p = robot.fkine(np.zeros(5))
    res = simulate(ctrl, np.zeros(5), lambda t: p.translation + [0, 0.02 * math.sin(t), 0], p.rotation, 0.5)
    n = int(round(0.5 / T)) + 1
    assert res.time.shape == (n,) and res.q.shape == (n, 5) and res.u.shape == (n, 5)
    assert res.translation_error.shape == res.rotation_error.shape == (n,)
    assert np.allclose(res.q[1:], res.q[:-1] + res.u[:-1] * T)
    assert res.translation_error.max() < 0.01  # it follows the moving target
    with pytest.raises(ValueError, match="sampling_time"):
        simulate(ctrl, np.zeros(5), p.translation, p.rotation, 0.1, T=0.01)


def test_starting_outside_the_limits_comes_back_inside(robot, ctrl):
    q0 = robot.q_max + np.array([0.05, 0.0, 0.02, 0.0, 0.1])
    res = simulate(ctrl, q0, [0.1, 0.1, 0.1], [1, 0, 0, 0], 0.1)
    assert bool(robot.within_limits(res.q[1:]).all())


def test_the_default_rows_are_the_papers_exactly(robot):
    # docs/robot-facts.md#joint-limit-rows: W = [-I; I], w = [q - q_min; q_max - q], gain 1
    ctrl = QPController(robot)
    assert ctrl.limit_gain == 1.0
    rng = np.random.default_rng(14)
    for _ in range(20):
        q = rng.uniform(robot.q_min, robot.q_max)
        t_d, r_d = rng.uniform(-0.2, 0.2, 3), Q.normalize(rng.normal(size=4))
        _, _, W, w = ctrl.qp_matrices(q, t_d, r_d)
        assert np.array_equal(W, np.vstack([-np.eye(5), np.eye(5)]))
        assert np.array_equal(w, np.concatenate([q - robot.q_min, robot.q_max - q]))
        _, _, W_fast, w_fast = ctrl._quadprog.matrices(q, t_d, r_d)   # what step() runs
        assert np.array_equal(W_fast, W) and np.array_equal(w_fast, w)


def test_the_paper_gain_slows_joints_near_their_limits(robot):
    ctrl = QPController(robot)
    # pushed hard against joint 0's upper limit: it approaches like 1 - exp(-t), never past it
    res = simulate(ctrl, np.zeros(5), [0.0, 10.0, 0.1], [1, 0, 0, 0], 2.0)
    gap = math.pi / 2 - res.q[:, 0]
    assert np.all(gap > 0) and np.all(res.u[:, 0] <= gap * 1.0 + 1e-12)
    assert gap[-1] == pytest.approx(math.pi / 2 * (1 - T) ** (len(gap) - 1), rel=0.05)
    assert gap[-1] > 0.2  # after 2 s still ~exp(-2) of the way: the paper's gain is gentle


def test_the_discrete_time_bound_stops_joints_on_their_limits(robot):
    # k = 1/T: the largest step that stays inside in one sample
    fast = QPController(robot, limit_gain=1 / T)
    assert fast.limit_gain == pytest.approx(125.0)
    _, _, _, w = fast.qp_matrices(np.zeros(5), [0.1, 0, 0.1], [1, 0, 0, 0])
    assert np.allclose(w, np.full(10, (math.pi / 2 - LIMIT_MARGIN) / T))   # shrunk: k T = 1 leaves no slack
    res = simulate(fast, np.zeros(5), [0.0, 10.0, 0.1], [1, 0, 0, 0], 2.0)
    gap = math.pi / 2 - res.q[:, 0]
    assert np.all(gap >= 0) and gap[1] < 1e-9    # on its limit after one step: not slowed down before it
    assert QPController(robot, sampling_time=0.016, limit_gain=62.5).limit_gain == 62.5


def test_a_table_row_below_the_plane_needs_the_discrete_time_bound(robot):
    # why the teleoperation master and the panel's jog pass limit_gain = 1/T: from a flange 1 cm below
    # the plane, the paper's rows (|u| <= distance to the limit) cannot lift it at the plane's rate 1/T
    q = np.array([0.0, 1.2, 0.4, 0.3, 0.0])
    height = robot.fkine(q).translation[2] + 0.01
    paper, one_step = QPController(robot), QPController(robot, limit_gain=1 / T)
    for ctrl in (paper, one_step):
        ctrl.keep_above_table(height)
    with pytest.raises(SolverError, match="quadprog"):
        paper.step(q, [0.15, 0.0, 0.1], [1, 0, 0, 0])
    u = one_step.step(q, [0.15, 0.0, 0.1], [1, 0, 0, 0])
    assert robot.fkine(q).translation[2] + robot.translation_jacobian(q)[3] @ u * T >= height - 1e-9


@pytest.mark.parametrize("bad", [None, "fast", math.inf, -1.0, 1 / T * 1.01])
def test_bad_limit_gain_says_what_is_expected(robot, bad):
    with pytest.raises(ValueError, match=r"limit_gain must be in \(0, 1/sampling_time\]"):
        QPController(robot, limit_gain=bad)


def printed_rotation_term_step(robot, q, t_d, r_d, alpha=0.999, lam=0.01, eta=4.0):
    """The paper's cost as printed: ``||J_r u + eta vec4(e)||^2`` (J_r, not J_e), minimised by least squares."""
    pose, J_t, J_r = robot.fkine_and_jacobians(q)
    A = np.vstack([math.sqrt(alpha) * J_t, math.sqrt(1 - alpha) * J_r, lam * np.eye(5)])
    b = -eta * np.concatenate([math.sqrt(alpha) * translation_error(pose.translation, t_d),
                               math.sqrt(1 - alpha) * switching_rotation_error(pose.rotation, r_d), np.zeros(5)])
    return np.linalg.lstsq(A, b, rcond=None)[0]


def test_printed_rotation_term_drifts_away_while_the_error_jacobian_converges(robot):
    # lecture 11 (docs/robot-facts.md#rotation-term-printed-vs-working): a wrist target 0.5 rad away,
    # eta 4, lambda 0.01, alpha 0.999, 4 s at T = 8 ms
    q0 = np.array([0.0, 0.3, 0.2, 0.0, 0.0])
    goal = robot.fkine(q0 + [0, 0, 0, 0.5, 0])
    assert rotation_angle_error(robot.fkine(q0).rotation, goal.rotation) == pytest.approx(0.5)
    working = simulate(QPController(robot), q0, goal.translation, goal.rotation, 4.0)
    q, printed = q0.copy(), []
    for _ in range(int(round(4.0 / T)) + 1):
        printed.append(rotation_angle_error(robot.fkine(q).rotation, goal.rotation))
        q = integrate(q, printed_rotation_term_step(robot, q, goal.translation, goal.rotation), T,
                      robot.q_min, robot.q_max)
    assert working.rotation_error[-1] < math.radians(0.01)
    assert printed[-1] > math.radians(45)          # grown well past the 28.6 degrees it started from
    assert max(printed) > 2 * printed[0]


# -- configuration-space control -----------------------------------------------------
def test_joint_space_controller_rate_and_limits(robot):
    js = JointSpaceController(robot)
    assert js.max_step == pytest.approx(math.radians(1))
    q = np.zeros(5)
    q_d = np.array([0.5, -0.005, 3.0, -3.0, 0.0])
    traj = js.trajectory(q, q_d, 200)
    assert np.all(np.abs(np.diff(traj, axis=0)) <= js.max_step + 1e-15)
    assert np.allclose(traj[-1], np.clip(q_d, robot.q_min, robot.q_max))
    assert np.allclose(traj[1], [math.radians(1), -0.005, math.radians(1), -math.radians(1), 0.0])
    assert np.all((traj >= robot.q_min) & (traj <= robot.q_max))
    outside = js.step(robot.q_max + 0.3, robot.q_max + 1.0)
    assert np.all(outside <= robot.q_max)
    with pytest.raises(ValueError):
        js.step(np.zeros(4), q_d)
    with pytest.raises(ValueError):
        JointSpaceController(robot, max_step=0.0)


def test_fixed_constraint_constructor_validates():
    c = LinearConstraint.fixed([1.0, 0, 0, 0, 0], 0.5)
    assert c.n_rows == 1


def test_joint_space_trajectory_refuses_too_many_or_fractional_steps(robot):
    js = JointSpaceController(robot)
    assert js.trajectory(np.zeros(5), np.ones(5), 0).shape == (1, 5)
    for bad in (MAX_TRAJECTORY_STEPS + 1, 2.5, -1, "10", float("nan"), True):
        with pytest.raises(ValueError, match="steps"):
            js.trajectory(np.zeros(5), np.ones(5), bad)


# -- one integration step -----------------------------------------------------------
def test_integrate_is_q_plus_u_T_clipped_to_the_limits(robot):
    q, u = np.array([0.0, 1.5, -1.5, 0.2, 0.0]), np.array([1.0, 20.0, -20.0, -1.0, 0.0])
    out = integrate(q, u, 0.008, robot.q_min, robot.q_max)
    assert out.tolist() == [0.008, math.pi / 2, -math.pi / 2, 0.2 - 0.008, 0.0]
    # inside the limits it is exactly q + u T (what simulate's samples satisfy)
    q_in = np.array([0.1, -0.2, 0.3, 0.0, 0.5])
    assert np.array_equal(integrate(q_in, u / 10, 0.008, robot.q_min, robot.q_max), q_in + u / 10 * 0.008)


@pytest.mark.parametrize("args, match", [
    ((np.zeros(4), np.zeros(5), 0.008), "q must have shape"),
    ((np.zeros(5), [0, 0, np.nan, 0, 0], 0.008), "u must be finite"),
    ((np.zeros(5), np.zeros(5), 0.0), "sampling_time_s"),
    ((np.zeros(5), np.zeros(5), "fast"), "sampling_time_s"),
])
def test_integrate_refuses_bad_input(robot, args, match):
    with pytest.raises(ValueError, match=match):
        integrate(*args, robot.q_min, robot.q_max)


def test_the_switching_rule_is_strict_as_in_the_paper_and_the_original_code():
    """Half a turn away (w = 0 in r* r_d) both errors have norm sqrt(2): the strict < takes e+ = r* r_d + 1."""
    from umirobot_edu.control.errors import branch_offset, switching_rotation_error
    from umirobot_edu.maths import quaternion as quat

    r_d, r = np.array([1.0, 0, 0, 0]), np.array([0.0, 1.0, 0, 0])  # a half turn about x: exactly w = 0
    p = quat.hamilton_product(quat.conjugate(r), r_d)
    assert p[0] == 0.0
    e = switching_rotation_error(r, r_d)
    assert np.allclose(e, p + np.array([1.0, 0, 0, 0]), atol=1e-12), e
    assert branch_offset(0.0) == 1.0 and branch_offset(1e-15) == -1.0 and branch_offset(-1e-15) == 1.0
