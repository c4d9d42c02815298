"""Configuration-space sliders: one per joint and one for the gripper, in whole servo degrees.

The sliders span +/- 90 degrees, the servos' range (``docs/robot-facts.md``),
so no slider position is a command outside the limits. Moving a slider in the
browser calls ``on_change``; the owner moving them (:meth:`ServoSliders.show`)
does not.
"""
from __future__ import annotations

from typing import Callable

import ipywidgets as widgets
import numpy as np

from umirobot_edu.arms.firmware.board import N_JOINTS, N_SERVOS, SERVO_LIMIT_DEG
from umirobot_edu.maths.description import JOINT_ROLES

__all__ = ["ServoSliders"]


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
