"""Configuration-space sliders: one per joint and one for the gripper, in whole servo degrees.

The sliders span +/- 90 degrees, the servos' range (``docs/robot-facts.md``),
so no slider position is a command outside the limits. Moving a slider in the
browser calls ``on_change``; the owner moving them (:meth:`ServoSliders.show`)
does not.

:func:`slider_targets_above` is the table guard for slider targets, the same
plane the jog and the task-space master keep the flange above
(:data:`umirobot_edu.teleop.limits.TABLE_GUARD_Z_M`): a slider moved (or a
value typed into its readout) that would take the flange below it stops at
the last whole degree above it, and says so.
"""
from __future__ import annotations

from typing import Callable

import ipywidgets as widgets
import numpy as np

from umirobot_edu.arms.firmware.board import N_JOINTS, N_SERVOS, SERVO_LIMIT_DEG
from umirobot_edu.maths.description import JOINT_ROLES

__all__ = ["ServoSliders", "slider_targets_above"]


def _flange_z(robot, deg: np.ndarray) -> np.ndarray:
    """The flange's height (m, base frame) for whole-degree joint targets ``deg`` ((n,) or (k, n))."""
    return np.asarray(robot.fkine(np.deg2rad(np.asarray(deg, dtype=float))).translation)[..., 2]


def slider_targets_above(robot, previous_deg, requested_deg, floor_z_m: float) -> tuple[np.ndarray, str | None]:
    """The joint targets (whole degrees) to send for ``requested_deg`` with the flange kept above ``floor_z_m``.

    A request whose flange is above the plane is sent as it is. Otherwise the
    joints move from ``previous_deg`` (what was sent last, above the plane)
    toward the request one whole degree at a time and stop at the last
    configuration above the plane, as if the slider met the table. From a
    configuration already below the plane (an arm that started there), a
    request that raises the flange is sent and one that lowers it is not.

    Parameters
    ----------
    robot : SerialManipulator
        The model (batched forward kinematics).
    previous_deg, requested_deg : array_like (n,)
        Joint targets, whole degrees: the last one sent and the one asked for.
    floor_z_m : float
        The plane (m, base frame).

    Returns
    -------
    (n,) ndarray, str or None
        The targets to send (whole degrees) and, when they differ from the
        request, a message naming each joint held, where, and why.
    """
    prev = np.rint(np.asarray(previous_deg, dtype=float))
    req = np.rint(np.asarray(requested_deg, dtype=float))
    if prev.shape != req.shape or prev.shape != (robot.n,):
        raise ValueError(f"slider targets need {robot.n} joint angles each, got {prev.shape} and {req.shape}")
    z_req = float(_flange_z(robot, req))
    floor = min(float(floor_z_m), float(_flange_z(robot, prev)))  # below the plane already: no lower than now
    if z_req >= floor:
        return req, None
    steps = int(np.max(np.abs(req - prev)))
    path = np.rint(prev + (req - prev) * (np.arange(steps + 1)[:, None] / max(steps, 1)))
    above = _flange_z(robot, path) >= floor - 1e-12  # (batched and single forward kinematics may differ by an ulp)
    above[0] = True  # path[0] is prev: above by construction
    if above.all():  # only within rounding of the plane
        return req, None
    sent = path[int(np.argmin(above)) - 1]
    held = [f"q{i} {JOINT_ROLES[i]} held at {int(sent[i])} deg (asked {int(req[i])})"
            for i in range(robot.n) if sent[i] != req[i]]
    return sent, (f"{', '.join(held)}: the flange would go below z = {1000 * float(floor_z_m):.1f} mm, the "
                  "table guard (the table top plus the gripper's reach), as the jog keeps it")


class ServoSliders:
    """Six integer-degree sliders (``q0..q4``, gripper).

    Parameters
    ----------
    on_change : callable()
        Called when the browser (or code setting ``slider.value``) moves a slider.
    """

    def __init__(self, on_change: Callable[[], None]) -> None:
        self._on_change = on_change
        self._suppress = False  # True while show() moves the sliders

        def slider(label: str, index: int) -> widgets.IntSlider:
            s = widgets.IntSlider(value=0, min=-SERVO_LIMIT_DEG, max=SERVO_LIMIT_DEG, step=1,
                                  description=label, disabled=True, continuous_update=True,
                                  style={"description_width": "11em"})
            s.add_class(f"umirobot-servo-{index}")  # a stable handle for browser tests
            s.observe(self._changed, names="value")
            return s

        # the joint's role in the label: "q3 forearm roll [deg]", as the lectures and docs name them
        self.joints = [slider(f"q{i} {JOINT_ROLES[i]} [deg]", i) for i in range(N_JOINTS)]
        self.gripper = slider("gripper (servo 5) [deg]", N_JOINTS)
        self.widget = widgets.VBox([widgets.HTML("<b>Joints</b>"), *self.joints, self.gripper])

    @property
    def all(self) -> list[widgets.IntSlider]:
        return [*self.joints, self.gripper]

    def _changed(self, change) -> None:
        if not self._suppress:
            self._on_change()

    @property
    def degrees(self) -> np.ndarray:
        """The six slider values, integer degrees (index 5 = gripper)."""
        return np.array([s.value for s in self.all], dtype=int)

    def show(self, degrees, start: int = 0) -> None:
        """Put sliders ``start, start + 1, ...`` at ``degrees`` (whole degrees) without calling ``on_change``.

        Raises
        ------
        ValueError
            If a value is not finite or outside [-90, 90] degrees, or there are too many.
        """
        deg = np.atleast_1d(np.asarray(degrees, dtype=float))
        if start < 0 or start + deg.size > N_SERVOS:
            raise ValueError(f"{deg.size} slider values from slider {start} do not fit the {N_SERVOS} sliders")
        if not np.all(np.isfinite(deg)) or np.any(np.abs(deg) > SERVO_LIMIT_DEG):
            raise ValueError(f"slider angles must be within [-90, 90] degrees, got {deg.tolist()}")
        self._suppress = True
        try:
            for s, d in zip(self.all[start:], deg):
                s.value = int(round(d))
        finally:
            self._suppress = False

    def enable(self, enabled: bool) -> None:
        for s in self.all:
            s.disabled = not enabled
