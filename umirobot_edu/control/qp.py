r"""Task-space control of the UMIRobot: the paper's QP with the original code's error Jacobian.

At every sampling instant the controller measures the joint angles ``q``,
computes the flange pose (translation ``t``, unit rotation ``r``) and the 4 x 5
Jacobians ``J_t``, ``J_r`` of ``vec4(t)`` and ``vec4(r)``, and picks the joint
velocity (``docs/robot-facts.md#task-space-controller``)

.. math::

    u = \arg\min_{u}\;
        \alpha \,\| J_t u + \eta\, \mathrm{vec}_4(t - t_d) \|^2
      + (1-\alpha) \,\| J_e u + \eta\, \mathrm{vec}_4(e) \|^2
      + \lambda^2 \|u\|^2
    \quad \text{subject to} \quad W u \le w,

written in plain text as::

    u = argmin  alpha ||J_t u + eta e_t||^2 + (1 - alpha) ||J_e u + eta e_r||^2 + lambda^2 ||u||^2
        s.t.    W u <= w

- ``e_t = vec4(t - t_d)`` and ``e_r = vec4(e)``, the **switching rotation error**
  ``e = r* r_d -/+ 1`` (the smaller), with its Jacobian ``J_e = H-(r_d) C4 J_r``:
  :mod:`umirobot_edu.control.errors`.
- Minimising ``||J u + eta e||^2`` asks for ``e_dot = J u = -eta e``: each error
  decays like ``exp(-eta t)``. ``alpha`` trades translation for rotation (a
  5-joint arm cannot always do both), ``lambda`` damps the velocity near
  singularities.
- Expanding the squares (``docs/robot-facts.md#as-a-qp``) gives
  ``cost(u) = u'Hu + 2 f'u + const``, i.e. the QP ``min 1/2 u'Hu + f'u`` of the
  original code, with ``H = alpha J_t'J_t + (1-alpha) J_e'J_e + lambda^2 I`` and
  ``f = eta (alpha J_t' e_t + (1-alpha) J_e' e_r)``.
  :meth:`QPController.qp_matrices` is the one readable source of ``H, f, W, w``.

**Joint limits.** The controller's output is integrated by the caller,
``q_d(t+T) = q_d(t) + u T`` (:func:`umirobot_edu.control.loop.integrate`). The
limits are velocity constraints with a gain ``k`` (``limit_gain``, 1/s)::

    W = [-I; I],   w = k [q - q_min; q_max - q]

The default is the paper's ``k = 1`` (``docs/robot-facts.md#joint-limit-rows``):
``w = [q - q_min; q_max - q]`` exactly, as printed and as the original code
builds it. A joint then slows down exponentially (rate ``k``) as it nears a limit.
Any ``0 < k <= 1/T`` keeps the *integrated* target of a reading inside
``[q_min, q_max]`` inside them (``q + u T <= q + k T (q_max - q) <= q_max``);
``k = 1/T`` (125 1/s at T = 8 ms) is the discrete-time bound, the largest step
that stays inside in one sample: a joint may then run at full speed onto its
limit and stop exactly there (lecture 12 compares both). Only with ``k T`` close
to 1 is there no slack for rounding in ``q + u T``; then the limits are shrunk by
``LIMIT_MARGIN`` = 1e-10 rad. The set ``k (q_min - q) <= u <= k (q_max - q)`` is
never empty, so the QP is feasible for *every* ``q``; a reading outside the
limits is driven back at rate ``k`` (with ``k = 1/T`` in one step; with a smaller
``k`` the caller's clip in ``integrate`` keeps the target inside meanwhile).
Extra rows ``W u <= w`` can be added (:meth:`QPController.add_constraint`), e.g.
the table plane (not in the paper), whose row has its own gain
(:func:`~umirobot_edu.control.constraints.table_plane_constraint`).

Two solvers give the same optimum (compare them by cost: the Hessian is poorly
conditioned, so equally optimal ``u`` can differ): ``solver="quadprog"`` (tens of
microseconds a step with the kinematics, for real time; :mod:`.qp_fast` assembles
the same matrices in preallocated buffers, and skips quadprog when no row binds: the
library's only speed code besides the generated kinematics)
and ``solver="cvxpy"``, the same problem written in cvxpy so that it reads like the
equations above (:mod:`.qp_cvxpy`).
"""
from __future__ import annotations

import math
from typing import NamedTuple, Union

import numpy as np

from umirobot_edu.maths import Pose, SerialManipulator

from .constraints import (FEASIBILITY_TOLERANCE, LIMIT_MARGIN, LinearConstraint, checked_solution,
                          stacked_rows, table_plane_constraint)
from .errors import rotation_error_map, switch_branch, translation_error
from .qp_fast import QuadprogStep
from .validate import as_vector

__all__ = ["QPController", "TaskTerms"]


class TaskTerms(NamedTuple):
    """The controller's terms at one state (see :meth:`QPController.task_terms`)."""

    J_t: np.ndarray     #: 4 x n translation Jacobian
    e_t: np.ndarray     #: vec4(t - t_d), m
    J_e: np.ndarray     #: 4 x n Jacobian of the switching error, H-(r_d) C4 J_r
    e_r: np.ndarray     #: vec4(e), the switching rotation error
    pose: Pose          #: the flange pose at q
    q: np.ndarray       #: the joint angles, rad


class QPController:
    """The paper's QP with the original code's error Jacobian ``J_e`` (see the module docstring).

    The cost and the joint-limit rows (gain 1) are the paper's; the rotation term
    uses ``J_e = H-(r_d) C4 J_r``, the Jacobian of the error it multiplies, where the
    paper prints ``J_r`` (``docs/robot-facts.md#rotation-term-printed-vs-working``).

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
        ``T`` (s) of ``q_d(t+T) = q_d(t) + u T`` (0.008); ``limit_gain`` may not exceed ``1/T``,
        and the table plane's default gain is ``1/T``.
    cvxpy_solver, solver_options :
        With ``solver="cvxpy"``: the cvxpy solver name ("CLARABEL" or "OSQP") and
        keyword options passed to ``problem.solve`` (e.g. tolerances).
    limit_gain : float
        ``k`` (1/s) in ``w = k [q - q_min; q_max - q]``, ``0 < k <= 1/T``. The default 1.0 is
        the paper's rows; ``1 / sampling_time`` is the discrete-time bound (joints may run
        onto their limits at full speed).

    Examples
    --------
    >>> from umirobot_edu.maths import UMIRobot
    >>> ctrl = QPController(UMIRobot())
    >>> q = np.zeros(5)
    >>> u = ctrl.step(q, [0.15, 0.02, 0.12], [1.0, 0.0, 0.0, 0.0])     # joint velocity, rad/s
    >>> q_next = q + u * ctrl.sampling_time                            # stays inside the limits
    >>> bool(ctrl.robot.within_limits(q_next))
    True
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
        limit_gain: float = 1.0,
    ):
        if not hasattr(robot, "fkine_and_jacobians"):
            raise ValueError(f"robot must be a kinematic model such as UMIRobot(), got {robot!r}")
        checks = [
            ("alpha", alpha, 0.0 <= alpha <= 1.0, "in [0, 1]"),
            ("damping", damping, damping >= 0.0, ">= 0"),
            ("gain", gain, gain > 0.0, "> 0 (1/s)"),
            ("sampling_time", sampling_time, sampling_time > 0.0, "> 0 seconds"),
        ]
        for name, value, ok, expected in checks:
            if not (math.isfinite(value) and ok):
                raise ValueError(f"{name} must be finite and {expected}, got {value}")
        try:
            k = float(limit_gain)
        except (TypeError, ValueError):
            k = math.nan
        if not (math.isfinite(k) and 0.0 < k <= (1.0 + 1e-12) / sampling_time):
            raise ValueError(f"limit_gain must be in (0, 1/sampling_time] = (0, {1 / sampling_time:g}] 1/s "
                             f"so that q + u T stays inside the limits (the paper's is 1.0), got {limit_gain!r}")
        if solver not in ("quadprog", "cvxpy"):
            raise ValueError(f"solver must be 'quadprog' or 'cvxpy', got {solver!r}")
        self.robot = robot
        self.n = robot.n
        self._alpha, self._damping, self._gain = float(alpha), float(damping), float(gain)
        self._T, self._k = float(sampling_time), float(k)
        self._solver = solver
        self._constraints: list[LinearConstraint] = []
        # with k T near 1 the rows leave no slack for rounding in q + u T: shrink the limits a
        # little; with the paper's k = 1 (k T = 0.008) the slack is (1 - k T)(q_max - q): no shrink
        margin = LIMIT_MARGIN if self._k * self._T > 0.5 else 0.0
        self._q_lo = np.asarray(robot.q_min, dtype=float) + margin
        self._q_hi = np.asarray(robot.q_max, dtype=float) - margin
        # solver-tolerance slack on the joint-limit bounds (rad/s), scaled by their largest size
        self._tol = FEASIBILITY_TOLERANCE * max(1.0, float(np.max(self._q_hi - self._q_lo)) * self._k)
        self._quadprog = QuadprogStep(robot, self._alpha, self._damping, self._gain, self._k,
                                      self._q_lo, self._q_hi, self._constraints, self._tol)
        self._cvx = None
        if solver == "cvxpy":
            try:
                from .qp_cvxpy import CvxpyQP  # imports cvxpy (~1 s), only when asked for
            except ModuleNotFoundError as exc:
                if exc.name != "cvxpy":
                    raise
                raise ModuleNotFoundError(
                    "solver='cvxpy' needs cvxpy, an optional part of the course: pip install "
                    "'umirobot-edu[cvxpy]' (the course's launcher installs it); solver='quadprog' needs nothing more",
                    name="cvxpy") from None
            self._cvx = CvxpyQP(self.n, alpha, damping, gain, cvxpy_solver, solver_options)

    alpha = property(lambda self: self._alpha, doc="Translation weight ``alpha``.")
    damping = property(lambda self: self._damping, doc="Damping ``lambda``.")
    gain = property(lambda self: self._gain, doc="Error decay rate ``eta`` (1/s).")
    sampling_time = property(lambda self: self._T, doc="Sampling time ``T`` (s) the limit rows are built for.")
    limit_gain = property(lambda self: self._k, doc="Gain ``k`` (1/s) of the joint-limit rows.")
    solver = property(lambda self: self._solver if self._cvx is None else f"cvxpy ({self._cvx.solver_name})",
                      doc="The solver's name, as error messages give it.")

    # -- constraints ----------------------------------------------------------------
    def add_constraint(self, W: Union[np.ndarray, LinearConstraint], w=None) -> LinearConstraint:
        """Add rows ``W u <= w`` (constant arrays) or a :class:`LinearConstraint`; returns it.

        Raises
        ------
        ValueError
            If the rows do not have shapes ``(m, n)`` and ``(m,)``.
        """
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
        """Keep the flange above ``z = height`` (m): the table-plane row (not in the paper).

        ``gain`` (1/s) is the row's own, independent of ``limit_gain``: ``None`` is
        ``1 / sampling_time`` (the flange may reach the plane in one step and stop on
        it), a smaller value approaches it gently (see ``table_plane_constraint``).
        """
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
        """The extra constraints, in the order their rows follow the joint-limit rows."""
        return tuple(self._constraints)

    # -- the QP, readable -------------------------------------------------------------
    def task_terms(self, q, t_d, r_d) -> TaskTerms:
        """``J_t, e_t = vec4(t - t_d), J_e = H-(r_d) C4 J_r, e_r = vec4(e)`` at one state.

        Parameters
        ----------
        q : array_like, shape (n,)
            Joint angles (rad).
        t_d : array_like, shape (3,)
            Desired translation (m).
        r_d : array_like, shape (4,)
            Desired rotation ``[w, x, y, z]`` (normalised here).
        """
        pose, J_t, J_r = self.robot.fkine_and_jacobians(q)
        e_t = translation_error(pose.translation, t_d)
        M = rotation_error_map(r_d)                   # H-(r_d) C4
        e_r = switch_branch(M @ pose.rotation)        # vec4(r* r_d) -/+ 1
        return TaskTerms(J_t, e_t, M @ J_r, e_r, pose, np.asarray(q, dtype=float))

    def extra_rows(self, q: np.ndarray, pose: Pose, J_t: np.ndarray):
        """The extra constraints' rows ``(W_x, w_x)`` at this state, or ``(None, None)``."""
        return stacked_rows(self._constraints, q, pose, J_t)

    def qp_matrices(self, q, t_d, r_d) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(H, f, W, w)`` of ``min 1/2 u'Hu + f'u  s.t.  W u <= w`` at this state.

        The single readable source of the controller's QP (``docs/robot-facts.md#as-a-qp``)::

            H = alpha J_t'J_t + (1-alpha) J_e'J_e + lambda^2 I
            f = eta (alpha J_t' e_t + (1-alpha) J_e' e_r)
            W = [-I; I; W_x],   w = [k (q - q_min); k (q_max - q); w_x]

        ``cost(u) = u'Hu + 2 f'u + const`` (twice the QP's objective, the same minimiser);
        ``W_x, w_x`` are the extra constraints' rows. :meth:`step` with quadprog runs the
        same computation fused (:mod:`umirobot_edu.control.qp_fast`).

        Examples
        --------
        >>> from umirobot_edu.maths import UMIRobot
        >>> H, f, W, w = QPController(UMIRobot()).qp_matrices(np.zeros(5), [0.15, 0, 0.1], [1, 0, 0, 0])
        >>> H.shape, f.shape, W.shape, w.shape
        ((5, 5), (5,), (10, 5), (10,))
        """
        J_t, e_t, J_e, e_r, pose, q = self.task_terms(q, t_d, r_d)
        alpha, lam, eta, k = self._alpha, self._damping, self._gain, self._k
        I = np.eye(self.n)
        H = alpha * J_t.T @ J_t + (1 - alpha) * J_e.T @ J_e + lam**2 * I
        f = eta * (alpha * J_t.T @ e_t + (1 - alpha) * J_e.T @ e_r)
        W = np.vstack([-I, I])
        w = k * np.concatenate([q - self._q_lo, self._q_hi - q])  # k = 1: the paper's rows exactly
        W_x, w_x = self.extra_rows(q, pose, J_t)
        if W_x is not None:
            W, w = np.vstack([W, W_x]), np.concatenate([w, w_x])
        return H, f, W, w

    def cost(self, q, t_d, r_d, u) -> float:
        """The paper's cost at ``u`` (rad/s)::

            alpha ||J_t u + eta e_t||^2 + (1-alpha) ||J_e u + eta e_r||^2 + lambda^2 ||u||^2
        """
        J_t, e_t, J_e, e_r, _, _ = self.task_terms(q, t_d, r_d)
        u = as_vector(u, self.n, "u", "joint velocities in rad/s")
        rt, rr = J_t @ u + self._gain * e_t, J_e @ u + self._gain * e_r
        return float(self._alpha * rt @ rt + (1.0 - self._alpha) * rr @ rr + self._damping**2 * u @ u)

    # -- the QP, solved -----------------------------------------------------------------
    def step(self, q, t_d, r_d) -> np.ndarray:
        """The joint velocity ``u`` (n,), rad/s, that solves the QP of :meth:`qp_matrices` at ``q``.

        With quadprog this runs :class:`~umirobot_edu.control.qp_fast.QuadprogStep`: the
        same ``H, f, W, w`` assembled in preallocated buffers (a test checks both agree),
        solved by one Cholesky solve of ``H u = -f`` when that ``u`` satisfies every row
        (then it is the QP's unique solution), else by quadprog (which goes first while
        rows bind: a step after one that needed quadprog most likely needs it too).

        Parameters
        ----------
        q : array_like, shape (n,)
            Joint angles (rad).
        t_d : array_like, shape (3,)
            Desired translation (m).
        r_d : array_like, shape (4,)
            Desired rotation ``[w, x, y, z]`` (normalised here).

        Returns
        -------
        numpy.ndarray, shape (n,)
            ``u``; ``q + u T`` is inside ``[q_min, q_max]`` for every ``q`` inside them (a ``q``
            outside is driven back at rate ``limit_gain``; ``integrate`` clips meanwhile).

        Raises
        ------
        ValueError
            For bad input (saying which and what was expected).
        SolverError
            Naming the solver, if the QP cannot be solved or its answer breaks a row.
        """
        if self._cvx is None:
            return self._quadprog(q, t_d, r_d)
        J_t, e_t, J_e, e_r, pose, qa = self.task_terms(q, t_d, r_d)
        lo, hi = (self._q_lo - qa) * self._k, (self._q_hi - qa) * self._k   # W = [-I; I], w = [-lo; hi]
        W_x, w_x = self.extra_rows(qa, pose, J_t)
        u = self._cvx.solve(J_t, e_t, J_e, e_r, lo, hi, W_x, w_x)
        return checked_solution(u, lo, hi, W_x, w_x, self._tol, self.solver)
