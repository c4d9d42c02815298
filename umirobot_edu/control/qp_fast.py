r"""What :meth:`QPController.step` runs with quadprog: :meth:`QPController.qp_matrices`, fused.

The readable source is :meth:`umirobot_edu.control.qp.QPController.qp_matrices`::

    H = alpha J_t'J_t + (1-alpha) J_e'J_e + lambda^2 I
    f = eta (alpha J_t' e_t + (1-alpha) J_e' e_r)
    W = [-I; I; W_x],   w = [k (q - q_min); k (q_max - q); w_x]

This module computes the same quantities (same names) with as few numpy calls
as it can (each costs ~0.5-1 us, more than the arithmetic on these 5 x 5 matrices):

1. one stacked buffer ``X = [[J_t, t - t_d], [J_r, vec4(r)]]`` (7 x (n+1); the zero
   first rows of ``J_t`` and ``vec4(t - t_d)`` dropped);
2. ONE product ``B X`` with the 7 x 7 ``B = diag(sqrt(weights)) blockdiag(I_3, H-(r_d) C4)``
   (kept while ``r_d`` stays, its block ``H-(r_d) C4`` written out in plain floats:
   ``[[w, x, y, z], [x, -w, -z, y], [y, z, -w, -x], [z, -y, x, -w]]``; weights ``alpha``
   on the translation rows, ``1 - alpha`` on the rotation rows), written into the top of
   a buffer ``Y`` whose last ``n`` rows are the constant ``[lambda I, 0]``::

       Y = [[sqrt(alpha) J_t,     sqrt(alpha) e_t              ],
            [sqrt(1-alpha) J_e,   sqrt(1-alpha) vec4(r* r_d)    ],
            [lambda I,            0                            ]]

   the switching rule (:func:`~umirobot_edu.control.errors.branch_offset`) then turns
   ``vec4(r* r_d)`` into ``e_r``;
3. ONE product ``P = Y'Y``: ``H = P[:n, :n]`` and ``f = eta P[:n, n]``;
4. the solution. Since ``H`` is positive definite the QP has one minimiser, so when the
   unconstrained one, ``H u = -f`` (LAPACK ``dposv``, a Cholesky solve), satisfies every
   row ``W u <= w`` it *is* the solution (quadprog's dual method starts from the same
   point and would stop there). Otherwise quadprog solves
   ``min 1/2 u'Gu - a'u  s.t.  C'u >= b`` with ``G = H``, ``a = -f``, ``C = -W'``
   (the limit part constant, Fortran order), ``b = -w``, and its answer is checked
   (:func:`~umirobot_edu.control.constraints.checked_solution`; the usual answer, inside
   every bound, in plain floats). While rows bind (quadprog's last answer had active
   rows) quadprog goes first, without the Cholesky attempt: consecutive states are alike,
   so a step after one that needed quadprog most likely needs it too.

The inputs are checked as :mod:`.validate` checks them, the usual ones (finite float64
arrays) in plain floats, anything else by :mod:`.validate` itself (its messages).

``tests/test_control_fast.py`` checks that ``H, f, W, w`` equal the readable ones
to 1e-12 on random states and that both give the same ``u``.
"""
from __future__ import annotations

import math

import numpy as np
import quadprog

from .constraints import LinearConstraint, SolverError, checked_solution, stacked_rows
from .errors import branch_offset
from .validate import as_unit_quaternion, as_vector

__all__ = ["QuadprogStep"]


def _finite_vector(x, n: int, name: str, unit: str) -> np.ndarray:
    """:func:`~umirobot_edu.control.validate.as_vector`, the usual ``x`` (a float64 array) checked in plain floats."""
    if type(x) is np.ndarray and x.shape == (n,) and x.dtype == np.float64 and math.isfinite(sum(x.tolist())):
        return x  # inf and NaN propagate through the sum
    return as_vector(x, n, name, unit)


def _unit_quaternion(h) -> list[float]:
    """:func:`~umirobot_edu.control.validate.as_unit_quaternion` of ``r_d`` as four floats (the usual ``h``
    in plain floats)."""
    if type(h) is np.ndarray and h.shape == (4,) and h.dtype == np.float64:
        w, x, y, z = h.tolist()
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        if math.isfinite(norm) and norm >= 1e-9:
            return [w / norm, x / norm, y / norm, z / norm]
    return as_unit_quaternion(h, "r_d").tolist()


def _no_cholesky_solver(H, a):
    """Stands in for LAPACK's dposv when scipy is missing: report failure, so quadprog solves."""
    return None, None, 1


class QuadprogStep:
    """The controller QP assembled in preallocated buffers and solved (see the module docstring).

    Parameters
    ----------
    robot : SerialManipulator
        The kinematic model (``fkine_and_jacobians``).
    alpha, damping, gain, limit_gain : float
        ``alpha``, ``lambda``, ``eta`` (1/s) and ``k`` (1/s), already checked by the controller.
    q_lo, q_hi : numpy.ndarray
        The joint limits (rad), already shrunk by ``LIMIT_MARGIN``.
    constraints : list of LinearConstraint
        The controller's own list of extra rows (shared: constraints added later count).
    tolerance : float
        Largest accepted constraint violation of quadprog's solution (see ``checked_solution``).
    """

    def __init__(self, robot, alpha: float, damping: float, gain: float, limit_gain: float,
                 q_lo: np.ndarray, q_hi: np.ndarray, constraints: list[LinearConstraint], tolerance: float):
        try:  # scipy comes with cvxpy; loaded here, not at import, as it takes ~0.3 s
            from scipy.linalg.lapack import dposv
        except ImportError:
            dposv = _no_cholesky_solver
        self.dposv = dposv
        n = robot.n
        self.robot, self.n = robot, n
        self.eta, self.k = float(gain), float(limit_gain)
        self.q_lo, self.q_hi = q_lo, q_hi
        self.q_lo_list, self.q_hi_list = q_lo.tolist(), q_hi.tolist()
        self.constraints = constraints
        self.tolerance = tolerance
        self.sqrt_alpha, self.sqrt_beta = float(np.sqrt(alpha)), float(np.sqrt(1.0 - alpha))
        self.X = X = np.zeros((7, n + 1))            # [[J_t, t - t_d], [J_r, vec4(r)]]
        self.Y = Y = np.zeros((7 + n, n + 1))        # [B X; lambda I, 0]
        Y[7:, :n] = damping * np.eye(n)
        self.P = P = np.zeros((n + 1, n + 1))        # Y'Y = [[H, f / eta], [f' / eta, .]]
        self.a = np.zeros(n)                         # -f
        # the parts of the buffers that each step writes, as views made once
        self._X_parts = X[:3, :n], X[3:, :n], X[:3, n], X[3:, n]
        self._Y_top, self._Y_transposed = Y[:7], Y.T
        self._H, self._P_f = P[:n, :n], P[:n, n]
        self.C_limits = np.asfortranarray(np.hstack([np.eye(n), -np.eye(n)]))  # -W' of the joint-limit rows
        self._r_d_key: list | None = None
        self._B = np.zeros((7, 7))                   # its rotation block is filled for each new r_d
        self._B[:3, :3] = self.sqrt_alpha * np.eye(3)
        self._B_rotation = self._B[3:, 3:]
        self.rows_bound = False                      # whether rows bound quadprog's last answer

    def weighted_map(self, r_d) -> np.ndarray:
        """``B = diag(sqrt(weights)) blockdiag(I_3, H-(r_d) C4)``, kept while ``r_d`` stays the same.

        ``H-(r_d) C4`` is :func:`~umirobot_edu.control.errors.rotation_error_map`, here in plain floats.
        """
        key = r_d.tolist() if type(r_d) is np.ndarray and r_d.shape == (4,) else None
        if key is None or key != self._r_d_key:
            s = self.sqrt_beta
            w, x, y, z = [s * v for v in _unit_quaternion(r_d)]
            self._B_rotation.flat = [w, x, y, z, x, -w, -z, y, y, z, -w, -x, z, -y, x, -w]  # row by row
            self._r_d_key = key
        return self._B

    def objective(self, q, t_d, r_d):
        """``(H, a, pose, J_t, q)`` at this state, with ``a = -f`` (quadprog's sign).

        ``H`` and ``a`` are views into this object's buffers, overwritten by the next call.
        """
        pose, J_t, J_r = self.robot.fkine_and_jacobians(q)
        t_d = _finite_vector(t_d, 3, "t_d", "desired translation in metres")
        B = self.weighted_map(r_d)
        X_Jt, X_Jr, X_t, X_r = self._X_parts
        X_Jt[...] = J_t[1:]
        X_Jr[...] = J_r
        np.subtract(pose.translation, t_d, out=X_t)
        X_r[...] = pose.rotation
        Y, n = self.Y, self.n
        np.matmul(B, self.X, out=self._Y_top)  # [[sqrt(alpha) [J_t, e_t]], [sqrt(1-alpha) [J_e, vec4(r* r_d)]]]
        Y[3, n] += branch_offset(Y[3, n], self.sqrt_beta)  # sqrt(1-alpha) e_r, the switching error
        np.matmul(self._Y_transposed, Y, out=self.P)       # [[H, f / eta], [f' / eta, .]]
        np.multiply(self._P_f, -self.eta, out=self.a)
        return self._H, self.a, pose, J_t, np.asarray(q, dtype=float)

    def rows(self, q: np.ndarray, W_x: np.ndarray | None, w_x: np.ndarray | None):
        """quadprog's rows ``(C, b)`` at this state: ``C = -W'``, ``b = -w`` (extra rows ``W_x u <= w_x`` last)."""
        b = self.k * np.concatenate((self.q_lo - q, q - self.q_hi))  # -w = k [q_min - q; q - q_max]
        if W_x is None:
            return self.C_limits, b
        C = np.asfortranarray(np.hstack((self.C_limits, -W_x.T)))  # W_x u <= w_x is -W_x u >= -w_x
        return C, np.concatenate((b, -w_x))

    def matrices(self, q, t_d, r_d) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(H, f, W, w)`` as :meth:`QPController.qp_matrices` returns them, from this module's code."""
        H, a, pose, J_t, qa = self.objective(q, t_d, r_d)
        C, b = self.rows(qa, *stacked_rows(self.constraints, qa, pose, J_t))
        return H.copy(), -a, -C.T, -b

    def unconstrained_if_feasible(self, H: np.ndarray, a: np.ndarray, q: np.ndarray,
                                  W_x: np.ndarray | None, w_x: np.ndarray | None) -> np.ndarray | None:
        """The solution of ``H u = a`` if it satisfies every row ``W u <= w`` exactly, else ``None``.

        Then it is the QP's solution: ``H`` is positive definite, so the QP has one minimiser.
        """
        u, info = self.dposv(H, a)[1:]
        if info != 0:  # H not numerically positive definite: let quadprog say so
            return None
        k = self.k  # the limit rows as bounds: k (q_min - q) <= u <= k (q_max - q); NaN fails
        for u_i, q_i, lo_i, hi_i in zip(u.tolist(), q.tolist(), self.q_lo_list, self.q_hi_list):
            if not k * (lo_i - q_i) <= u_i <= k * (hi_i - q_i):
                return None
        if W_x is not None and not (W_x @ u <= w_x).all():
            return None
        return u

    def checked(self, u: np.ndarray, b: np.ndarray, W_x: np.ndarray | None, w_x: np.ndarray | None) -> np.ndarray:
        """:func:`~umirobot_edu.control.constraints.checked_solution` of quadprog's ``u``.

        The usual ``u`` (no extra rows, within ``tolerance`` of every bound
        ``b[:n] <= u <= -b[n:2n]``; NaN fails) is checked and clipped onto the bounds in
        plain floats; any other goes to ``checked_solution``, which raises saying what is wrong.
        """
        n, tol = self.n, self.tolerance
        lo, hi = b[:n], -b[n:2 * n]
        if W_x is None and type(u) is np.ndarray and u.shape == (n,):
            values, lows, highs = u.tolist(), lo.tolist(), hi.tolist()
            if all(lo_i - tol <= x <= hi_i + tol for x, lo_i, hi_i in zip(values, lows, highs)):
                clipped = [lo_i if x < lo_i else hi_i if x > hi_i else x for x, lo_i, hi_i in zip(values, lows, highs)]
                return np.array(clipped) if clipped != values else u
        return checked_solution(u, lo, hi, W_x, w_x, self.tolerance, "quadprog")

    def __call__(self, q, t_d, r_d) -> np.ndarray:
        """Solve the QP at this state: the joint velocity ``u`` (n,), rad/s."""
        H, a, pose, J_t, qa = self.objective(q, t_d, r_d)
        W_x, w_x = stacked_rows(self.constraints, qa, pose, J_t)
        if not self.rows_bound:  # the last answer had no active row: this one likely has none either
            u = self.unconstrained_if_feasible(H, a, qa, W_x, w_x)
            if u is not None:
                return u
        C, b = self.rows(qa, W_x, w_x)
        try:
            # (u, cost, the unconstrained u, iterations, multipliers, the active rows)
            solution = quadprog.solve_qp(H, a, C, b, 0, False)
        except ValueError as exc:
            hint = " (damping must be > 0 for quadprog)" if "positive definite" in str(exc) else ""
            raise SolverError(f"quadprog could not solve the controller QP: {exc}{hint}; "
                              f"extra constraints: {[c.name for c in self.constraints]}") from exc
        u = self.checked(solution[0], b, W_x, w_x)
        self.rows_bound = len(solution[5]) > 0
        return u
