"""Masters: turn one reading of the master device into a follower target ``(q, gripper)``.

The master device is six potentiometers and five buttons (an arm's
``read().potentiometers`` and ``digital_inputs``):

* :class:`JointSpaceMaster`: knob ``i`` drives joint ``i``, knob 5 the gripper,
  through the :class:`~umirobot_edu.teleop.calibration.Calibration` map.
* :class:`TaskSpaceMaster`: knobs 0..2 move the flange's target translation
  around a home pose, knobs 3..5 rotate its target orientation, a button
  closes the gripper; the :class:`~umirobot_edu.control.qp.QPController` turns the
  pose into joint targets at its own sampling time ``T`` (0.008 s), keeping the
  flange above the table (:func:`~umirobot_edu.teleop.limits.guard_table`) by default.

Both filter every knob the same way (:class:`InputFilter`): a first-order
low-pass, then a deadband. :class:`~umirobot_edu.teleop.loop.Teleoperation`
runs a master in its loop.
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np

from umirobot_edu.arms.base import ArmState
from umirobot_edu.arms.firmware.board import GRIPPER_CLOSED_RAD, GRIPPER_OPEN_RAD, N_DIGITAL_INPUTS, N_JOINTS
from umirobot_edu.control.loop import integrate
from umirobot_edu.maths import quaternion as quat

from .calibration import Calibration
from .limits import GRIPPER_LIMIT_RAD, TABLE_GUARD_Z_M, guard_table

__all__ = ["InputFilter", "Master", "JointSpaceMaster", "TaskSpaceMaster", "DEFAULT_CUTOFF_HZ", "DEFAULT_DEADBAND",
           "MAX_STEP_S"]

DEFAULT_CUTOFF_HZ = 3.0
DEFAULT_DEADBAND = 0.01
#: The longest step a master integrates at once (a stalled loop must not lurch).
MAX_STEP_S = 0.25


class InputFilter:
    """Low-pass, then deadband, for ``n`` channels (applied to knob positions in [0, 1]).

    .. math::

        y_k = y_{k-1} + a\\,(x_k - y_{k-1}),\\quad a = 1 - e^{-2\\pi f_c\\,\\Delta t}
        \\qquad\\text{(first-order low-pass, cut-off } f_c\\text{)}

        z_k = \\operatorname{clip}(z_{k-1},\\; y_k - d,\\; y_k + d)
        \\qquad\\text{(deadband of half-width } d\\text{)}

    The deadband is a "backlash": the output stays still while the filtered
    input jitters within ``+/- d`` of it, and follows continuously (no jumps)
    once the input moves further. ``a`` uses the actual ``dt`` so the filter
    behaves the same at any loop rate. The first sample initialises both.
    """

    def __init__(self, n: int, cutoff_hz: float | None = DEFAULT_CUTOFF_HZ, deadband: float = DEFAULT_DEADBAND):
        if cutoff_hz is not None and not (math.isfinite(cutoff_hz) and cutoff_hz > 0):
            raise ValueError(f"cutoff_hz must be a positive frequency (Hz) or None (no low-pass), got {cutoff_hz}")
        if not (math.isfinite(deadband) and 0 <= deadband < 0.5):
            raise ValueError(f"deadband must be in [0, 0.5) (a fraction of the knob's travel), got {deadband}")
        self.n, self.cutoff_hz, self.deadband = int(n), cutoff_hz, float(deadband)
        self.reset()

    def reset(self) -> None:
        """Forget the past: the next sample initialises the filter again."""
        self._low: np.ndarray | None = None  # y, the low-pass output
        self._out: np.ndarray | None = None  # z, the deadband output

    def __call__(self, x, dt: float) -> np.ndarray:
        """Filter one sample ``x`` (n,) taken ``dt`` s after the previous one; the output (n,)."""
        x = np.array(x, dtype=float).reshape(self.n)  # a copy: the caller's array is never kept
        if self._low is None:
            self._low, self._out = x, x.copy()
            return self._out.copy()
        if self.cutoff_hz is None:
            self._low = x
        else:
            a = 1.0 - math.exp(-2.0 * math.pi * self.cutoff_hz * max(0.0, float(dt)))
            self._low = self._low + a * (x - self._low)
        d = self.deadband
        self._out = np.clip(self._out, self._low - d, self._low + d)
        return self._out.copy()


class Master(ABC):
    """Maps master-device readings to follower targets; see the subclasses."""

    def __init__(self, calibration: Calibration, cutoff_hz: float | None = DEFAULT_CUTOFF_HZ,
                 deadband: float = DEFAULT_DEADBAND) -> None:
        if not isinstance(calibration, Calibration):
            raise TypeError(
                f"a master needs a Calibration (from CalibrationSweep.result() or load_calibration()), "
                f"got {type(calibration).__name__}"
            )
        self.calibration = calibration
        self.filter = InputFilter(len(calibration.channels), cutoff_hz, deadband)

    def reset(self, q=None, gripper: float | None = None) -> None:
        """Start afresh from the follower's current target (called by :class:`~umirobot_edu.teleop.loop.Teleoperation`)."""
        self.filter.reset()

    def knobs(self, state: ArmState, dt: float) -> np.ndarray:
        """The filtered knob positions, (6,) in [0, 1]."""
        return self.filter(self.calibration.fractions(state.potentiometers), dt)

    @abstractmethod
    def update(self, state: ArmState, dt: float) -> tuple[np.ndarray, float]:
        """``(q (5,), gripper)`` in radians from one master reading, ``dt`` s after the previous one."""


class JointSpaceMaster(Master):
    """Knob ``i`` -> joint ``i`` (0..4), knob 5 -> gripper.

    ``q_i = q_min,i + z_i (q_max,i - q_min,i)`` with ``z`` the filtered knob
    position (:class:`InputFilter`) and the ranges of the calibration.

    Parameters
    ----------
    calibration : Calibration
    cutoff_hz : float or None
        Low-pass cut-off (Hz); ``None`` for none.
    deadband : float
        Deadband half-width as a fraction of each knob's travel (0.01 = 1 %,
        1.8 degrees on a +/- 90 degree joint).
    """

    def update(self, state: ArmState, dt: float) -> tuple[np.ndarray, float]:
        """``(q (5,), gripper)`` in radians: each knob's filtered position mapped onto its range."""
        z = self.knobs(state, dt)
        lo = np.array([c.q_min for c in self.calibration.channels])
        hi = np.array([c.q_max for c in self.calibration.channels])
        angles = lo + z * (hi - lo)
        return angles[:N_JOINTS], float(angles[N_JOINTS])


class TaskSpaceMaster(Master):
    """Knobs move a target pose around a home pose; the QP controller follows it.

    With ``s = 2 z - 1`` in [-1, 1] (``z`` the filtered knob positions)::

        t_d = t_home + [s0, s1, s2] * translation_range             (base frame, m)
        r_d = rz(s5 * rotation_range) ry(s4 * ...) rx(s3 * ...) r_home

    so centred knobs ask for the home pose. Each :meth:`update` runs the
    controller once per whole sampling time ``T = controller.sampling_time``
    elapsed (the remainder carries over; at most ``MAX_STEP_S`` of backlog),
    integrating ``q_d <- clip(q_d + u T, q_min, q_max)``
    (as :func:`umirobot_edu.control.loop.integrate` does): the QP runs at the period
    its limit rows were built for, whatever the loop's rate. The gripper is
    driven separately: by a button (closed while pressed) or fixed.

    By default the controller also keeps the flange above the table,
    ``z >= TABLE_GUARD_Z_M`` (the table top plus a margin for the gripper,
    :mod:`umirobot_edu.teleop.limits`): a knob asking for a pose below it gets
    the flange held on that plane, not driven into the table. Joint limits
    alone do not do that.

    Parameters
    ----------
    calibration : Calibration
        Only each channel's voltage span and inversion are used here.
    robot : SerialManipulator, optional
        Kinematic model (default ``UMIRobot()``).
    home_q : array_like (5,), optional
        Configuration of the home pose (default all zeros: every joint mid-range).
    translation_range : float or (3,)
        Largest offset along x, y, z (m); default 0.04.
    rotation_range : float or (3,)
        Largest rotation about x, y, z (rad); default 0.5.
    controller : QPController, optional
        Default ``QPController(robot, limit_gain=1 / T)`` (alpha 0.999, lambda 0.01, eta 4,
        T 0.008 s; joint-limit gain 1/T so the table guard stays feasible).
    gripper_button : int or None
        Digital input (0..4) that closes the gripper while pressed; ``None``: fixed open.
    gripper_open, gripper_closed : float
        Gripper angles (rad); default ``arm.GRIPPER_OPEN_RAD`` / ``GRIPPER_CLOSED_RAD``
        (a larger angle opens wider, as the viewer draws it).
    table_guard_z_m : float or None
        The plane (m, base frame) the flange is kept above, added to the
        controller (also to one passed in); default
        :data:`~umirobot_edu.teleop.limits.TABLE_GUARD_Z_M`. ``None`` opts out.
    """

    def __init__(self, calibration: Calibration, robot=None, home_q=None, translation_range=0.04,
                 rotation_range=0.5, controller=None, gripper_button: int | None = 0,
                 gripper_open: float = GRIPPER_OPEN_RAD, gripper_closed: float = GRIPPER_CLOSED_RAD,
                 cutoff_hz: float | None = DEFAULT_CUTOFF_HZ, deadband: float = DEFAULT_DEADBAND,
                 table_guard_z_m: float | None = TABLE_GUARD_Z_M) -> None:
        super().__init__(calibration, cutoff_hz, deadband)
        if robot is None:
            from umirobot_edu.maths.umirobot import UMIRobot

            robot = UMIRobot()
        if controller is None:
            from umirobot_edu.control.qp import QPController

            # k = 1/T (the discrete-time bound), not the paper's k = 1: the table-plane row must be
            # able to lift a flange that starts below the plane, which |u| <= q_max - q cannot
            # (infeasible from ~1 mm below; docs/robot-facts.md#joint-limit-rows)
            controller = QPController(robot, sampling_time=0.008, limit_gain=1 / 0.008)
        self.robot, self.controller = robot, controller
        #: the controller's table-plane constraint, or None (opted out)
        self.table_guard = None if table_guard_z_m is None else guard_table(controller, table_guard_z_m)
        self.home_q = np.zeros(robot.n) if home_q is None else np.asarray(home_q, dtype=float).reshape(robot.n)
        if not robot.within_limits(self.home_q):
            raise ValueError(f"home_q {self.home_q.tolist()} is outside the joint limits")
        home = robot.fkine(self.home_q)
        self.t_home = np.asarray(home.translation, dtype=float).copy()
        self.r_home = np.asarray(home.rotation, dtype=float).copy()
        self.translation_range = _positive3(translation_range, "translation_range")
        self.rotation_range = _positive3(rotation_range, "rotation_range")
        if gripper_button is not None and not (isinstance(gripper_button, int) and 0 <= gripper_button < N_DIGITAL_INPUTS):
            raise ValueError(f"gripper_button must be a digital input 0..4 or None, got {gripper_button!r}")
        for name, g in (("gripper_open", gripper_open), ("gripper_closed", gripper_closed)):
            if not (math.isfinite(g) and abs(g) <= GRIPPER_LIMIT_RAD):
                raise ValueError(f"{name} must be within +/- pi/2 rad, got {g}")
        self.gripper_button = gripper_button
        self.gripper_open, self.gripper_closed = float(gripper_open), float(gripper_closed)
        self.q_d = self.home_q.copy()
        self._pending_s = 0.0
        #: controller steps run so far
        self.controller_steps = 0
        #: the last desired pose, for display and tests
        self.t_d, self.r_d = self.t_home.copy(), self.r_home.copy()

    def reset(self, q=None, gripper: float | None = None) -> None:
        super().reset()
        self._pending_s = 0.0
        if q is not None:
            self.q_d = np.clip(np.asarray(q, dtype=float).reshape(self.robot.n), self.robot.q_min, self.robot.q_max)

    def desired_pose(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(t_d, r_d)`` for knob positions ``z`` (6,) in [0, 1] (see the class docstring).

        ``s = 2 z - 1`` in [-1, 1]; ``t_d = t_home + s[0:3] * translation_range`` and
        ``r_d = r_z r_y r_x r_home`` with ``r_a = from_axis_angle(e_a, s_a * rotation_range_a)``.
        """
        s = 2.0 * np.asarray(z, dtype=float).reshape(6) - 1.0
        t_d = self.t_home + s[0:3] * self.translation_range
        angles = s[3:6] * self.rotation_range
        rx, ry, rz = (quat.from_axis_angle(axis, angle) for axis, angle in zip(np.eye(3), angles))
        r_d = quat.hamilton_product(quat.hamilton_product(quat.hamilton_product(rz, ry), rx), self.r_home)
        return t_d, r_d

    def update(self, state: ArmState, dt: float) -> tuple[np.ndarray, float]:
        """Step the controller for the ``dt`` s elapsed; ``(q_d (5,), gripper)`` in radians."""
        z = self.knobs(state, dt)
        self.t_d, self.r_d = self.desired_pose(z)
        T = self.controller.sampling_time
        # whole control periods elapsed; the remainder carries over, so on average
        # the QP runs exactly once every T seconds whatever the loop's rate
        self._pending_s = min(self._pending_s + max(0.0, float(dt)), MAX_STEP_S)
        steps = int(self._pending_s / T + 1e-9)
        self._pending_s -= steps * T
        q = self.q_d
        for _ in range(steps):
            q = integrate(q, self.controller.step(q, self.t_d, self.r_d), T, self.robot.q_min, self.robot.q_max)
        self.controller_steps += steps
        self.q_d = q
        gripper = self.gripper_open
        if self.gripper_button is not None and int(state.digital_inputs[self.gripper_button]) == 0:
            gripper = self.gripper_closed
        return q.copy(), gripper


def _positive3(value, name: str) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(value, dtype=float), (3,)).copy()
    if not (np.all(np.isfinite(arr)) and np.all(arr >= 0)):
        raise ValueError(f"{name} must be one or three non-negative numbers, got {value!r}")
    return arr
