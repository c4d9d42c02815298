r"""The controller QP's constraints ``W u <= w``, and the check of every solution.

Shared by the quadprog step (:mod:`.qp`, :mod:`.qp_fast`) and the cvxpy one
(:mod:`.qp_cvxpy`), so neither imports the other.

- Joint limits (built by the controller, ``docs/robot-facts.md#joint-limit-rows``)::

      W = [-I; I],   w = k [q - q_min; q_max - q]

  the paper's rows with ``k = 1`` by default; any ``0 < k <= 1/T`` keeps the
  integrated target ``q + u T`` inside the limits (with ``k T`` near 1 they are
  shrunk by :data:`LIMIT_MARGIN`).
- Extra rows, evaluated at every step: :class:`LinearConstraint`, e.g.
  :func:`table_plane_constraint`.
- :func:`checked_solution` refuses a solver's garbage before it reaches an arm.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = ["SolverError", "LIMIT_MARGIN", "FEASIBILITY_TOLERANCE", "ConstraintRows", "LinearConstraint",
           "table_plane_constraint", "stacked_rows", "checked_solution"]

#: With ``k T`` near 1 the limits are shrunk by this much (rad) so that rounding in ``q + u T`` never crosses them.
LIMIT_MARGIN = 1e-10
#: A solution may violate a constraint by at most this (relative to the size of ``w``) before it is refused.
FEASIBILITY_TOLERANCE = 1e-6


class SolverError(RuntimeError):
    """The QP solver failed or returned an unusable solution (the message names the solver)."""


#: A constraint evaluated every step: ``rows(q, pose, J_t) -> (W, w)`` meaning ``W u <= w``.
ConstraintRows = Callable[[np.ndarray, object, np.ndarray], "tuple[np.ndarray, np.ndarray]"]


@dataclass(frozen=True)
class LinearConstraint:
    """Rows ``W u <= w`` added to the controller's QP, evaluated at every step.

    Parameters
    ----------
    rows : callable
        ``rows(q, pose, J_t) -> (W, w)``: ``W`` (m, n) and ``w`` (m,) at joint angles
        ``q`` (rad), flange ``pose`` and translation Jacobian ``J_t`` (4 x n).
    n_rows : int
        ``m``; it must not change between steps.
    name : str
        Named in error messages.

    Examples
    --------
    >>> c = LinearConstraint.fixed([[1.0, 0, 0, 0, 0]], [0.5])   # u_0 <= 0.5 rad/s
    >>> c.n_rows
    1
    """

    rows: ConstraintRows
    n_rows: int
    name: str = "constraint"

    @classmethod
    def fixed(cls, W, w, name: str = "fixed rows") -> "LinearConstraint":
        """Constant rows ``W u <= w`` (``W`` (m, n) or (n,), ``w`` (m,) or a number)."""
        W = np.atleast_2d(np.asarray(W, dtype=float)).copy()
        w = np.atleast_1d(np.asarray(w, dtype=float)).copy()
        if W.ndim != 2 or w.shape != (W.shape[0],):
            raise ValueError(f"W u <= w needs W of shape (m, n) and w of shape (m,), got {W.shape} and {w.shape}")
        if not (np.isfinite(W).all() and np.isfinite(w).all()):
            raise ValueError("W and w must be finite")
        return cls(lambda q, pose, J_t: (W, w), W.shape[0], name)


def table_plane_constraint(height: float, sampling_time: float = 0.008, gain: float | None = None) -> LinearConstraint:
    """Keep the flange above the horizontal plane ``z = height`` (metres, base frame).

    This row is not in the paper (the course adds it, lecture 12). Linearising
    ``z(q + u T) ~ z + J_tz u T`` (``J_tz`` is the z row of ``J_t``, i.e. ``J_t[3]``)
    and asking it to stay above the plane gives one row::

        z + J_tz u T >= height    <=>    -J_tz u <= k_p (z - height),   k_p = 1/T

    Its gain ``k_p`` is its own, independent of the joint-limit rows' ``limit_gain``:
    ``1/T`` by default, the discrete-time bound (the flange may reach the plane in one
    step and stops on it, which is what a table guard needs: joint limits slowed with
    the paper's gain 1 are harmless, a flange slowed far above the table is not).

    Parameters
    ----------
    height : float
        The plane's height (m).
    sampling_time : float
        ``T`` (s), the controller's sampling time.
    gain : float, optional
        ``k_p`` (1/s); ``None`` is ``1/T``. A smaller rate is a "velocity damper": the
        flange approaches the plane exponentially, at rate ``k_p``.

    Notes
    -----
    A flange already below the plane is pushed up; if the joint limits forbid that,
    the QP is infeasible and the controller's ``step`` raises :class:`SolverError`.

    Examples
    --------
    >>> table_plane_constraint(0.05).name
    'flange above z = 0.05 m'
    """
    height = float(height)
    k = 1.0 / float(sampling_time) if gain is None else float(gain)
    if not (math.isfinite(height) and math.isfinite(k) and k > 0):
        raise ValueError(f"need a finite height and a positive gain / sampling time, got {height}, {k}")

    def rows(q, pose, J_t):
        return -J_t[3:4], np.array([k * (pose.translation[2] - height)])

    return LinearConstraint(rows, 1, f"flange above z = {height:g} m")


def stacked_rows(constraints, q: np.ndarray, pose, J_t: np.ndarray):
    """Every constraint's rows at this state, stacked: ``(W_x, w_x)``, or ``(None, None)`` without any.

    Examples
    --------
    >>> W_x, w_x = stacked_rows([LinearConstraint.fixed([1.0, 0.0], 0.5)] * 2, None, None, None)
    >>> W_x.shape, w_x.tolist()
    ((2, 2), [0.5, 0.5])
    """
    if not constraints:
        return None, None
    rows = [c.rows(q, pose, J_t) for c in constraints]
    return np.vstack([W for W, _ in rows]), np.concatenate([np.atleast_1d(w) for _, w in rows])


def checked_solution(u, lo: np.ndarray, hi: np.ndarray, W_x: np.ndarray | None, w_x: np.ndarray | None,
                     tolerance: float, solver: str) -> np.ndarray:
    """Refuse a solver's garbage; then clip its tolerance overshoot onto ``lo <= u <= hi``.

    Parameters
    ----------
    u : array_like or None
        The solver's answer.
    lo, hi : numpy.ndarray, shape (n,)
        The joint-limit rows as bounds (``W = [-I; I]``, ``w = [-lo; hi]``).
    W_x, w_x : numpy.ndarray or None
        Extra rows ``W_x u <= w_x``.
    tolerance : float
        Largest accepted violation (rad/s for the bounds; relative to ``max(1, |w_x|)``
        for the extra rows).
    solver : str
        Named in the error message.

    Returns
    -------
    numpy.ndarray
        ``clip(u, lo, hi)``: ``q + u T`` is then inside the limits exactly.

    Raises
    ------
    SolverError
        If ``u`` is missing, of the wrong shape, not finite, or violates a row by more
        than ``tolerance``.
    """
    n = lo.shape[0]
    if u is None or np.shape(u) != (n,):
        raise SolverError(f"{solver} returned no usable solution: u = {u!r}")
    u = np.asarray(u, dtype=float)
    inside = bool(np.all((lo - tolerance <= u) & (u <= hi + tolerance)))  # NaN compares False: not inside
    if inside and W_x is not None:
        inside = bool(np.all(W_x @ u - w_x <= tolerance * np.maximum(1.0, np.abs(w_x))))
    if not inside:
        if not np.isfinite(u).all():
            raise SolverError(f"{solver} returned no usable solution: u = {u.tolist()}")
        over = float(np.max(np.maximum(lo - u, u - hi)))
        if W_x is not None:
            over = max(over, float(np.max((W_x @ u - w_x) / np.maximum(1.0, np.abs(w_x)))))
        raise SolverError(f"{solver} returned a solution violating a constraint by {over:.3g}: u = {u.tolist()}")
    return np.minimum(np.maximum(u, lo), hi)
