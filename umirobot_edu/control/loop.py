"""Closing the loop: one integration step of the controller's output, and a simulation built on it.

The controller gives a joint velocity ``u``; the target moves by one sampling
time ``T``::

    q_next = clip(q + u T, q_min, q_max)

With the ``T`` the controller's limit rows are built for (its ``sampling_time``),
``q + u T`` is already inside the limits and the clip changes nothing but
rounding; with any other ``T`` the clip is what keeps the target inside.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import rotation_angle_error
from .validate import as_unit_quaternion, as_vector

__all__ = ["integrate", "SimulationResult", "simulate"]


def integrate(q, u, sampling_time_s: float, q_min, q_max) -> np.ndarray:
    """One step of ``q_d(t + T) = q_d(t) + u T``, kept inside the joint limits.

    Parameters
    ----------
    q : array_like, shape (n,)
        Joint targets now (rad).
    u : array_like, shape (n,)
        Joint velocity (rad/s), e.g. ``QPController.step(q, t_d, r_d)``.
    sampling_time_s : float
        ``T`` (s); use the controller's ``sampling_time`` (its limit rows hold for it).
    q_min, q_max : array_like, shape (n,)
        Joint limits (rad), e.g. ``robot.q_min``, ``robot.q_max``.

    Returns
    -------
    numpy.ndarray, shape (n,)
        ``clip(q + u T, q_min, q_max)``.

    Raises
    ------
    ValueError
        If a vector has the wrong shape or is not finite, or ``T`` is not positive.

    Examples
    --------
    >>> integrate([0.0, 1.5], [1.0, 20.0], 0.008, [-1.57, -1.57], [1.57, 1.57]).tolist()
    [0.008, 1.57]
    """
    q_min = np.asarray(q_min, dtype=float)
    q_max = np.asarray(q_max, dtype=float)
    n = q_min.shape[0] if q_min.ndim == 1 else -1
    if n < 0 or q_max.shape != (n,):
        raise ValueError(f"q_min and q_max must be vectors of the same length (rad), got shapes "
                         f"{q_min.shape} and {q_max.shape}")
    q = as_vector(q, n, "q", "joint angles in radians")
    u = as_vector(u, n, "u", "joint velocities in rad/s")
    try:
        T = float(sampling_time_s)
    except (TypeError, ValueError):
        T = math.nan
    if not (math.isfinite(T) and T > 0):
        raise ValueError(f"sampling_time_s must be a positive number of seconds, got {sampling_time_s!r}")
    return np.minimum(np.maximum(q + u * T, q_min), q_max)


@dataclass
class SimulationResult:
    """Samples ``k = 0..N`` of a closed-loop run.

    Attributes
    ----------
    time : numpy.ndarray, shape (N+1,)
        ``k T`` (s).
    q : numpy.ndarray, shape (N+1, n)
        Joint angles (rad).
    translation_error : numpy.ndarray, shape (N+1,)
        ``||t - t_d||`` (m).
    rotation_error : numpy.ndarray, shape (N+1,)
        The angle between ``r`` and ``r_d`` (rad).
    u : numpy.ndarray, shape (N+1, n)
        ``u[k]`` (rad/s) computed at ``q[k]``; the last one is not applied.
    """

    time: np.ndarray
    q: np.ndarray
    translation_error: np.ndarray
    rotation_error: np.ndarray
    u: np.ndarray


def simulate(controller, q0, t_d, r_d, duration: float, T: float | None = None) -> SimulationResult:
    """Run ``q[k+1] = integrate(q[k], controller.step(q[k], t_d, r_d), T, q_min, q_max)`` for ``duration`` s.

    The arm is taken to follow its targets exactly (``q = q_d``).

    Parameters
    ----------
    controller : QPController
        Any object with ``step(q, t_d, r_d)``, ``sampling_time``, ``n`` and ``robot``.
    q0 : array_like, shape (n,)
        Start (rad); it may lie outside the limits (a real reading can).
    t_d, r_d : array_like or callable
        Desired translation (3,) m and rotation (4,) ``[w, x, y, z]``, or functions of
        the time ``t`` (s) giving them (moving targets).
    duration : float
        Seconds; ``round(duration / T)`` steps.
    T : float, optional
        The controller's ``sampling_time`` (the default; any other value is refused,
        since the joint-limit rows are built for that step).

    Examples
    --------
    >>> from umirobot_edu.maths import UMIRobot
    >>> from umirobot_edu.control.qp import QPController
    >>> robot = UMIRobot()
    >>> goal = robot.fkine([0.3, 0.2, 0.1, 0.0, 0.0])
    >>> res = simulate(QPController(robot), np.zeros(5), goal.translation, goal.rotation, 3.0)
    >>> bool(res.translation_error[-1] < 1e-3)
    True
    """
    T = controller.sampling_time if T is None else float(T)
    if T != controller.sampling_time:
        raise ValueError(f"T = {T} s differs from the controller's sampling_time = {controller.sampling_time} s; "
                         f"build it with QPController(..., sampling_time={T})")
    if not (math.isfinite(duration) and duration >= 0):
        raise ValueError(f"duration must be a non-negative number of seconds, got {duration}")
    steps = int(round(duration / T))
    target_t = t_d if callable(t_d) else (lambda _t, v=as_vector(t_d, 3, "t_d", "metres"): v)
    target_r = r_d if callable(r_d) else (lambda _t, v=as_unit_quaternion(r_d): v)
    robot, n = controller.robot, controller.n
    q = np.empty((steps + 1, n))
    u = np.empty((steps + 1, n))
    e_t, e_r = np.empty(steps + 1), np.empty(steps + 1)
    q[0] = as_vector(q0, n, "q0", "joint angles in radians")
    for k in range(steps + 1):
        tk = k * T
        td, rd = target_t(tk), target_r(tk)
        u[k] = controller.step(q[k], td, rd)
        pose = robot.fkine(q[k])
        e_t[k] = np.linalg.norm(pose.translation - np.asarray(td, dtype=float))
        e_r[k] = rotation_angle_error(pose.rotation, rd)
        if k < steps:
            q[k + 1] = integrate(q[k], u[k], T, robot.q_min, robot.q_max)
    return SimulationResult(np.arange(steps + 1) * T, q, e_t, e_r, u)
