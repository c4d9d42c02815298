"""The cvxpy formulation: DPP, same optimum as quadprog by cost, clear failures, lazy import."""
import subprocess
import sys

import numpy as np
import pytest

from umirobot_edu import QPController, UMIRobot
from umirobot_edu.control import SolverError
from umirobot_edu.control.qp_cvxpy import TIGHT_OPTIONS  # cvxpy (with OSQP, Clarabel): the [cvxpy] extra, in [test]


@pytest.fixture(scope="module")
def robot():
    return UMIRobot()


def random_states(n, seed, spread=1.5):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        r = rng.normal(size=4)
        yield rng.uniform(-spread, spread, 5), rng.uniform(-0.3, 0.3, 3), r / np.linalg.norm(r)


@pytest.mark.parametrize("name", ["CLARABEL", "OSQP"])
def test_cvxpy_reaches_the_quadprog_optimum(robot, name):
    reference = QPController(robot)
    ctrl = QPController(robot, solver="cvxpy", cvxpy_solver=name, solver_options=TIGHT_OPTIONS[name])
    assert ctrl.solver == f"cvxpy ({name})"
    for q, t_d, r_d in random_states(60, seed=20, spread=1.5707):
        c_ref = reference.cost(q, t_d, r_d, reference.step(q, t_d, r_d))
        c = reference.cost(q, t_d, r_d, ctrl.step(q, t_d, r_d))
        assert abs(c - c_ref) <= 1e-6 * c_ref


def test_default_tolerance_is_close_too(robot):
    reference, ctrl = QPController(robot), QPController(robot, solver="cvxpy")
    for q, t_d, r_d in random_states(20, seed=21):
        c_ref = reference.cost(q, t_d, r_d, reference.step(q, t_d, r_d))
        assert abs(reference.cost(q, t_d, r_d, ctrl.step(q, t_d, r_d)) - c_ref) <= 1e-6 * c_ref


def test_problem_is_built_once_and_is_dpp(robot):
    ctrl = QPController(robot, solver="cvxpy")
    ctrl.step(np.zeros(5), [0.1, 0.0, 0.1], [1, 0, 0, 0])
    problem = ctrl._cvx.problem
    assert problem.is_dpp()
    ctrl.step(np.full(5, 0.1), [0.1, 0.02, 0.1], [1, 0, 0, 0])
    assert ctrl._cvx.problem is problem  # re-solved, not rebuilt
    names = {p.name() for p in problem.parameters()}
    assert names == {"J_t", "e_t", "J_e", "e_r", "w"}


def test_extra_constraints_in_cvxpy_match_quadprog(robot):
    W, w = np.array([[1.0, 1.0, 0, 0, 0]]), np.array([0.02])
    # limit gain 1/T, as with a table guard: the paper's k = 1 cannot lift a flange that starts below the plane
    a = QPController(robot, limit_gain=1 / 0.008)
    b = QPController(robot, solver="cvxpy", solver_options=TIGHT_OPTIONS["CLARABEL"], limit_gain=1 / 0.008)
    for c in (a, b):
        c.add_constraint(W, w)
        c.keep_above_table(0.02)
    for q, t_d, r_d in random_states(20, seed=22, spread=0.8):
        u_a, u_b = a.step(q, t_d, r_d), b.step(q, t_d, r_d)
        assert (W @ u_b <= w + 1e-7).all()
        c_a, c_b = a.cost(q, t_d, r_d, u_a), a.cost(q, t_d, r_d, u_b)
        assert abs(c_a - c_b) <= 1e-6 * c_a


@pytest.mark.parametrize("name", ["CLARABEL", "OSQP"])
def test_infeasible_extra_rows_raise_solver_error_naming_cvxpy(robot, name):
    ctrl = QPController(robot, solver="cvxpy", cvxpy_solver=name)
    ctrl.add_constraint(np.array([[1.0, 0, 0, 0, 0], [-1.0, 0, 0, 0, 0]]), [-1.0, -1.0])
    with pytest.raises(SolverError, match=f"cvxpy \\({name}\\)"):
        ctrl.step(np.zeros(5), [0.1, 0.0, 0.1], [1, 0, 0, 0])


def test_unknown_or_broken_cvxpy_solver_is_refused(robot):
    with pytest.raises(ValueError, match="not installed"):
        QPController(robot, solver="cvxpy", cvxpy_solver="NO_SUCH_SOLVER")


def test_importing_the_controller_does_not_import_cvxpy():
    code = ("import sys, umirobot_edu; from umirobot_edu import QPController, UMIRobot;"
            "QPController(UMIRobot()).step([0]*5, [0.1, 0, 0.1], [1, 0, 0, 0]);"
            "assert 'cvxpy' not in sys.modules, 'cvxpy was imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_without_cvxpy_the_cvxpy_solver_says_how_to_install_it_and_quadprog_still_works():
    """The core install has no cvxpy ([cvxpy] adds it): an import of it that fails, in a fresh process."""
    code = ("import sys; sys.modules['cvxpy'] = None\n"  # `import cvxpy` raises ModuleNotFoundError
            "from umirobot_edu import QPController, UMIRobot\n"
            "QPController(UMIRobot()).step([0]*5, [0.1, 0, 0.1], [1, 0, 0, 0])\n"
            "try:\n    QPController(UMIRobot(), solver='cvxpy')\n"
            "except ModuleNotFoundError as e:\n    print(e)\n")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    assert "pip install 'umirobot-edu[cvxpy]'" in out and "solver='quadprog' needs nothing more" in out
