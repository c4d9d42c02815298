"""A student's gripper in the viewer: one rigid STL, or parts that servo 5 moves.

:class:`GripperPart` is one STL mesh fixed in the flange frame (frame 5, the
frame ``q4`` turns), optionally turning about a hinge axis as servo 5 turns: a
fixed jaw and a moving finger, or two fingers geared to turn opposite ways.
Its pose in the flange frame at servo 5's angle ``g`` (radians) is::

    theta = turn_per_rad (g - drawn_at_rad)
    P(g)  = H(hinge_point, hinge_axis, theta)  transform  diag(scale, scale, scale, 1)

with ``H`` the rotation by ``theta`` about the line through ``hinge_point``
along ``hinge_axis`` (right-handed). A part without ``hinge_axis`` never moves.

:class:`GripperMounting` is the part of :class:`~umirobot_edu.viz.viewer.Viewer`
that attaches them; the class using it provides ``_send(commands)``, ``_lock``,
``_gripper``, ``model`` and ``_check_open()``.
"""
from __future__ import annotations

import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from umirobot_edu.maths import description

from . import drawing, scene
from .drawing import ROOT

__all__ = ["GripperPart", "GripperMounting", "hinge_transform"]

ARM = f"{ROOT}/arm"
FLANGE = f"{ARM}/f5"


def hinge_transform(point, axis, angle: float) -> np.ndarray:
    """The 4x4 rotation by ``angle`` (rad, right-handed) about the line through ``point`` along ``axis``."""
    k = np.asarray(axis, dtype=float)
    k = k / np.linalg.norm(k)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    R = np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)  # Rodrigues
    p = np.asarray(point, dtype=float)
    return scene.transform(R, p - R @ p)


def _as_transform(value, what: str) -> np.ndarray:
    T = np.eye(4) if value is None else np.asarray(value, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"{what} must be a finite 4x4 matrix (the mesh's pose in the flange frame), got shape {T.shape}")
    return T


@dataclass(frozen=True, eq=False)  # compared by identity: it holds arrays and bytes
class GripperPart:
    """One part of a gripper: an STL mesh in the flange frame, fixed or turning with servo 5.

    Parameters
    ----------
    stl : str, Path or bytes
        The STL file (binary or ASCII) or its contents.
    transform : (4, 4) array_like, optional
        The mesh's pose in the flange frame when servo 5 is at ``drawn_at_rad`` (identity by default).
    scale : float
        Multiplies the mesh's coordinates: 0.001 for a model drawn in millimetres.
    hinge_axis : (3,) array_like, optional
        The hinge's direction in the flange frame; ``None``: the part is fixed (a palm, a fixed jaw).
    hinge_point : (3,) array_like
        A point of the hinge axis in the flange frame, metres.
    turn_per_rad : float
        How far the part turns about its hinge per radian of servo 5 (the linkage's ratio;
        negative turns it the other way, as the second finger of a geared pair).
    drawn_at_rad : float
        Servo 5's angle at which the mesh is drawn as given (e.g. +pi/2 if drawn fully open).
    color : int
        The colour, 0xRRGGBB.
    """

    stl: object
    transform: object = None
    scale: float = 1.0
    hinge_axis: object = None
    hinge_point: object = (0.0, 0.0, 0.0)
    turn_per_rad: float = 1.0
    drawn_at_rad: float = 0.0
    color: int = 0x9E9E9E
    data: bytes = field(init=False, repr=False)
    pose_at_drawn: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "data", scene.gripper_stl(self.stl, self.scale))  # an STL, a few cm across
        T = _as_transform(self.transform, "transform") @ np.diag([self.scale, self.scale, self.scale, 1.0])
        object.__setattr__(self, "pose_at_drawn", T)
        if self.hinge_axis is not None:
            axis = np.asarray(self.hinge_axis, dtype=float)
            point = np.asarray(self.hinge_point, dtype=float)
            if axis.shape != (3,) or not np.all(np.isfinite(axis)) or np.linalg.norm(axis) < 1e-12:
                raise ValueError(f"hinge_axis must be a non-zero direction (3,) in the flange frame, got {self.hinge_axis!r}")
            if point.shape != (3,) or not np.all(np.isfinite(point)):
                raise ValueError(f"hinge_point must be a point (3,) in the flange frame, metres, got {self.hinge_point!r}")
        for name in ("turn_per_rad", "drawn_at_rad"):
            if not math.isfinite(float(getattr(self, name))):
                raise ValueError(f"{name} must be a finite number, got {getattr(self, name)!r}")

    @property
    def moves(self) -> bool:
        return self.hinge_axis is not None and self.turn_per_rad != 0

    def angle(self, gripper: float) -> float:
        """The part's rotation about its hinge (rad) at servo 5's angle ``gripper``."""
        return float(self.turn_per_rad) * (float(gripper) - float(self.drawn_at_rad)) if self.moves else 0.0

    def pose(self, gripper: float) -> np.ndarray:
        """The mesh's 4x4 pose in the flange frame (scale included) at servo 5's angle ``gripper``."""
        if not self.moves:
            return self.pose_at_drawn
        return hinge_transform(self.hinge_point, self.hinge_axis, self.angle(gripper)) @ self.pose_at_drawn


class GripperMounting:
    """Attaching a student's gripper to the flange: rigid (:meth:`attach_gripper_stl`) or in parts."""

    def _init_gripper(self) -> None:
        self._stl_count = 0
        self._moving_parts: dict[str, GripperPart] = {}  # sub-path under f5 -> the part servo 5 turns
        self.grasp_point_in_flange = np.array(description.GRASP_POINT_IN_FLANGE_M, dtype=float)

    def _hide_default_gripper(self) -> list:
        hidden = [part.name for part in self.model.gripper_parts() if not part.name.startswith("j5_")]
        return [drawing.set_property(f"{FLANGE}/{name}", "visible", False) for name in hidden + ["finger_l", "finger_r"]]

    def attach_gripper_stl(self, path_or_bytes, transform=None, scale: float = 1.0, color: int = 0x9E9E9E,
                           hide_default_gripper: bool = True) -> str:
        """Attach a rigid gripper from an STL file to q4's frame (frame 5, the flange).

        Parameters
        ----------
        path_or_bytes : str, Path or bytes
            The STL file (binary or ASCII) or its contents.
        transform : (4, 4) array_like, optional
            The mesh's pose in the flange frame (identity by default).
        scale : float
            Multiplies the mesh's coordinates: 0.001 for a model drawn in millimetres.
        hide_default_gripper : bool
            Hide the built-in two-finger gripper.

        Returns
        -------
        str
            The mesh's meshcat path. For jaws that open with servo 5 use :meth:`attach_gripper`.
        """
        self._check_open()
        part = GripperPart(path_or_bytes, transform=transform, scale=scale, color=color)
        return self._attach_parts([part], hide_default_gripper)[0]

    def attach_gripper(self, parts, grasp_point=None, hide_default_gripper: bool = True) -> list[str]:
        """Attach a gripper given as its parts; servo 5 turns the moving ones (see :class:`GripperPart`).

        Parameters
        ----------
        parts : sequence of GripperPart
            E.g. a fixed palm and jaw and one moving finger, or a palm and two fingers.
        grasp_point : (3,) array_like, optional
            The point between the fingers, in the flange frame (m), where an object is
            held (:meth:`~umirobot_edu.viz.grasping.Grasping.grasp_state`); default
            ``umirobot_edu.maths.description.GRASP_POINT_IN_FLANGE_M``.
        hide_default_gripper : bool
            Hide the built-in two-finger gripper.

        Returns
        -------
        list of str
            The parts' meshcat paths, in order.
        """
        self._check_open()
        parts = list(parts)
        if not parts or not all(isinstance(p, GripperPart) for p in parts):
            raise TypeError("attach_gripper needs a non-empty list of GripperPart (an STL each, with its hinge)")
        if grasp_point is not None:
            point = np.asarray(grasp_point, dtype=float)
            if point.shape != (3,) or not np.all(np.isfinite(point)):
                raise ValueError(f"grasp_point must be a point (3,) in the flange frame, metres, got {grasp_point!r}")
            self.grasp_point_in_flange = point
        return self._attach_parts(parts, hide_default_gripper)

    def _attach_parts(self, parts: list[GripperPart], hide_default_gripper: bool) -> list[str]:
        cmds, paths = [], []
        with self._lock:
            for part in parts:
                self._stl_count += 1
                sub = f"stl_{self._stl_count}"
                geometry = drawing.g.StlMeshGeometry.from_stream(io.BytesIO(part.data))
                cmds += [drawing.set_object(f"{FLANGE}/{sub}", drawing.mesh(geometry, part.color)),
                         drawing.set_transform(f"{FLANGE}/{sub}", part.pose(self._gripper))]
                if part.moves:
                    self._moving_parts[sub] = part
                paths.append(f"{FLANGE}/{sub}")
            if hide_default_gripper:
                cmds += self._hide_default_gripper()
        self._send(cmds)  # outside the lock: sending waits for the frame being delivered, which takes the lock
        return paths

    def _gripper_part_transforms(self, gripper: float) -> list[tuple[str, np.ndarray]]:
        """(path, pose) of the moving parts at servo 5's angle ``gripper`` (none for a rigid gripper)."""
        return [(f"{FLANGE}/{sub}", part.pose(gripper)) for sub, part in self._moving_parts.items()]

    def gripper_part_poses(self, gripper: float) -> dict[str, np.ndarray]:
        """Sub-path under the flange -> 4x4 pose of every moving part at ``gripper`` (for animations)."""
        return {sub: part.pose(gripper) for sub, part in self._moving_parts.items()}

