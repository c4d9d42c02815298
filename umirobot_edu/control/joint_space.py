"""Configuration-space control: move joint targets toward ``q_d`` at a bounded rate.

Like the firmware's servo slew (at most one degree per loop), each step is::

    q_next = clip(q + clip(clip(q_d, q_min, q_max) - q, -max_step, max_step), q_min, q_max)
"""
from __future__ import annotations

import math
import numbers

import numpy as np

from umirobot_edu.maths import SerialManipulator, UMIRobot

from .validate import as_vector

__all__ = ["JointSpaceController", "MAX_TRAJECTORY_STEPS"]

#: :meth:`JointSpaceController.trajectory` refuses more steps than this (the array would be huge).
MAX_TRAJECTORY_STEPS = 1_000_000


class JointSpaceController:
    """Move joint targets toward ``q_d`` by at most ``max_step`` rad per step.

    Parameters
    ----------
    robot : SerialManipulator, optional
        Gives the limits ``q_min``, ``q_max`` (rad); ``UMIRobot()`` by default.
    max_step : float
        Largest change of any joint per step (rad); one degree by default.

    Examples
    --------
    >>> js = JointSpaceController()
    >>> q = js.step(np.zeros(5), [1.0, 0.0, 0.0, 0.0, -1.0])
    >>> np.degrees(q).round(6).tolist()
    [1.0, 0.0, 0.0, 0.0, -1.0]
    """

    def __init__(self, robot: SerialManipulator | None = None, max_step: float = math.radians(1.0)):
        robot = UMIRobot() if robot is None else robot
        if not (math.isfinite(max_step) and max_step > 0):
            raise ValueError(f"max_step must be a positive angle in radians, got {max_step}")
        self.robot = robot
        self.max_step = float(max_step)
        self.q_min = np.asarray(robot.q_min, dtype=float)
        self.q_max = np.asarray(robot.q_max, dtype=float)

    def step(self, q, q_d) -> np.ndarray:
        """The next joint targets (n,), rad: every joint moves at most ``max_step`` toward ``q_d``.

        ``q_d`` is clipped to the limits first, and the result is always inside them (the
        limits win over the rate: a reading outside the limits is brought back at once).
        """
        n = self.q_min.size
        q = as_vector(q, n, "q", "joint angles in radians")
        q_d = np.clip(as_vector(q_d, n, "q_d", "desired joint angles in radians"), self.q_min, self.q_max)
        return np.clip(q + np.clip(q_d - q, -self.max_step, self.max_step), self.q_min, self.q_max)

    def trajectory(self, q0, q_d, steps: int) -> np.ndarray:
        """``steps + 1`` targets, shape (steps + 1, n), from ``q0`` (clipped to the limits) toward ``q_d``.

        Raises
        ------
        ValueError
            If ``steps`` is not a whole number in ``[0, MAX_TRAJECTORY_STEPS]``.
        """
        whole = isinstance(steps, numbers.Real) and not isinstance(steps, bool) and float(steps).is_integer()
        if not (whole and 0 <= steps <= MAX_TRAJECTORY_STEPS):
            raise ValueError(f"steps must be a whole number from 0 to {MAX_TRAJECTORY_STEPS:,}, got {steps!r}")
        out = np.empty((int(steps) + 1, self.q_min.size))
        out[0] = np.clip(as_vector(q0, self.q_min.size, "q0", "joint angles in radians"), self.q_min, self.q_max)
        for i in range(int(steps)):
            out[i + 1] = self.step(out[i], q_d)
        return out
