"""The controller QP written in cvxpy, line by line as in the equations.

It is the paper's QP with the original code's error Jacobian ``J_e`` (the
paper prints ``J_r`` in the rotation term; ``docs/robot-facts.md``).

This is the code lecture 12 shows. With the joint velocity ``u`` as the
decision variable, the controller solves at every sampling instant::

    minimise    alpha ||J_t u + eta vec4(t - t_d)||^2
              + (1 - alpha) ||J_e u + eta vec4(e)||^2
              + lambda^2 ||u||^2
    subject to  W u <= w,   W = [-I; I],   w = k [q - q_min; q_max - q]

where ``J_e = H-(r_d) C4 J_r`` is the Jacobian of the switching rotation
error ``e``, and ``k = 1`` 1/s by default, the paper's rows (any ``k <= 1/T``
keeps the next target ``q + u T`` inside the joint limits; see
:mod:`umirobot_edu.control.qp`; the readable
``H, f, W, w`` are :meth:`~umirobot_edu.control.qp.QPController.qp_matrices`).

Everything that changes from one instant to the next (``J_t``, ``t - t_d``,
``J_e``, ``e``, ``w``) is a ``cp.Parameter``: the problem is built **once**
and re-solved with new parameter values. cvxpy compiles it only once because
the problem is DPP (Disciplined Parametrized Programming: parameters enter
only as ``parameter @ variable`` or ``parameter + affine``). The first solve
costs ~30 ms, the next ones ~1.3 ms (most of it cvxpy's own bookkeeping; the
solver itself takes ~0.15 ms).

Usage from the library: ``QPController(robot, solver="cvxpy")``. This module
imports cvxpy (about 1 s), so it is loaded only when that solver is asked for.
"""
from __future__ import annotations

import cvxpy as cp
import numpy as np

from .constraints import SolverError


def _osqp_polish_key() -> str:
    """OSQP renamed its option ``polish`` to ``polishing`` in version 1.0."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return "polish" if int(version("osqp").split(".")[0]) < 1 else "polishing"
    except (PackageNotFoundError, ValueError):
        return "polishing"


#: Tight tolerances for comparing with quadprog (the default ones are the solver's own).
TIGHT_OPTIONS = {
    "CLARABEL": {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12, "tol_ktratio": 1e-10},
    "OSQP": {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 200000, _osqp_polish_key(): True},
}


class CvxpyQP:
    """The controller's QP as a parametrised cvxpy problem (built once, re-solved each step)."""

    def __init__(self, n: int, alpha: float, damping: float, gain: float,
                 solver: str = "CLARABEL", options: dict | None = None):
        solver = solver.upper()
        if solver not in cp.installed_solvers():
            raise ValueError(f"cvxpy solver {solver!r} is not installed; installed: {cp.installed_solvers()}")
        if solver == "PROXQP":
            raise ValueError("PROXQP fails on the second solve of a cvxpy problem here; use CLARABEL or OSQP")
        self.n, self.alpha, self.damping, self.gain = n, alpha, damping, gain
        self.solver_name = solver
        self.options = dict(options or {})
        if solver == "OSQP":
            self.options.setdefault("verbose", False)
        self._n_extra = -1  # number of extra rows the problem was built for
        self.problem: cp.Problem | None = None

    def build(self, n_extra: int) -> cp.Problem:
        """Write the QP, with ``n_extra`` additional rows ``W_x u <= w_x``."""
        n, alpha, lam, eta = self.n, self.alpha, self.damping, self.gain

        u = cp.Variable(n, name="u")                  # joint velocities, rad/s
        J_t = cp.Parameter((4, n), name="J_t")         # translation Jacobian
        e_t = cp.Parameter(4, name="e_t")              # vec4(t - t_d)
        J_e = cp.Parameter((4, n), name="J_e")         # H-(r_d) C4 J_r
        e_r = cp.Parameter(4, name="e_r")              # vec4(e), the switching error
        w = cp.Parameter(2 * n, name="w")              # k [q - q_min; q_max - q]
        W = np.vstack([-np.eye(n), np.eye(n)])

        cost = (alpha * cp.sum_squares(J_t @ u + eta * e_t)
                + (1 - alpha) * cp.sum_squares(J_e @ u + eta * e_r)
                + lam**2 * cp.sum_squares(u))
        constraints = [W @ u <= w]
        if n_extra > 0:
            W_x = cp.Parameter((n_extra, n), name="W_x")  # extra rows, e.g. a table plane
            w_x = cp.Parameter(n_extra, name="w_x")
            constraints.append(W_x @ u <= w_x)

        problem = cp.Problem(cp.Minimize(cost), constraints)
        if not problem.is_dpp():  # then cvxpy would recompile it at every solve
            raise RuntimeError("the controller QP must be DPP to be compiled once")
        self.problem, self._n_extra = problem, n_extra
        self.u, self.params = u, {p.name(): p for p in problem.parameters()}
        return problem

    def solve(self, J_t, e_t, J_e, e_r, lo, hi, W_x=None, w_x=None) -> np.ndarray:
        """Set the parameters to this instant's values and solve; ``lo <= u <= hi`` are the limit rows."""
        n_extra = 0 if W_x is None else W_x.shape[0]
        if self.problem is None or n_extra != self._n_extra:
            self.build(n_extra)
        p = self.params
        p["J_t"].value, p["e_t"].value = J_t, e_t
        p["J_e"].value, p["e_r"].value = J_e, e_r
        p["w"].value = np.concatenate((-lo, hi))  # W u <= w with W = [-I; I]
        if n_extra:
            p["W_x"].value, p["w_x"].value = W_x, w_x
        try:
            self.problem.solve(solver=self.solver_name, **self.options)
        except cp.error.SolverError as exc:
            raise SolverError(f"cvxpy ({self.solver_name}) failed on the controller QP: {exc}") from exc
        if self.problem.status != cp.OPTIMAL:
            raise SolverError(f"cvxpy ({self.solver_name}) could not solve the controller QP: "
                              f"status {self.problem.status!r}")
        return np.array(self.u.value, dtype=float)
