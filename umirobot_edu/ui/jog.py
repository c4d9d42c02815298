"""Task-space jogging: move the flange a step along a base axis with the QP controller.

:func:`jog_configuration` is the computation (no widgets): from a
configuration ``q`` the controller is run at its own sampling time ``T``,

.. math::

    q \\leftarrow \\operatorname{clip}(q + T\\,u,\\ q_{min},\\ q_{max}),\\qquad
    u = \\mathrm{controller.step}(q, t_d, r_d)

(:func:`umirobot_edu.control.loop.integrate`; its limit rows hold for that
``T`` only), until the translation is within ``tolerance_m`` of
``t_d = t(q) + step e_axis``, with the starting orientation kept. The result
is rounded to whole degrees inside the limits
(:func:`umirobot_edu.teleop.limits.commandable_joints`), what the arm is sent.

With a table guard (``floor_z_m``; the panel's default is
:data:`umirobot_edu.teleop.limits.TABLE_GUARD_Z_M`) the controller carries the
table-plane row, so a goal below the plane ends on it, and the whole degrees
are chosen (each joint rounded down or up) so that the flange stays above it
too. :class:`JogControls` are the buttons and the step box.
"""
from __future__ import annotations

import itertools
import math
from typing import Callable

import ipywidgets as widgets
import numpy as np

from umirobot_edu.control.loop import integrate
from umirobot_edu.teleop.limits import commandable_joints, guard_table

__all__ = ["AXES", "MAX_JOG_STEP_M", "JOG_TOLERANCE_M", "check_jog", "jog_configuration", "whole_degrees_above",
           "jog_message", "jog_controller", "JogControls"]

#: The base frame's axes, by name.
AXES = {"x": 0, "y": 1, "z": 2}
#: The largest jog step accepted (m).
MAX_JOG_STEP_M = 0.05
#: A jog stops once the flange is this close to its goal (m).
JOG_TOLERANCE_M = 2e-4


def check_jog(axis: str, direction: int, step_m: float) -> float:
    """Check a jog request; returns the step (m).

    Raises
    ------
    ValueError
        If ``axis`` is not ``'x'``, ``'y'`` or ``'z'``, ``direction`` not +1 or
        -1, or ``step_m`` not within ``(0, MAX_JOG_STEP_M]``.
    """
    if axis not in AXES:
        raise ValueError(f"jog axis must be one of 'x', 'y', 'z', got {axis!r}")
    if isinstance(direction, bool) or direction not in (-1, 1):
        raise ValueError(f"jog direction must be +1 or -1, got {direction!r}")
    step = float(step_m)
    if not math.isfinite(step) or not 0 < step <= MAX_JOG_STEP_M:
        raise ValueError(f"jog step must be within (0, {MAX_JOG_STEP_M}] m, got {step_m}")
    return step


def jog_configuration(robot, controller, q, axis: str, direction: int, step_m: float,
                      max_iterations: int = 500, tolerance_m: float = JOG_TOLERANCE_M,
                      floor_z_m: float | None = None) -> np.ndarray:
    """Joint targets (whole degrees, as radians) that move the flange ``direction * step_m`` along ``axis``.

    Parameters
    ----------
    robot : SerialManipulator
        The model: forward kinematics and joint limits.
    controller : QPController
        Anything with ``step(q, t_d, r_d) -> u`` and ``sampling_time`` (s).
    q : array_like (n,)
        The starting configuration (rad).
    axis, direction, step_m
        See :func:`check_jog`.
    max_iterations : int
        Controller steps at most (500 x 8 ms = 4 s of control).
    tolerance_m : float
        Stop once the translation is this close to the goal.
    floor_z_m : float, optional
        The table guard (m, base frame): the whole degrees keep the flange
        above it (:func:`whole_degrees_above`). The controller should carry
        the same plane (:func:`umirobot_edu.teleop.limits.guard_table`), as
        the panel's does.

    Returns
    -------
    (n,) ndarray
        Radians, each a whole degree within ``[q_min, q_max]`` (and +/- pi/2).
    """
    step = check_jog(axis, direction, step_m)
    T = float(controller.sampling_time)
    q = np.asarray(q, dtype=float)
    start = robot.fkine(q)
    t_d = np.asarray(start.translation, dtype=float) + direction * step * np.eye(3)[AXES[axis]]
    r_d = np.asarray(start.rotation, dtype=float)
    for _ in range(int(max_iterations)):
        if np.linalg.norm(np.asarray(robot.fkine(q).translation) - t_d) < tolerance_m:
            break
        u = np.asarray(controller.step(q, t_d, r_d), dtype=float)
        q = integrate(q, u, T, robot.q_min, robot.q_max)
    # the whole degrees the arm is sent, each inside the limits (rounding must not step out)
    q = commandable_joints(q, robot.q_min, robot.q_max)
    if floor_z_m is not None:
        return whole_degrees_above(robot, q, floor_z_m)
    return np.deg2rad(np.rint(np.rad2deg(q)))


def whole_degrees_above(robot, q, floor_z_m: float) -> np.ndarray:
    """The whole degrees nearest ``q`` that keep the flange above ``z = floor_z_m`` (radians).

    Rounding each joint to the nearest degree can lower the flange by a
    millimetre or two; if it takes the flange below the plane, every
    combination of rounding each joint down or up (``2^n``, within the
    limits) is tried and the nearest one above the plane is taken. If none
    is above (``q`` itself is below), the highest one is.

    Parameters
    ----------
    robot : SerialManipulator
        The model (batched forward kinematics, ``q_min``, ``q_max``).
    q : array_like (n,)
        Joint angles (rad) inside the limits.
    floor_z_m : float
        The plane (m, base frame).
    """
    deg = np.rad2deg(np.asarray(q, dtype=float))
    nearest = np.rint(deg)
    if float(np.asarray(robot.fkine(np.deg2rad(nearest)).translation)[2]) >= floor_z_m:
        return np.deg2rad(nearest)
    lo = np.ceil(np.rad2deg(np.maximum(robot.q_min, -math.pi / 2)) - 1e-9)
    hi = np.floor(np.rad2deg(np.minimum(robot.q_max, math.pi / 2)) + 1e-9)
    choices = [sorted({min(max(math.floor(d), a), b), min(max(math.ceil(d), a), b)})
               for d, a, b in zip(deg.tolist(), lo.tolist(), hi.tolist())]
    candidates = np.array(list(itertools.product(*choices)), dtype=float)
    z = np.asarray(robot.fkine(np.deg2rad(candidates)).translation)[:, 2]
    above = z >= floor_z_m
    if not above.any():
        return np.deg2rad(candidates[int(np.argmax(z))])
    distance = np.where(above, np.linalg.norm(candidates - deg, axis=1), np.inf)
    return np.deg2rad(candidates[int(np.argmin(distance))])


def jog_controller(robot, table_guard_z_m: float | None):
    """A :class:`~umirobot_edu.control.qp.QPController` for jogging, keeping the flange above ``table_guard_z_m`` (m).

    ``None`` gives a controller with the joint limits only.
    """
    from umirobot_edu.control.qp import QPController  # quadprog: loaded on the first jog

    # k = 1/T (the discrete-time bound), not the paper's k = 1: the table-plane row must be
    # able to lift a flange that starts below the plane, which |u| <= q_max - q cannot
    # (infeasible from ~1 mm below; docs/robot-facts.md#joint-limit-rows)
    controller = QPController(robot, sampling_time=0.008, limit_gain=1 / 0.008)
    if table_guard_z_m is not None:
        guard_table(controller, table_guard_z_m)
    return controller


def jog_message(robot, q_from, q_to, axis: str, direction: int, step_m: float, floor_z_m: float | None) -> str:
    """The status line after a jog: how far the flange moved along ``axis``, and whether the table stopped it."""
    k = AXES[axis]
    t_from, t_to = (np.asarray(robot.fkine(q).translation, dtype=float) for q in (q_from, q_to))
    moved = float(t_to[k] - t_from[k])
    text = f"jog {'+' if direction > 0 else '-'}{axis}: moved {1000 * moved:+.1f} mm of {1000 * direction * step_m:+.1f} mm"
    # the goal was below the guard and the flange ended near it: say why it stopped short
    if floor_z_m is not None and t_from[2] + (direction * step_m if k == 2 else 0.0) < floor_z_m \
            and t_to[2] < floor_z_m + 3e-3:
        text += f" (held above the table: the flange stays above z = {1000 * floor_z_m:.1f} mm)"
    return text


class JogControls:
    """Six buttons (-x, +x, -y, +y, -z, +z) and a step box in millimetres.

    Parameters
    ----------
    on_jog : callable(axis, direction)
        Called when a button is pressed.
    step_m : float
        The initial step (m).
    """

    def __init__(self, on_jog: Callable[[str, int], None], step_m: float = 0.01) -> None:
        self.step_box = widgets.BoundedFloatText(value=1000 * step_m, min=0.1, max=1000 * MAX_JOG_STEP_M, step=1.0,
                                                 description="step [mm]")
        self.buttons: dict[tuple[str, int], widgets.Button] = {}
        for axis in AXES:
            for direction in (-1, +1):
                b = widgets.Button(description=f"{'+' if direction > 0 else '-'}{axis}", disabled=True,
                                   layout=widgets.Layout(width="4em"))
                b.add_class(f"umirobot-jog-{axis}-{'plus' if direction > 0 else 'minus'}")  # for browser tests
                b.on_click(lambda _, a=axis, d=direction: on_jog(a, d))
                self.buttons[(axis, direction)] = b
        rows = [widgets.HBox([self.buttons[(a, -1)], self.buttons[(a, +1)]]) for a in AXES]
        self.widget = widgets.VBox([widgets.HTML("<b>Task-space jog</b>"), *rows, self.step_box])

    @property
    def step_m(self) -> float:
        """The step in the box, metres."""
        return self.step_box.value / 1000.0

    def enable(self, enabled: bool) -> None:
        for b in self.buttons.values():
            b.disabled = not enabled
