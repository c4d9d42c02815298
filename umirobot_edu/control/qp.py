r"""Task-space control of the UMIRobot: the paper's constrained quadratic program.

At every sampling instant the controller measures the joint angles ``q``,
computes the flange pose (translation ``t``, unit rotation ``r``) and the 4 x 5
Jacobians ``J_t``, ``J_r`` of ``vec4(t)`` and ``vec4(r)``, and picks the joint
velocity

.. math::

    u = \arg\min_{\dot q}\;
        \alpha \,\| J_t \dot q + \eta\, \mathrm{vec}_4(t - t_d) \|^2
      + (1-\alpha) \,\| J_e \dot q + \eta\, \mathrm{vec}_4(e) \|^2
      + \lambda^2 \|\dot q\|^2
    \quad \text{subject to} \quad W \dot q \le w,

written in plain text as::

    u = argmin  alpha ||J_t u + eta vec4(t - t_d)||^2
              + (1 - alpha) ||J_e u + eta vec4(e)||^2 + lambda^2 ||u||^2
        s.t.    W u <= w

- ``e`` is the **switching rotation error** (:func:`switching_rotation_error`):
  ``e = r* r_d - 1`` or ``e = r* r_d + 1``, whichever is smaller, because ``r_d``
  and ``-r_d`` are the same rotation (unit quaternions cover rotations twice).
- ``J_e = H-(r_d) C4 J_r`` is the Jacobian of that error, as in the original
  code: ``vec4(r* r_d) = H-(r_d) vec4(r*) = H-(r_d) C4 vec4(r)``, and the
  constant ``-/+ 1`` does not depend on ``q``.
- Minimising ``||J u + eta e||^2`` asks for ``e_dot = J u = -eta e``: each error
  decays like ``exp(-eta t)``. ``alpha`` trades translation for rotation (a
  5-joint arm cannot always do both), ``lambda`` damps the velocity near
  singularities.
- Expanding the squares gives the QP of the original code,
  ``min u' H u + 2 f' u`` with ``H = alpha J_t'J_t + (1-alpha) J_e'J_e + lambda^2 I``
  and ``f = eta (alpha J_t' vec4(t - t_d) + (1-alpha) J_e' vec4(e))``.

**Joint limits.** The controller's output is integrated by the caller,
``q_d(t+T) = q_d(t) + u T``. The paper writes the limits as velocity
constraints with a gain ``k``::

    W = [-I; I],   w = k [q - q_min; q_max - q]

Any ``0 < k <= 1/T`` keeps the *integrated* target inside ``[q_min, q_max]``
(``q + u T <= q + k T (q_max - q) <= q_max``). The default is ``k = 1/T``
(``limit_gain=None``), the largest safe gain: a joint may then stop exactly on
its limit, and the rows say just "the next target stays inside the limits".
A smaller ``k`` (the facts page's form is ``k = 1`` 1/s) slows each joint down
exponentially as it nears a limit. The limits are shrunk by 1e-10 rad so that
rounding in ``q + u T`` cannot cross them. The set
``k (q_min - q) <= u <= k (q_max - q)`` is never empty, so the QP is feasible
for *every* ``q``; a reading that starts outside the limits is pushed back
inside (with ``k = 1/T`` in one step). Extra rows ``W u <= w`` can be added
(:meth:`QPController.add_constraint`), e.g. :func:`table_plane_constraint`.

Two solvers give the same optimum (compare them by cost: the Hessian is poorly
conditioned, so equally optimal ``u`` can differ): ``solver="quadprog"``
(~30 us a step with the kinematics, for real time) and ``solver="cvxpy"``, the same problem written in
cvxpy so that it reads like the equations above (:mod:`umirobot_edu.control.qp_cvxpy`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Union

import numpy as np
import quadprog

from umirobot_edu.maths import quaternion as quat
from umirobot_edu.maths.kinematics import Pose, SerialManipulator

__all__ = [
    "QPController", "SolverError", "switching_rotation_error", "switching_error_jacobian",
    "rotation_angle_error", "LinearConstraint", "table_plane_constraint",
    "JointSpaceController", "SimulationResult", "simulate",
]

#: Limits are shrunk by this much (rad) so that rounding in ``q + u T`` never crosses them.
LIMIT_MARGIN = 1e-10
#: A solution may violate a constraint by at most this (relative to the size of ``w``) before it is refused.
FEASIBILITY_TOLERANCE = 1e-6
_ZERO = np.zeros(1)


class SolverError(RuntimeError):
    """The QP solver failed or returned an unusable solution (the message names the solver)."""


# -- the switching rotation error ---------------------------------------------------
def _unit_quaternion(h, name: str = "r_d") -> np.ndarray:
    try:
        arr = np.asarray(h, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a unit quaternion [w, x, y, z], got {h!r}") from exc
    if arr.shape != (4,):
        raise ValueError(f"{name} must be a quaternion of shape (4,) as [w, x, y, z], got shape {arr.shape}")
    n = math.sqrt(float(arr @ arr)) if np.isfinite(arr).all() else math.nan
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError(
            f"{name} must be a finite, non-zero quaternion [w, x, y, z] (it is normalised), got {arr.tolist()}"
        )
    return arr / n


def _hminus_c4(r_d: np.ndarray) -> np.ndarray:
    """``H-(r_d) C4``: maps ``vec4(r)`` to ``vec4(r* r_d)``."""
    return quat.hamilton_minus(r_d) @ quat.C4


def switching_rotation_error(r, r_d) -> np.ndarray:
    """The switching rotation error ``vec4(e)`` between ``r`` and ``r_d``::

        e = r* r_d - 1   if ||r* r_d - 1|| <= ||r* r_d + 1||,   else   e = r* r_d + 1

    Since ``||r* r_d -/+ 1||^2 = 2 -/+ 2 Re(r* r_d)``, the first is chosen when
    ``Re(r* r_d) >= 0``: the error always measures the short way round, so
    ``r_d`` and ``-r_d`` (the same rotation) give errors of equal norm.
    Both arguments are normalised; a zero or non-finite one raises ``ValueError``.
    """
    r = _unit_quaternion(r, "r")
    r_d = _unit_quaternion(r_d, "r_d")
    e = _hminus_c4(r_d) @ r
    e[0] += -1.0 if e[0] >= 0.0 else 1.0
    return e


def switching_error_jacobian(r_d, J_r) -> np.ndarray:
    """``J_e = H-(r_d) C4 J_r``, the 4 x n Jacobian of :func:`switching_rotation_error`."""
    return _hminus_c4(_unit_quaternion(r_d)) @ np.asarray(J_r, dtype=float)


def rotation_angle_error(r, r_d) -> float:
    """The angle (rad, in ``[0, pi]``) of the rotation between ``r`` and ``r_d``: ``2 acos |<r, r_d>|``."""
    c = abs(float(_unit_quaternion(r, "r") @ _unit_quaternion(r_d, "r_d")))
    return 2.0 * math.acos(min(1.0, c))


# -- extra linear constraints -------------------------------------------------------
#: A constraint evaluated every step: ``rows(q, pose, J_t) -> (W, w)`` meaning ``W u <= w``.
ConstraintRows = Callable[[np.ndarray, Pose, np.ndarray], "tuple[np.ndarray, np.ndarray]"]


@dataclass(frozen=True)
class LinearConstraint:
    """Rows ``W u <= w`` added to the controller's QP, evaluated at every step.

    ``rows(q, pose, J_t)`` returns ``W`` (m, n) and ``w`` (m,); ``m`` must not change
    between steps. ``LinearConstraint.fixed(W, w)`` makes one with constant rows.
    """

    rows: ConstraintRows
    n_rows: int
    name: str = "constraint"

    @classmethod
    def fixed(cls, W, w, name: str = "fixed rows") -> "LinearConstraint":
        W = np.atleast_2d(np.asarray(W, dtype=float)).copy()
        w = np.atleast_1d(np.asarray(w, dtype=float)).copy()
        if W.ndim != 2 or w.shape != (W.shape[0],):
            raise ValueError(f"W u <= w needs W of shape (m, n) and w of shape (m,), got {W.shape} and {w.shape}")
        if not (np.isfinite(W).all() and np.isfinite(w).all()):
            raise ValueError("W and w must be finite")
        return cls(lambda q, pose, J_t: (W, w), W.shape[0], name)


def table_plane_constraint(height: float, sampling_time: float = 0.008, gain: float | None = None) -> LinearConstraint:
    """Keep the flange above the horizontal plane ``z = height`` (metres, base frame).

    Linearising ``z(q + u T) ~ z + J_tz u T`` (``J_tz`` is the z row of ``J_t``, i.e.
    ``J_t[3]``) and asking it to stay above the plane gives one row::

        z + J_tz u T >= height    <=>    -J_tz u <= (z - height) / T

    ``gain`` replaces ``1/T`` by a smaller rate (a "velocity damper" that approaches
    the plane more gently). A flange already below the plane is pushed up; if the
    joint limits forbid that, the QP is infeasible and ``step`` raises ``SolverError``.
    """
    height = float(height)
    k = 1.0 / float(sampling_time) if gain is None else float(gain)
    if not (math.isfinite(height) and math.isfinite(k) and k > 0):
        raise ValueError(f"need a finite height and a positive gain / sampling time, got {height}, {k}")

    def rows(q, pose, J_t):
        return -J_t[3:4], np.array([k * (pose.translation[2] - height)])

    return LinearConstraint(rows, 1, f"flange above z = {height:g} m")


# -- the controller -----------------------------------------------------------------
def _vector(x, n: int, name: str, unit: str) -> np.ndarray:
    if type(x) is np.ndarray and x.shape == (n,) and x.dtype == np.float64:
        if all(map(math.isfinite, x.tolist())):  # the hot path: ~4x cheaper than np.isfinite
            return x
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be {n} numbers ({unit}), got {x!r}") from exc
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},) ({unit}), got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


class QPController:
    """The paper's task-space controller (see the module docstring for the equations).

    Parameters
    ----------
    robot : SerialManipulator
        Kinematic model, e.g. ``UMIRobot()``; its ``q_min``, ``q_max`` are the limits.
    alpha : float
        Weight of translation vs rotation, ``0 <= alpha <= 1`` (students: 0.999).
    damping : float
        ``lambda`` in ``lambda^2 ||u||^2`` (0.01).
    gain : float
        ``eta``, the rate (1/s) at which the errors decay (4.0).
    solver : {"quadprog", "cvxpy"}
        quadprog for real time; cvxpy for the readable formulation.
    sampling_time : float
        ``T`` (s) of ``q_d(t+T) = q_d(t) + u T``; the joint-limit rows use it (0.008).
    limit_gain : float, optional
        ``k`` in ``w = k [q - q_min; q_max - q]``, at most ``1/T`` (the default).
    cvxpy_solver, solver_options :
        With ``solver="cvxpy"``: the cvxpy solver name ("CLARABEL" or "OSQP") and
        keyword options passed to ``problem.solve`` (e.g. tolerances).

    Examples
    --------
    >>> ctrl = QPController(UMIRobot())
    >>> u = ctrl.step(q, t_d, r_d)      # joint velocity, rad/s
    >>> q_d = q + u * ctrl.sampling_time
    """

    def __init__(
        self,
        robot: SerialManipulator,
        alpha: float = 0.999,
        damping: float = 0.01,
        gain: float = 4.0,
        solver: str = "quadprog",
        sampling_time: float = 0.008,
        cvxpy_solver: str = "CLARABEL",
        solver_options: dict | None = None,
        limit_gain: float | None = None,
    ):
        if not hasattr(robot, "fkine_and_jacobians"):
            raise ValueError(f"robot must be a kinematic model such as UMIRobot(), got {robot!r}")
        checks = [
            ("alpha", alpha, 0.0 <= alpha <= 1.0, "in [0, 1]"),
            ("damping", damping, damping >= 0.0, ">= 0"),
            ("gain", gain, gain > 0.0, "> 0"),
            ("sampling_time", sampling_time, sampling_time > 0.0, "> 0 seconds"),
        ]
        for name, value, ok, expected in checks:
            if not (math.isfinite(value) and ok):
                raise ValueError(f"{name} must be finite and {expected}, got {value}")
        k = 1.0 / sampling_time if limit_gain is None else limit_gain
        if not (math.isfinite(k) and 0.0 < k <= (1.0 + 1e-12) / sampling_time):
            raise ValueError(f"limit_gain must be in (0, 1/sampling_time] = (0, {1 / sampling_time:g}] 1/s "
                             f"so that q + u T stays inside the limits, got {k}")
        if solver not in ("quadprog", "cvxpy"):
            raise ValueError(f"solver must be 'quadprog' or 'cvxpy', got {solver!r}")
        self.robot = robot
        self.n = robot.n
        self._alpha, self._damping, self._gain = float(alpha), float(damping), float(gain)
        self._T = float(sampling_time)
        self._k = float(k)
        self._solver = solver
        self._constraints: list[LinearConstraint] = []
        self._sqrt_a, self._sqrt_b = math.sqrt(alpha), math.sqrt(1.0 - alpha)
        self._damping_I = damping**2 * np.eye(self.n)
        self._q_lo = np.asarray(robot.q_min, dtype=float) + LIMIT_MARGIN
        self._q_hi = np.asarray(robot.q_max, dtype=float) - LIMIT_MARGIN
        # quadprog: C' u >= c; Fortran order saves it a copy
        self._C_limits = np.asfortranarray(np.hstack([np.eye(self.n), -np.eye(self.n)]))
        # solver-tolerance slack on the joint-limit bounds (rad/s), scaled by their largest size
        self._tol = FEASIBILITY_TOLERANCE * max(1.0, float(np.max(self._q_hi - self._q_lo)) * self._k)
        self._rd_key: tuple | None = None
        self._rd_maps = (np.eye(4), np.eye(4))
        # quadprog data: a = (b scaled by these) @ A; c = c_limits - S_limits q
        g = self._gain
        self._minus_b_weights = -np.array([self._sqrt_a * g] * 3 + [self._sqrt_b * g] * 4)
        self._S_limits = np.vstack([np.eye(self.n), -np.eye(self.n)]) * self._k
        self._c_limits = np.concatenate([self._q_lo, -self._q_hi]) * self._k
        self._cvx = None
        if solver == "cvxpy":
            from .qp_cvxpy import CvxpyQP  # imports cvxpy (~1 s), only when asked for

            self._cvx = CvxpyQP(self.n, alpha, damping, gain, cvxpy_solver, solver_options)

    alpha = property(lambda self: self._alpha, doc="Translation weight ``alpha``.")
    damping = property(lambda self: self._damping, doc="Damping ``lambda``.")
    gain = property(lambda self: self._gain, doc="Error decay rate ``eta`` (1/s).")
    sampling_time = property(lambda self: self._T, doc="Sampling time ``T`` (s).")
    limit_gain = property(lambda self: self._k, doc="Gain ``k`` (1/s) of the joint-limit rows.")
    solver = property(lambda self: self._solver if self._cvx is None else f"cvxpy ({self._cvx.solver_name})")

    # -- constraints ----------------------------------------------------------------
    def add_constraint(self, W: Union[np.ndarray, LinearConstraint], w=None) -> LinearConstraint:
        """Add rows ``W u <= w`` (constant arrays) or a :class:`LinearConstraint`; returns it."""
        if isinstance(W, LinearConstraint) and w is not None:
            raise ValueError("give either a LinearConstraint or the arrays W, w, not both")
        c = W if isinstance(W, LinearConstraint) else LinearConstraint.fixed(W, w)
        W0, w0 = c.rows(np.zeros(self.n), *self.robot.fkine_and_jacobians(np.zeros(self.n))[:2])
        if np.shape(W0) != (c.n_rows, self.n) or np.shape(w0) != (c.n_rows,):
            raise ValueError(f"constraint rows must be W ({c.n_rows}, {self.n}) and w ({c.n_rows},), "
                             f"got {np.shape(W0)} and {np.shape(w0)}")
        self._constraints.append(c)
        return c

    def keep_above_table(self, height: float, gain: float | None = None) -> LinearConstraint:
        """Keep the flange above ``z = height`` (see :func:`table_plane_constraint`)."""
        return self.add_constraint(table_plane_constraint(height, self._T, gain))

    def remove_constraint(self, constraint: LinearConstraint) -> None:
        """Remove a constraint returned by :meth:`add_constraint` or :meth:`keep_above_table`."""
        if constraint not in self._constraints:
            raise ValueError(f"{constraint.name!r} is not one of this controller's constraints")
        self._constraints.remove(constraint)

    def clear_constraints(self) -> None:
        """Remove every extra constraint (the joint limits always stay)."""
        self._constraints.clear()

    @property
    def constraints(self) -> tuple[LinearConstraint, ...]:
        return tuple(self._constraints)

    # -- the QP -----------------------------------------------------------------------
    def _terms(self, q, t_d, r_d):
        """``(J_t, vec4(t - t_d), J_e, vec4(e), pose, q)`` at one state."""
        pose, J_t, J_r = self.robot.fkine_and_jacobians(q)
        t_d = _vector(t_d, 3, "t_d", "desired translation in metres")
        M = self._rotation_maps(r_d)[0]
        e_t = np.concatenate((_ZERO, pose.translation - t_d))
        e = M @ pose.rotation  # vec4(r* r_d)
        e[0] += -1.0 if e[0] >= 0.0 else 1.0  # the switching error
        return J_t, e_t, M @ J_r, e, pose, np.asarray(q, dtype=float)

    def _limits(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joint-limit rows as bounds ``lo <= u <= hi`` (``W = [-I; I]``, ``w = [-lo; hi]``)."""
        return (self._q_lo - q) * self._k, (self._q_hi - q) * self._k

    def _extra_rows(self, q, pose, J_t):
        if not self._constraints:
            return None, None
        rows = [c.rows(q, pose, J_t) for c in self._constraints]
        return np.vstack([r[0] for r in rows]), np.concatenate([r[1] for r in rows])

    def qp_matrices(self, q, t_d, r_d) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(H, f, W, w)`` of ``min u'Hu + 2 f'u  s.t.  W u <= w`` at this state (facts page)."""
        J_t, e_t, J_e, e_r, pose, qa = self._terms(q, t_d, r_d)
        a, b, eta = self._alpha, 1.0 - self._alpha, self._gain
        H = a * J_t.T @ J_t + b * J_e.T @ J_e + self._damping_I
        f = eta * (a * J_t.T @ e_t + b * J_e.T @ e_r)
        lo, hi = self._limits(qa)
        W = np.vstack([-np.eye(self.n), np.eye(self.n)])
        w = np.concatenate([-lo, hi])
        W_x, w_x = self._extra_rows(qa, pose, J_t)
        if W_x is not None:
            W, w = np.vstack([W, W_x]), np.concatenate([w, w_x])
        return H, f, W, w

    def cost(self, q, t_d, r_d, u) -> float:
        """The paper's cost at ``u``:
        ``alpha ||J_t u + eta vec4(t - t_d)||^2 + (1-alpha) ||J_e u + eta vec4(e)||^2 + lambda^2 ||u||^2``.
        """
        J_t, e_t, J_e, e_r, _, _ = self._terms(q, t_d, r_d)
        u = _vector(u, self.n, "u", "joint velocities in rad/s")
        rt, rr = J_t @ u + self._gain * e_t, J_e @ u + self._gain * e_r
        return float(self._alpha * rt @ rt + (1.0 - self._alpha) * rr @ rr + self._damping**2 * u @ u)

    def step(self, q, t_d, r_d) -> np.ndarray:
        """The joint velocity ``u`` (n,), rad/s, that solves the controller's QP at ``q``.

        ``q`` (n,) joint angles (rad), ``t_d`` (3,) desired translation (m), ``r_d``
        (4,) desired rotation ``[w, x, y, z]`` (normalised here). ``q + u T`` is
        inside ``[q_min, q_max]`` for every ``q``. Raises ``ValueError`` for bad
        input, :class:`SolverError` (naming the solver) if the QP cannot be solved.
        """
        if self._cvx is None:
            return self._step_quadprog(q, t_d, r_d)
        J_t, e_t, J_e, e_r, pose, qa = self._terms(q, t_d, r_d)
        lo, hi = self._limits(qa)
        W_x, w_x = self._extra_rows(qa, pose, J_t)
        u = self._cvx.solve(J_t, e_t, J_e, e_r, lo, hi, W_x, w_x)
        return self._checked(u, lo, hi, W_x, w_x)

    def _step_quadprog(self, q, t_d, r_d) -> np.ndarray:
        """The same QP for quadprog, fused for speed (every numpy call costs ~0.5 us).

        The cost is the stacked least squares ``||A u + b||^2 + lambda^2 ||u||^2`` with
        ``A = [sqrt(alpha) J_t; sqrt(1-alpha) J_e]`` and
        ``b = eta [sqrt(alpha) vec4(t - t_d); sqrt(1-alpha) vec4(e)]`` (the zero first
        row of ``J_t`` dropped), so ``H = A'A + lambda^2 I`` and ``f = A'b``.
        quadprog minimises ``1/2 u'Hu - a'u`` s.t. ``C'u >= c``: ``a = -f``,
        ``C = [I, -I]``, ``c = [lo; -hi]``.
        """
        pose, J_t, J_r = self.robot.fkine_and_jacobians(q)
        t_d = _vector(t_d, 3, "t_d", "desired translation in metres")
        M, M_b = self._rotation_maps(r_d)
        e = M @ pose.rotation  # vec4(r* r_d)
        e[0] += -1.0 if e[0] >= 0.0 else 1.0  # the switching error
        A = np.concatenate((self._sqrt_a * J_t[1:], M_b @ J_r))
        minus_b = np.concatenate((pose.translation - t_d, e)) * self._minus_b_weights
        H = A.T @ A + self._damping_I
        a = minus_b @ A
        qa = np.asarray(q, dtype=float)
        c = self._c_limits - self._S_limits @ qa  # [lo; -hi] = k [q_min - q; q - q_max]
        C = self._C_limits
        W_x, w_x = self._extra_rows(qa, pose, J_t)
        if W_x is not None:  # W u <= w becomes -W u >= -w
            C, c = np.asfortranarray(np.hstack((C, -W_x.T))), np.concatenate((c, -w_x))
        try:
            u = quadprog.solve_qp(H, a, C, c, 0)[0]
        except ValueError as exc:
            hint = " (damping must be > 0 for quadprog)" if "positive definite" in str(exc) else ""
            raise SolverError(f"quadprog could not solve the controller QP: {exc}{hint}; "
                              f"extra constraints: {[k.name for k in self._constraints]}") from exc
        n = self.n
        return self._checked(u, c[:n], -c[n:2 * n], W_x, w_x)

    def _rotation_maps(self, r_d) -> tuple[np.ndarray, np.ndarray]:
        """``H-(r_d) C4`` and ``sqrt(1-alpha) H-(r_d) C4``, cached while ``r_d`` stays the same."""
        key = tuple(r_d.tolist()) if type(r_d) is np.ndarray and r_d.shape == (4,) else None
        if key is None or key != self._rd_key:
            M = _hminus_c4(_unit_quaternion(r_d))
            self._rd_maps = (M, self._sqrt_b * M)
            self._rd_key = key
        return self._rd_maps

    def _checked(self, u, lo, hi, W_x, w_x) -> np.ndarray:
        """Refuse garbage; then clip solver-tolerance overshoot so ``q + u T`` stays inside the limits."""
        if u is None or np.shape(u) != (self.n,):
            raise SolverError(f"{self.solver} returned no usable solution: u = {u!r}")
        clipped = np.minimum(np.maximum(u, lo), hi)
        over = np.abs(clipped - u).max()  # NaN if u holds NaN
        if W_x is not None:
            over = max(over, float(np.max((W_x @ u - w_x) / np.maximum(1.0, np.abs(w_x)))))
        if not over <= self._tol:
            what = "no usable solution" if not np.isfinite(u).all() else f"a solution violating a constraint by {over:.3g}"
            raise SolverError(f"{self.solver} returned {what}: u = {u.tolist()}")
        return clipped


# -- configuration-space control ----------------------------------------------------
class JointSpaceController:
    """Move joint targets toward ``q_d`` at a bounded rate, like the firmware's servo slew.

    Each call of :meth:`step` returns ``clip(q + clip(clip(q_d) - q, -max_step, max_step))``:
    every joint moves at most ``max_step`` rad toward ``q_d`` (itself clipped to the
    limits), and the result is always inside ``[q_min, q_max]`` (the limits win over the
    rate: a reading outside the limits is brought back at once).
    """

    def __init__(self, robot: SerialManipulator | None = None, max_step: float = math.radians(1.0)):
        if robot is None:
            from umirobot_edu.maths.kinematics import UMIRobot

            robot = UMIRobot()
        if not (math.isfinite(max_step) and max_step > 0):
            raise ValueError(f"max_step must be a positive angle in radians, got {max_step}")
        self.robot = robot
        self.max_step = float(max_step)
        self.q_min = np.asarray(robot.q_min, dtype=float)
        self.q_max = np.asarray(robot.q_max, dtype=float)

    def step(self, q, q_d) -> np.ndarray:
        """The next joint targets (n,), rad."""
        n = self.q_min.size
        q = _vector(q, n, "q", "joint angles in radians")
        q_d = np.clip(_vector(q_d, n, "q_d", "desired joint angles in radians"), self.q_min, self.q_max)
        return np.clip(q + np.clip(q_d - q, -self.max_step, self.max_step), self.q_min, self.q_max)

    def trajectory(self, q0, q_d, steps: int) -> np.ndarray:
        """``steps + 1`` targets (steps+1, n) starting at ``q0`` (clipped to the limits)."""
        out = [np.clip(_vector(q0, self.q_min.size, "q0", "radians"), self.q_min, self.q_max)]
        for _ in range(int(steps)):
            out.append(self.step(out[-1], q_d))
        return np.array(out)


# -- closed-loop simulation ---------------------------------------------------------
@dataclass
class SimulationResult:
    """Samples ``k = 0..N`` of a closed-loop run: ``time`` (N+1,) s, ``q`` (N+1, n) rad,
    ``translation_error`` (N+1,) m (``||t - t_d||``), ``rotation_error`` (N+1,) rad (the
    angle between ``r`` and ``r_d``), ``u`` (N+1, n) rad/s (``u[k]`` computed at ``q[k]``;
    the last one is not applied)."""

    time: np.ndarray
    q: np.ndarray
    translation_error: np.ndarray
    rotation_error: np.ndarray
    u: np.ndarray


def simulate(controller: QPController, q0, t_d, r_d, duration: float, T: float | None = None) -> SimulationResult:
    """Run ``q_d(t+T) = q_d(t) + u(t) T`` for ``duration`` seconds from ``q0``.

    The arm is taken to follow its targets exactly (``q = q_d``). ``t_d`` and ``r_d``
    may be constants or functions of time ``t`` (s) for moving targets. ``T``
    defaults to the controller's ``sampling_time`` and must equal it (the
    joint-limit rows are built for that step).
    """
    T = controller.sampling_time if T is None else float(T)
    if T != controller.sampling_time:
        raise ValueError(f"T = {T} s differs from the controller's sampling_time = {controller.sampling_time} s; "
                         f"build it with QPController(..., sampling_time={T})")
    if not (math.isfinite(duration) and duration >= 0):
        raise ValueError(f"duration must be a non-negative number of seconds, got {duration}")
    steps = int(round(duration / T))
    target_t = t_d if callable(t_d) else (lambda _t, v=_vector(t_d, 3, "t_d", "metres"): v)
    target_r = r_d if callable(r_d) else (lambda _t, v=_unit_quaternion(r_d): v)
    n = controller.n
    q = np.empty((steps + 1, n))
    u = np.empty((steps + 1, n))
    e_t, e_r = np.empty(steps + 1), np.empty(steps + 1)
    q[0] = _vector(q0, n, "q0", "joint angles in radians")
    for k in range(steps + 1):
        tk = k * T
        td, rd = target_t(tk), target_r(tk)
        u[k] = controller.step(q[k], td, rd)
        pose = controller.robot.fkine(q[k])
        e_t[k] = np.linalg.norm(pose.translation - td)
        e_r[k] = rotation_angle_error(pose.rotation, rd)
        if k < steps:
            q[k + 1] = q[k] + u[k] * T
    return SimulationResult(np.arange(steps + 1) * T, q, e_t, e_r, u)
