"""The meshcat commands that draw the arm, its ghost, its trail and the stage.

Pure functions: they return lists of meshcat's public command objects
(``meshcat.commands.SetObject``, ``SetTransform``, ``SetProperty``,
``Delete``) for a :class:`~umirobot_edu.viz.sink.CommandSink` to deliver;
nothing here holds state or talks to a transport. Paths are written as
strings (``"/meshcat/umirobot/arm/f1"``) and turned into ``meshcat.path.Path``
once each (:func:`node`).
"""
from __future__ import annotations

import functools
import warnings
from typing import Iterable

import numpy as np

with warnings.catch_warnings():  # meshcat imports zmq.eventloop.ioloop, deprecated in pyzmq 17+
    warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat.geometry as g
    from meshcat.commands import Delete, SetObject, SetProperty, SetTransform
    from meshcat.path import Path as MeshcatPath

from . import scene

#: the viewer's subtree in meshcat's scene
ROOT = "/meshcat/umirobot"
GHOST_COLOR = 0x64B5F6
TRAIL_COLOR = 0xD81B60
#: trail points closer than this (m) to the last one are not added
TRAIL_MIN_STEP_M = 5e-4
AXES_LENGTH_M = 0.04
#: meshcat's orbit controls look at, and turn about, the world origin (this meshcat has no command
#: to move that target): the drawing is shifted by minus this point (m, base frame), the middle of
#: the arm's reach over the table, so the view is centred on the arm and orbits about it
VIEW_CENTRE_M = (0.06, 0.0, 0.09)
#: the camera 0.5 m from that centre, ahead-right-above (meshcat's camera frame is y-up), with a
#: 42 degree field of view: with meshcat's 75 degrees the 0.3 m arm at q = 0 spanned a fifth of the
#: view's height; now a third, and the arm stretched up or reaching the table stays in the view
#: (tests/test_viz_browser.py measures both)
CAMERA_POSITION = (0.304, 0.167, 0.360)
CAMERA_FOV_DEG = 42.0


@functools.lru_cache(maxsize=4096)
def node(path: str) -> MeshcatPath:
    """The meshcat path of ``"/a/b/c"`` (cached: the hot path reuses the same few nodes)."""
    return MeshcatPath().append(path)


def set_object(path: str, obj: g.Object) -> SetObject:
    return SetObject(obj, path=node(path))


def set_transform(path: str, T) -> SetTransform:
    return SetTransform(np.asarray(T, dtype=float), node(path))


def set_property(path: str, key: str, value) -> SetProperty:
    return SetProperty(key, value, node(path))


def delete(path: str) -> Delete:
    return Delete(node(path))


def material(color: int, opacity: float = 1.0, **extra) -> g.MeshPhongMaterial:
    return g.MeshPhongMaterial(color=color, opacity=opacity, **extra)


def mesh(geometry: g.Geometry, color: int, opacity: float = 1.0, **extra) -> g.Mesh:
    return g.Mesh(geometry, material(color, opacity, **extra))


# -- the arm ------------------------------------------------------------------------------------
def stage_commands() -> list:
    """Clear our subtree and centre it on the arm; place the camera, hide meshcat's axes, grid at the table top.

    Everything the viewer draws lives under :data:`ROOT`, whose transform
    moves :data:`VIEW_CENTRE_M` to meshcat's origin; inside it, coordinates
    are the base frame's, as ``robot.fkine`` gives them.
    """
    centre = np.asarray(VIEW_CENTRE_M, dtype=float)
    grid = np.diag([0.05, 0.05, 0.05, 1.0])  # 1 m grid of 2.5 cm cells at the table top
    grid[:3, 3] = np.array([0.0, 0.0, scene.TABLE_TOP_Z]) - centre
    camera = "/Cameras/default/rotated/<object>"
    return [
        delete(ROOT),
        set_transform(ROOT, scene.transform(p=tuple(-centre))),
        set_transform("/Cameras/default", np.eye(4)),
        set_property(camera, "position", list(CAMERA_POSITION)),
        set_property(camera, "fov", CAMERA_FOV_DEG),  # meshcat updates the projection every frame
        set_property("/Axes", "visible", False),
        set_transform("/Grid", grid),
    ]


def arm_commands(model: scene.ArmModel, prefix: str, opacity: float = 1.0, color: int | None = None) -> list:
    """Every part of the arm under ``prefix`` (``{prefix}/f{i}/{part}``), fingers included."""
    cmds = []
    for part in model.parts:
        path = f"{prefix}/f{part.frame}/{part.name}"
        cmds += [set_object(path, mesh(part.geometry, color or part.color, opacity)),
                 set_transform(path, part.offset)]
    finger = g.Box(list(scene.FINGER_SIZE))
    for side in ("finger_l", "finger_r"):
        cmds.append(set_object(f"{prefix}/f5/{side}/geom", mesh(finger, color or scene.PRINTED, opacity)))
    return cmds


def axes_commands(prefix: str, visible: bool) -> list:
    """A triad at every DH frame of the arm under ``prefix``."""
    cmds = []
    for i in range(6):
        cmds += [set_object(f"{prefix}/f{i}/axes", g.triad(AXES_LENGTH_M)),
                 set_property(f"{prefix}/f{i}/axes", "visible", bool(visible))]
    return cmds


def axes_visibility(prefix: str, visible: bool) -> list:
    return [set_property(f"{prefix}/f{i}/axes", "visible", bool(visible)) for i in range(6)]


def pose_commands(frames: np.ndarray, model: scene.ArmModel, prefix: str, gripper: float,
                  with_base: bool = True) -> list:
    """The transforms of the DH frames (``frames``: (6, 4, 4)) and the two fingers.

    ``with_base=False`` leaves out frame 0, which no joint moves: a whole-arm
    update is then the 5 moving frames and the 2 fingers.
    """
    cmds = [set_transform(f"{prefix}/f{i}", frames[i]) for i in range(0 if with_base else 1, 6)]
    left, right = model.finger_transforms(gripper)
    cmds += [set_transform(f"{prefix}/f5/finger_l", left), set_transform(f"{prefix}/f5/finger_r", right)]
    return cmds


# -- the ghost of a target pose -----------------------------------------------------------------
def ghost_pose_commands(model: scene.ArmModel, path: str, T: np.ndarray, gripper: float, marker: bool) -> list:
    """A translucent gripper with axes at flange pose ``T`` (or a small sphere when ``marker``)."""
    cmds = [delete(path)]
    if marker:
        cmds.append(set_object(f"{path}/marker", mesh(g.Sphere(0.008), GHOST_COLOR, 0.5)))
    else:
        for part in model.gripper_parts():
            cmds += [set_object(f"{path}/{part.name}", mesh(part.geometry, GHOST_COLOR, 0.3)),
                     set_transform(f"{path}/{part.name}", part.offset)]
        for side, T_f in zip(("finger_l", "finger_r"), model.finger_transforms(gripper)):
            cmds += [set_object(f"{path}/{side}", mesh(g.Box(list(scene.FINGER_SIZE)), GHOST_COLOR, 0.3)),
                     set_transform(f"{path}/{side}", T_f)]
        cmds.append(set_object(f"{path}/axes", g.triad(AXES_LENGTH_M)))
    cmds += [set_transform(path, T), set_property(path, "visible", True)]
    return cmds


# -- the flange's trail -------------------------------------------------------------------------
def trail_command(points: Iterable[np.ndarray]) -> SetObject:
    """The polyline through ``points`` (at least two), as one line object."""
    pts = np.array(list(points), dtype=np.float32).T
    line = g.Line(g.PointsGeometry(pts), g.LineBasicMaterial(color=TRAIL_COLOR, linewidth=2))
    return set_object(f"{ROOT}/trail", line)


# -- scene objects ------------------------------------------------------------------------------
def object_commands(path: str, parts: list[tuple[str, g.Object, np.ndarray]], T: np.ndarray) -> list:
    """Replace the object at ``path`` with ``parts`` (sub-path, meshcat object, offset), placed at ``T``."""
    cmds = [delete(path)]
    for sub, obj, offset in parts:
        cmds += [set_object(f"{path}/{sub}", obj), set_transform(f"{path}/{sub}", offset)]
    cmds.append(set_transform(path, T))
    return cmds


def table_parts(size_xy: tuple[float, float], thickness: float) -> list:
    box = mesh(g.Box([size_xy[0], size_xy[1], thickness]), scene.TABLE_COLOR)
    return [("top", box, np.eye(4))]


def cake_slice_parts(length: float, width: float, height: float) -> list:
    """The sponge and its cream top (at most 5 mm, a quarter of the height)."""
    cream = min(0.005, height / 4)
    sponge_geom, cream_geom = scene.cake_slice_geometry(length, width, height, cream)
    return [("sponge", mesh(sponge_geom, scene.SPONGE_COLOR, flatShading=True), np.eye(4)),
            ("cream", mesh(cream_geom, scene.CREAM_COLOR, flatShading=True),
             scene.transform(p=(0, 0, height - cream)))]


def cherry_tomato_parts(radius: float) -> list:
    stem_up = scene.y_along((0, 0, 1), (1, 0, 0))  # meshcat cylinders lie along y
    return [("fruit", mesh(g.Sphere(radius), scene.TOMATO_COLOR), scene.transform(p=(0, 0, radius))),
            ("stem", mesh(g.Cylinder(radius * 0.4, radius * 0.15), scene.STEM_COLOR),
             scene.transform(stem_up, (0, 0, 2 * radius + radius * 0.15)))]


def box_parts(dims: np.ndarray, color: int) -> list:
    """A box of edges ``dims`` with its bottom centre at the object's origin."""
    return [("box", mesh(g.Box(list(map(float, dims))), int(color)), scene.transform(p=(0, 0, dims[2] / 2)))]
