"""Geometry of the UMIRobot and of the challenge scene, for :mod:`umirobot_edu.viz.viewer`.

Nothing here talks to a server: the functions return meshcat geometries and
4x4 transforms that :class:`~umirobot_edu.viz.viewer.Viewer` sends.

The arm is described at the home configuration ``q = 0`` in the base frame
(x forward, z up), with its sizes taken from the DH table (shoulder height
``d1``, upper arm ``a2``, forearm ``d4``) and the real servo bodies. Each part
belongs to one DH frame ``i`` and is stored as its pose in that frame::

    offset_i = F_i(0)^-1  T_part(0)

so that at any configuration the part is drawn at ``F_i(q) offset_i``.

Home axes (the code's DH table): J1 about +z at the base, J2 (shoulder) about
+y at height d1, J3 (elbow) about -y at height d1 + a2, J4 (forearm roll)
about +x through the elbow, J5 (wrist, q4) about -y at the flange, d4 ahead of
the elbow. The gripper hangs off frame 5 (the frame q4 turns).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import warnings

import numpy as np

from umirobot_edu.maths import description

with warnings.catch_warnings():  # meshcat imports zmq.eventloop.ioloop, deprecated in pyzmq 17+
    warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat.geometry as g

# the robot's facts (servo bodies, table, fingers) live in the maths layer; colours are the drawing's
MG996R, SG90 = description.MG996R, description.SG90
BOSS_H, HORN_H = description.SERVO_BOSS_HEIGHT_M, description.SERVO_HORN_THICKNESS_M
BASE_PLATE_H = description.BASE_PLATE_HEIGHT_M
TABLE_TOP_Z = description.TABLE_TOP_Z_M
FINGER_SIZE = description.FINGER_SIZE_M
GRIPPER_MAX_OPENING = description.GRIPPER_MAX_OPENING_M

SERVO_COLORS = {"MG996R": 0x1C1C1C, "SG90": 0x2457C9}
PRINTED = 0xF08A24   # the 3D-printed parts
HORN = 0xF2F2F2
BASE_PLATE = 0x3A3A3A


@dataclass(frozen=True)
class Part:
    """One rigid piece of the arm: a geometry with a colour, fixed in DH frame ``frame``."""

    name: str
    frame: int
    geometry: g.Geometry
    color: int
    offset: np.ndarray  # (4, 4) pose in that frame


def transform(R=None, p=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The homogeneous transform ``[[R, p], [0, 1]]``."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    T[:3, 3] = p
    return T


def target_transform(target: np.ndarray) -> np.ndarray:
    """The 4x4 pose of a ghost target: a 4x4 transform, ``[tx, ty, tz, w, x, y, z]`` or a position (3,)."""
    if target.shape == (7,):
        from umirobot_edu.maths.quaternion import to_rotation_matrix

        return transform(to_rotation_matrix(target[3:] / np.linalg.norm(target[3:])), target[:3])
    if target.shape == (4, 4):
        return target
    if target.shape == (3,):
        return transform(p=target)
    raise ValueError(
        "set_target_ghost needs 5 joint angles, a Pose, a 4x4 transform, [tx,ty,tz,w,x,y,z] "
        f"or a position (3,); got shape {target.shape}"
    )


def frame_from_axes(x_axis, z_axis) -> np.ndarray:
    """The rotation with columns x, y = z cross x, z (x and z orthonormal)."""
    x, z = np.asarray(x_axis, float), np.asarray(z_axis, float)
    return np.column_stack([x, np.cross(z, x), z])


def y_along(axis, ref) -> np.ndarray:
    """A rotation whose local y is ``axis`` (meshcat cylinders lie along y)."""
    y = np.asarray(axis, float)
    x = np.asarray(ref, float)
    return np.column_stack([x, y, np.cross(x, y)])


def finger_opening(gripper: float) -> float:
    """Distance between the fingers for servo 5's angle (radians).

    A linear map: -pi/2 closes the fingers, +pi/2 opens them fully,
    ``w = w_max (g + pi/2) / pi`` clipped to ``[0, w_max]``.
    """
    limit = description.GRIPPER_LIMIT_RAD
    return float(np.clip(GRIPPER_MAX_OPENING * (gripper + limit) / (2 * limit), 0.0, GRIPPER_MAX_OPENING))


class ArmModel:
    """The parts of one UMIRobot drawing and the home frames they are expressed in.

    Parameters
    ----------
    robot : SerialManipulator
        A five-joint arm with ``robot.dh`` (d, a) and ``robot.frames(q)``.
    """

    def __init__(self, robot):
        self.robot = robot
        self.home = np.asarray(robot.frames(np.zeros(robot.n)))
        if self.home.shape != (6, 4, 4):
            raise ValueError(f"the viewer draws 5-joint arms (frames of shape (6, 4, 4)), got {self.home.shape}")
        d, a = robot.dh.d, robot.dh.a
        self.h1, self.a2, self.d4 = float(d[0]), float(a[1]), float(d[3])
        self._inv_home = [np.linalg.inv(F) for F in self.home]
        self.parts: list[Part] = []
        self._build()
        zE = self.h1 + self.a2
        # fingers: slide along world y at home, in front of the palm
        x_f = self.d4 + description.PALM_TO_FINGERS_M + FINGER_SIZE[0] / 2
        inv5 = self._inv_home[5]
        self._finger_base = inv5 @ transform(p=(x_f, 0.0, zE))
        self._finger_dir = inv5[:3, :3] @ np.array([0.0, 1.0, 0.0])

    # -- helpers -----------------------------------------------------------------
    def _add(self, name, frame, geometry, color, T_world):
        self.parts.append(Part(name, frame, geometry, color, self._inv_home[frame] @ T_world))

    def _box(self, name, frame, size, center, color=PRINTED, R=None):
        self._add(name, frame, g.Box(list(size)), color, transform(R, center))

    def _servo(self, name, spec, shaft_point, shaft_dir, length_dir, body_frame, horn_frame):
        """A servo body (with tabs and shaft boss) in ``body_frame``, its horn in ``horn_frame``.

        ``shaft_point`` is the centre of the body's top face, ``shaft_dir`` points
        out of it along the output shaft, ``length_dir`` from the shaft towards
        the far end of the body.
        """
        s, n, ell = np.asarray(shaft_point, float), np.asarray(shaft_dir, float), np.asarray(length_dir, float)
        R = frame_from_axes(ell, n)  # box axes: length along ell, height along the shaft
        along = ell * (spec.length_m / 2 - spec.shaft_from_end_m)
        color = SERVO_COLORS[spec.name]
        self._add(f"{name}_body", body_frame, g.Box([spec.length_m, spec.width_m, spec.height_m]), color,
                  transform(R, s - n * spec.height_m / 2 + along))
        self._add(f"{name}_tabs", body_frame, g.Box([spec.tab_length_m, spec.width_m, 0.0025]), color,
                  transform(R, s - n * spec.tab_below_top_m + along))
        self._add(f"{name}_boss", body_frame, g.Cylinder(BOSS_H, spec.boss_radius_m), color,
                  transform(y_along(n, ell), s + n * BOSS_H / 2))
        self._add(f"{name}_horn", horn_frame, g.Cylinder(HORN_H, spec.horn_radius_m), HORN,
                  transform(y_along(n, ell), s + n * (BOSS_H + HORN_H / 2)))

    # -- the arm, link by link ---------------------------------------------------------
    def _build(self) -> None:
        h1, a2, d4 = self.h1, self.a2, self.d4
        zE = h1 + a2
        X, Y, Z = np.eye(3)
        mg, sg = MG996R, SG90
        # frame 0: base plate and the base servo, shaft up at the origin
        self._box("base_plate", 0, (0.12, 0.09, BASE_PLATE_H), (-0.012, 0, -mg.height_m - BASE_PLATE_H / 2), BASE_PLATE)
        self._servo("j1", mg, (0, 0, 0), Z, -X, 0, 1)
        # frame 1: turntable and the shoulder servo, shaft along +y
        top = BOSS_H + HORN_H
        self._add("turntable", 1, g.Cylinder(0.004, 0.032), PRINTED, transform(y_along(Z, X), (0, 0, top + 0.002)))
        gap = max(h1 - mg.width_m / 2 - (top + 0.004), 0.001)
        self._box("shoulder_block", 1, (mg.length_m, mg.height_m, gap),
                  (-(mg.length_m / 2 - mg.shaft_from_end_m), 0, top + 0.004 + gap / 2))
        self._servo("j2", mg, (0, mg.height_m / 2, h1), Y, -X, 1, 2)
        # frame 2: the upper arm's side plates and the elbow servo, shaft along -y
        for side in (+1, -1):
            self._box(f"upper_plate_{'l' if side > 0 else 'r'}", 2, (0.024, 0.003, a2 + 0.024),
                      (0, side * 0.0295, h1 + a2 / 2))
        self._servo("j3", mg, (0, -mg.height_m / 2, zE), -Y, -Z, 2, 3)
        # frame 3: forearm bracket round the elbow, holding the roll servo (shaft +x)
        for side in (+1, -1):
            self._box(f"forearm_plate_{'l' if side > 0 else 'r'}", 3, (0.052, 0.003, 0.024),
                      (0.014, side * 0.0335, zE))
        self._box("forearm_cross", 3, (0.003, 0.070, 0.030), (0.0415, 0, zE))
        self._servo("j4", mg, (0.043 + mg.height_m, 0, zE), X, Z, 3, 4)
        # frame 4: the rolling forearm bar and the wrist servo (SG90, shaft -y) at the flange
        x0 = 0.043 + mg.height_m + top
        x1 = d4 - (sg.length_m - sg.shaft_from_end_m) - 0.003
        if x1 > x0:
            self._box("forearm_bar", 4, (x1 - x0, 0.018, 0.014), ((x0 + x1) / 2, 0, zE))
        self._box("wrist_plate", 4, (0.003, 0.034, 0.024), (x1 + 0.0015, 0, zE))
        self._servo("j5", sg, (d4, -sg.height_m / 2, zE), -Y, -X, 4, 5)
        # frame 5: the gripper: bracket on the wrist horn, palm, gripper servo (SG90)
        y_b = -(sg.height_m / 2 + top + 0.0015)
        self._box("gripper_bracket", 5, (0.042, 0.003, 0.016), (d4 + 0.013, y_b, zE))
        self._box("palm", 5, (0.004, 0.050, 0.026), (d4 + 0.034, 0, zE))
        self._servo("grip", sg, (d4 + 0.022, 0.0, zE + 0.008 + sg.height_m), Z, -X, 5, 5)

    # -- per-configuration ----------------------------------------------------------------
    def finger_transforms(self, gripper: float) -> tuple[np.ndarray, np.ndarray]:
        """Poses of the two fingers in frame 5 for servo 5's angle ``gripper``."""
        half = finger_opening(gripper) / 2 + FINGER_SIZE[1] / 2
        left, right = self._finger_base.copy(), self._finger_base.copy()
        left[:3, 3] += self._finger_dir * half
        right[:3, 3] -= self._finger_dir * half
        return left, right

    def gripper_parts(self) -> list[Part]:
        """The parts fixed in frame 5 (the default gripper and the wrist horn)."""
        return [p for p in self.parts if p.frame == 5]


# -- the challenge scene --------------------------------------------------------------------
TABLE_COLOR = 0xC9A36B
SPONGE_COLOR = 0xF2CF63
CREAM_COLOR = 0xFFF7EA
TOMATO_COLOR = 0xD7261B
STEM_COLOR = 0x2E8B2E
BOX_COLORS = (0x3B7DD8, 0x4CAF50, 0xE53935, 0xFDD835, 0x8E24AA, 0x00ACC1)
#: the viewer's default cake slice: length (tip to back), width (of the back), height, metres
CAKE_SLICE_SIZE = (0.07, 0.05, 0.035)
#: the viewer's default cherry tomato radius, metres
TOMATO_RADIUS = 0.0125


def as_position(position, z_default: float = TABLE_TOP_Z) -> np.ndarray:
    """(x, y) on the table or (x, y, z), metres in the base frame."""
    p = np.asarray(position, dtype=float).ravel()
    if p.shape == (2,):
        p = np.append(p, z_default)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"a position must be (x, y) on the table or (x, y, z) in metres, got {position!r}")
    return p


def prism(triangle_xy, height: float) -> g.TriangularMeshGeometry:
    """A right prism over a 2-D triangle, from z = 0 to z = ``height``."""
    tri = np.asarray(triangle_xy, dtype=float).reshape(3, 2)
    (ax, ay), (bx, by) = tri[1] - tri[0], tri[2] - tri[0]
    if ax * by - ay * bx < 0:  # make it counter-clockwise seen from above
        tri = tri[[0, 2, 1]]
    v = np.vstack([np.column_stack([tri, np.zeros(3)]), np.column_stack([tri, np.full(3, height)])])
    faces = [[0, 2, 1], [3, 4, 5]]
    for i in range(3):
        j = (i + 1) % 3
        faces += [[i, j, j + 3], [i, j + 3, i + 3]]
    return g.TriangularMeshGeometry(v, np.array(faces))


def cake_slice_geometry(length: float, width: float, height: float, cream: float):
    """The sponge and its cream top: a slice with its tip at -x, centred on the centroid."""
    tri = np.array([[-2 * length / 3, 0.0], [length / 3, width / 2], [length / 3, -width / 2]])
    return prism(tri, height - cream), prism(tri, cream)


# -- STL files ------------------------------------------------------------------------------
_ASCII_VERTEX = re.compile(rb"vertex\s+(\S+)\s+(\S+)\s+(\S+)")


def stl_bounds(data: bytes) -> tuple[int, np.ndarray, np.ndarray]:
    """Check that ``data`` is an STL file; return (triangles, min corner, max corner).

    Binary STL: an 80-byte header, a little-endian uint32 triangle count n,
    then n records of 50 bytes (normal, three vertices as float32, 2 bytes).
    ASCII STL: ``solid`` ... ``facet normal`` / ``vertex x y z`` lines.

    Raises
    ------
    ValueError
        If the bytes are neither, or hold no triangle.
    """
    if len(data) >= 84:
        n = int.from_bytes(data[80:84], "little")
        if n > 0 and len(data) >= 84 + 50 * n and len(data) - (84 + 50 * n) < 50:
            rec = np.frombuffer(data, dtype=np.uint8, count=50 * n, offset=84).reshape(n, 50)
            verts = rec[:, 12:48].copy().view("<f4").reshape(-1, 3).astype(float)
            if np.all(np.isfinite(verts)):
                return n, verts.min(axis=0), verts.max(axis=0)
    head = data[:512].lstrip().lower()
    if head.startswith(b"solid"):
        found = _ASCII_VERTEX.findall(data)
        try:
            verts = np.array(found, dtype=float).reshape(-1, 3)
        except ValueError:
            verts = np.zeros((0, 3))
        if len(verts) >= 3 and len(verts) % 3 == 0 and np.all(np.isfinite(verts)):
            return len(verts) // 3, verts.min(axis=0), verts.max(axis=0)
        raise ValueError("this looks like an ASCII STL ('solid ...') but holds no complete 'vertex x y z' triangles")
    raise ValueError(
        f"not an STL file ({len(data)} bytes): expected a binary STL (80-byte header, triangle count, "
        "50 bytes per triangle) or an ASCII STL starting with 'solid'"
    )


def gripper_stl(path_or_bytes, scale: float = 1.0) -> bytes:
    """The bytes of a gripper's STL file, checked: an STL, and a few cm across after ``scale``.

    Raises
    ------
    FileNotFoundError
        If a path is given and no file is there.
    ValueError
        If it is not an STL, ``scale`` is not a positive number, or the mesh
        is over 1 m across (drawn in millimetres: pass ``scale=0.001``).
    """
    if isinstance(path_or_bytes, (bytes, bytearray, memoryview)):
        data = bytes(path_or_bytes)
    else:
        p = Path(path_or_bytes)
        if not p.is_file():
            raise FileNotFoundError(f"no STL file at {str(p)!r}")
        data = p.read_bytes()
    _, lo, hi = stl_bounds(data)
    if not (scale > 0 and math.isfinite(scale)):
        raise ValueError(f"scale must be a positive number, got {scale}")
    extent = float(np.max(hi - lo)) * scale
    if extent > 1.0:
        raise ValueError(
            f"the STL mesh is {extent:.1f} m across after scale={scale}; a gripper is a few cm. "
            "If it was drawn in millimetres pass scale=0.001"
        )
    return data
