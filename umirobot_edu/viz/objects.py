"""The challenge scene's objects in a viewer: a table, cake slices, cherry tomatoes, boxes.

:class:`SceneObjects` is the part of :class:`~umirobot_edu.viz.viewer.Viewer`
that places named objects under ``/meshcat/umirobot/scene``; the shapes come
from :mod:`umirobot_edu.viz.drawing`, the sizes and colours from
:mod:`umirobot_edu.viz.scene`. A class using it provides ``_send(commands)`` (to its
:class:`~umirobot_edu.viz.sink.CommandSink`, after the pending frame) and ``_check_open()``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import drawing, scene
from .drawing import ROOT


@dataclass
class Placed:
    """Where a scene object is and what it occupies, for grasping and putting down.

    ``T`` is its pose (its origin is the middle of its bottom), ``center_z`` the
    height of its grasp centre above the bottom, ``height`` its height,
    ``footprint`` ``("circle", r)`` or ``("rect", half_x, half_y)`` around its origin
    (what another object put down on it may rest on).
    """

    T: np.ndarray
    center_z: float
    height: float
    footprint: tuple
    graspable: bool = True

    @property
    def center(self) -> np.ndarray:
        return (self.T @ np.array([0.0, 0.0, self.center_z, 1.0]))[:3]

    @property
    def top_z(self) -> float:
        return float(self.T[2, 3] + self.height)

    def covers(self, xy) -> bool:
        d = np.asarray(xy, dtype=float)[:2] - self.T[:2, 3]
        if self.footprint[0] == "circle":
            return bool(np.hypot(*d) <= self.footprint[1])
        return bool(abs(d[0]) <= self.footprint[1] and abs(d[1]) <= self.footprint[2])


class SceneObjects:
    """Named scene objects; ``add_...`` return the name, :meth:`remove` takes it."""

    def _init_objects(self) -> None:
        self._objects: dict[str, str] = {}
        self._placed: dict[str, Placed] = {}
        self._boxes: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._counters: dict[str, int] = {}

    def _name(self, kind: str, name: str | None) -> str:
        if name is None:
            self._counters[kind] = self._counters.get(kind, 0) + 1
            name = f"{kind}_{self._counters[kind]}"
        if not name.replace("_", "").isalnum():
            raise ValueError(f"object names may hold letters, digits and '_', got {name!r}")
        return name

    def _add_object(self, name: str, parts: list, T: np.ndarray, placed: Placed | None = None) -> str:
        self._check_open()
        path = f"{ROOT}/scene/{name}"
        self._send(drawing.object_commands(path, parts, T))
        self._objects[name] = path
        self._placed[name] = placed if placed is not None else Placed(T, 0.0, 0.0, ("circle", 0.0), False)
        return name

    @staticmethod
    def _yaw(position: np.ndarray, yaw: float) -> np.ndarray:
        c, s = math.cos(yaw), math.sin(yaw)
        return scene.transform(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]), position)

    def add_table(self, size=(0.6, 0.5), center=(0.15, 0.0), thickness: float = 0.02, name: str = "table") -> str:
        """A table whose top is level with the bottom of the robot's base (z = TABLE_TOP_Z)."""
        sx, sy = (float(v) for v in size)
        if not (sx > 0 and sy > 0 and thickness > 0):
            raise ValueError(f"table size and thickness must be positive, got size={size}, thickness={thickness}")
        cx, cy = (float(v) for v in center)
        T = scene.transform(p=(cx, cy, scene.TABLE_TOP_Z - thickness / 2))
        placed = Placed(T, 0.0, thickness / 2, ("rect", sx / 2, sy / 2), graspable=False)
        return self._add_object(self._name("table", name), drawing.table_parts((sx, sy), thickness), T, placed)

    def add_cake_slice(self, position, yaw: float = 0.0, length: float = scene.CAKE_SLICE_SIZE[0],
                       width: float = scene.CAKE_SLICE_SIZE[1], height: float = scene.CAKE_SLICE_SIZE[2],
                       name: str | None = None) -> str:
        """A triangular sponge "cake slice" with a cream top; ``position`` is its bottom's centroid."""
        if min(length, width, height) <= 0:
            raise ValueError(f"cake slice sizes must be positive, got {length}, {width}, {height}")
        parts = drawing.cake_slice_parts(length, width, height)
        T = self._yaw(scene.as_position(position), yaw)
        # the centroid sits length/3 from the back and 2 length/3 from the tip: a circle it surely covers
        placed = Placed(T, height / 2, height, ("circle", min(length / 3, width / 2)))
        return self._add_object(self._name("cake_slice", name), parts, T, placed)

    def add_cherry_tomato(self, position, radius: float = scene.TOMATO_RADIUS, name: str | None = None) -> str:
        """A cherry tomato resting with its bottom at ``position``."""
        if radius <= 0:
            raise ValueError(f"the tomato's radius must be positive, got {radius}")
        T = scene.transform(p=scene.as_position(position))
        return self._add_object(self._name("cherry_tomato", name), drawing.cherry_tomato_parts(radius), T,
                                Placed(T, radius, 2 * radius, ("circle", radius)))

    def add_box(self, position=None, size=0.03, color: int | None = None, on: str | None = None,
                name: str | None = None) -> str:
        """A box with its bottom centre at ``position``; ``on="box_1"`` stacks it on that box."""
        dims = np.broadcast_to(np.asarray(size, dtype=float), (3,)).copy()
        if not np.all(dims > 0):
            raise ValueError(f"box size must be positive (one edge or (x, y, z) in metres), got {size!r}")
        if on is not None:
            if on not in self._boxes:
                raise ValueError(f"no box named {on!r} to stack on; boxes: {sorted(self._boxes)}")
            below_pos, below_dims = self._boxes[on]
            xy = below_pos[:2] if position is None else np.asarray(position, float).ravel()[:2]
            pos = np.array([xy[0], xy[1], below_pos[2] + below_dims[2]])
        elif position is None:
            raise ValueError("add_box needs a position (x, y) or (x, y, z), or on=<name of a box>")
        else:
            pos = scene.as_position(position)
        if color is None:
            color = scene.BOX_COLORS[self._counters.get("box", 0) % len(scene.BOX_COLORS)]
        T = scene.transform(p=pos)
        placed = Placed(T, dims[2] / 2, float(dims[2]), ("rect", dims[0] / 2, dims[1] / 2))
        name = self._add_object(self._name("box", name), drawing.box_parts(dims, color), T, placed)
        self._boxes[name] = (pos, dims)
        return name

    def remove(self, name: str) -> None:
        """Remove one scene object by the name an ``add_...`` call returned."""
        self._check_open()
        if name not in self._objects:
            raise ValueError(f"no scene object named {name!r}; objects: {sorted(self._objects)}")
        self._send([drawing.delete(self._objects.pop(name))])
        self._boxes.pop(name, None)
        self._placed.pop(name, None)
        self._forget_held(name)

    def _forget_held(self, name: str) -> None:
        """Hook for grasping: ``name`` is gone."""

    def object_pose(self, name: str) -> np.ndarray:
        """The 4x4 pose of a scene object (its origin is the middle of its bottom), where the viewer drew it last."""
        if name not in self._placed:
            raise ValueError(f"no scene object named {name!r}; objects: {sorted(self._objects)}")
        return self._placed[name].T.copy()

    def object_position(self, name: str) -> np.ndarray:
        """Where a scene object stands: the middle of its bottom (x, y, z), metres in the base frame."""
        return self.object_pose(name)[:3, 3]

    @property
    def objects(self) -> list[str]:
        return sorted(self._objects)
