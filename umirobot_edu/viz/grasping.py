"""Picking up and putting down scene objects with the gripper, in the viewer.

The viewer has no physics; it follows one rule a judge would apply to a video:

* **grasp**: when servo 5 *closes* (its angle falls below ``grasp_below_rad``,
  0 rad by default: half-way between fully closed -pi/2 and fully open +pi/2)
  and a graspable object's grasp centre (a tomato's centre, a cake slice's or a
  box's middle) is within ``grasp_radius_m`` (1.5 cm) of the grasp point, the
  nearest such object is held: from then on it moves rigidly with the flange;
* **release**: when servo 5 opens again (its angle rises to ``grasp_below_rad``
  or above) the held object is put down upright under where it was, on
  whatever is below: the highest object whose footprint holds that point and
  whose top is at most 1 cm above the object's bottom, else the table top
  (``umirobot_edu.maths.description.TABLE_TOP_Z_M``). Its yaw is kept.

The grasp point is the middle of the fingers: for the built-in gripper
``umirobot_edu.maths.description.GRASP_POINT_IN_FLANGE_M`` (in the flange frame),
for a gripper given in parts the one given to ``attach_gripper``.

:class:`Grasping` is the part of :class:`~umirobot_edu.viz.viewer.Viewer` that
does this; the class using it provides ``_placed`` and ``_objects``
(:class:`~umirobot_edu.viz.objects.SceneObjects`), ``_boxes`` and
``grasp_point_in_flange`` (:class:`~umirobot_edu.viz.gripper.GripperMounting`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from umirobot_edu.maths import description

from . import scene

__all__ = ["Grasping", "GraspEvent", "DEFAULT_GRASP_RADIUS_M", "DEFAULT_GRASP_BELOW_RAD", "SUPPORT_TOLERANCE_M"]

#: An object's grasp centre must be this close to the grasp point when the gripper closes.
DEFAULT_GRASP_RADIUS_M = 0.015
#: Servo 5 below this angle (rad) counts as closed.
DEFAULT_GRASP_BELOW_RAD = 0.0
#: An object put down rests on another whose top is at most this far above its bottom.
SUPPORT_TOLERANCE_M = 0.01


@dataclass(frozen=True)
class GraspEvent:
    """``kind`` "grasp" or "release", the object's name, and where it ended: its bottom's middle (x, y, z)."""

    kind: str
    name: str
    position: tuple[float, float, float]
    on: str | None = None   # release: the object it rests on (None: the table top)


class Grasping:
    """Grasp state kept by the viewer: :attr:`held`, :attr:`grasp_events`."""

    def _init_grasping(self) -> None:
        self.grasp_radius_m = DEFAULT_GRASP_RADIUS_M
        self.grasp_below_rad = DEFAULT_GRASP_BELOW_RAD
        self._held: str | None = None
        self._held_in_flange: np.ndarray | None = None
        self._was_closed = False
        self.grasp_events: list[GraspEvent] = []

    @property
    def held(self) -> str | None:
        """The name of the object in the gripper, or None."""
        return self._held

    def _forget_held(self, name: str) -> None:
        if self._held == name:
            self._held, self._held_in_flange = None, None

    def grasp_point(self, flange: np.ndarray) -> np.ndarray:
        """The grasp point in the base frame for the flange pose ``flange`` (4x4)."""
        return flange[:3, :3] @ self.grasp_point_in_flange + flange[:3, 3]

    def _grasp_sample(self, flange: Callable[[], np.ndarray], gripper: float) -> None:
        """Grasp, carry or release for one drawn sample: ``flange()`` its flange pose (4x4), ``gripper`` servo 5's angle.

        Runs for every sample :meth:`show` is given, so a grasp is never missed
        between two frames; the objects' new poses go out with the next frame
        (:meth:`_object_transforms`).
        """
        closed = gripper < self.grasp_below_rad
        if closed != self._was_closed or (closed and self._held is not None):
            F = flange()
            if closed and not self._was_closed:
                self._try_grasp(F)
            elif not closed and self._held is not None:
                self._release(F)
            if closed and self._held is not None:
                self._placed[self._held].T = F @ self._held_in_flange
        self._was_closed = closed

    def _grasp_needs_flange(self, gripper: float) -> bool:
        """Whether :meth:`_grasp_sample` will need the flange pose for this sample (held, or an edge)."""
        return self._held is not None or (gripper < self.grasp_below_rad) != self._was_closed

    def _object_transforms(self) -> list[tuple[str, np.ndarray]]:
        """(path, pose) of every placed scene object; a frame sends those that changed (carried, put down)."""
        return [(self._objects[name], placed.T) for name, placed in self._placed.items() if name in self._objects]

    def _try_grasp(self, flange: np.ndarray) -> None:
        p = self.grasp_point(flange)
        near = [(float(np.linalg.norm(placed.center - p)), name) for name, placed in self._placed.items()
                if placed.graspable]
        near = [(d, name) for d, name in near if d <= self.grasp_radius_m]
        if not near:
            return
        _, name = min(near)
        self._held = name
        self._held_in_flange = np.linalg.inv(flange) @ self._placed[name].T
        c = self._placed[name].T[:3, 3]
        self.grasp_events.append(GraspEvent("grasp", name, (float(c[0]), float(c[1]), float(c[2]))))

    def _support(self, name: str, xy, bottom_z: float) -> tuple[float, str | None]:
        """The height an object put down at ``xy`` rests at, and on what (None: the table top)."""
        best, on = description.TABLE_TOP_Z_M, None
        for other, placed in self._placed.items():
            if other == name or not placed.graspable or not placed.covers(xy):
                continue
            top = placed.top_z
            if top <= bottom_z + SUPPORT_TOLERANCE_M and top > best:
                best, on = top, other
        return best, on

    def _release(self, flange: np.ndarray) -> None:
        name = self._held
        placed = self._placed[name]
        carried = flange @ self._held_in_flange
        # upright again, keeping the yaw of the object's x axis (if it points up, the yaw it had)
        x_axis = carried[:3, 0]
        yaw = math.atan2(x_axis[1], x_axis[0]) if np.hypot(x_axis[0], x_axis[1]) > 1e-6 else \
            math.atan2(placed.T[1, 0], placed.T[0, 0])
        centre = (carried @ np.array([0.0, 0.0, placed.center_z, 1.0]))[:3]
        z, on = self._support(name, centre[:2], centre[2] - placed.center_z)
        c, s = math.cos(yaw), math.sin(yaw)
        placed.T = scene.transform(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), (centre[0], centre[1], z))
        if name in self._boxes:  # add_box(on=...) stacks on where the box is now
            self._boxes[name] = (placed.T[:3, 3].copy(), self._boxes[name][1])
        self._held, self._held_in_flange = None, None
        p = placed.T[:3, 3]
        self.grasp_events.append(GraspEvent("release", name, (float(p[0]), float(p[1]), float(p[2])), on))
