"""The UMIRobot: its two DH tables and the fast closed-form kinematics generated for them.

Two tables, both standard DH (``docs/robot-facts.md``):

- :data:`UMIROBOT_DH`, the original working control code's table, the default;
- :data:`UMIROBOT_PAPER_DH`, the table as printed in the paper. It differs in two
  cells: ``d1 = 0.00245`` m (a dropped zero, a slip: the base is 22 mm too low) and
  ``alpha5 = pi/2`` (another tool frame, not a slip: its z is the direction the
  gripper points, the working code's -y of frame 5). Lecture 08 uses the
  difference as a lesson in checking a model against the robot.

For these tables :class:`UMIRobot` evaluates straight-line float code that
:mod:`umirobot_edu.maths.codegen` generated once with sympy (``_generated.py``);
the maths is the general path's of :mod:`umirobot_edu.maths.dh`, to 1e-12.
"""
from __future__ import annotations

import math
import struct

import numpy as np

from . import _generated as gen
from .description import JOINT_LIMIT_RAD, JOINT_SERVOS, Q_MAX_RAD, Q_MIN_RAD
from .dh import DHTable, Pose, SerialManipulator

__all__ = ["UMIRobot", "UMIROBOT_DH", "UMIROBOT_PAPER_DH"]

_HALF_PI = math.pi / 2  # a DH angle (a quarter turn), not the joint limit

#: The original working control code's table (the default; docs/robot-facts.md).
UMIROBOT_DH = DHTable(
    theta=(0.0, -_HALF_PI, 0.0, 0.0, 0.0),
    d=(0.0245, 0.0, 0.0, 0.16519, 0.0),
    a=(0.0, 0.0813, 0.0, 0.0, 0.0),
    alpha=(-_HALF_PI, math.pi, _HALF_PI, -_HALF_PI, 0.0),
    q_min=Q_MIN_RAD,
    q_max=Q_MAX_RAD,
    name="umirobot",
)

#: The table as printed in the paper: d1 = 0.00245 m (a dropped zero), alpha5 = pi/2.
UMIROBOT_PAPER_DH = DHTable(
    theta=UMIROBOT_DH.theta,
    d=(0.00245, 0.0, 0.0, 0.16519, 0.0),
    a=UMIROBOT_DH.a,
    alpha=(-_HALF_PI, math.pi, _HALF_PI, -_HALF_PI, _HALF_PI),
    q_min=Q_MIN_RAD,
    q_max=Q_MAX_RAD,
    name="umirobot-paper",
)

# The generated functions return plain floats in the order gen.* names. One struct pack
# into a fresh buffer, and t, r, J_t, J_r as arrays over separate parts of that buffer,
# is the cheapest way from them to numpy (about half the time of np.array(tuple) and views).
_PACK_FK = struct.Struct(f"{gen.FK_SIZE}d").pack
_PACK_FK_JACOBIANS = struct.Struct(f"{gen.FK_JACOBIANS_SIZE}d").pack
_FLOAT = np.dtype(float)


def _layout(part: slice, shape: tuple[int, ...]) -> tuple[tuple[int, ...], int]:
    """(shape, byte offset) of one result in the packed buffer."""
    if part.stop - part.start != math.prod(shape):
        raise ValueError(f"generated layout mismatch: {part} cannot hold {shape}")  # a stale _generated.py
    return shape, part.start * _FLOAT.itemsize


_T_SHAPE, _T_AT = _layout(gen.TRANSLATION, (3,))
_R_SHAPE, _R_AT = _layout(gen.ROTATION, (4,))
_J_SHAPE, _JT_AT = _layout(gen.TRANSLATION_JACOBIAN, gen.JACOBIAN_SHAPE)
_, _JR_AT = _layout(gen.ROTATION_JACOBIAN, gen.JACOBIAN_SHAPE)
_BATCH_CHUNK = 4096  # rows per call of the batched code: its ~100 temporaries stay in cache


class UMIRobot(SerialManipulator):
    """The UMIRobot: 5 revolute joints, each limited to +/- ``JOINT_LIMIT_RAD`` (pi/2).

    ``UMIRobot()`` uses the original control code's DH table, ``UMIRobot.paper()``
    the table printed in the paper. For these tables forward kinematics and the
    Jacobians run closed-form code generated once with sympy
    (:mod:`umirobot_edu.maths.codegen`); other tables use the general path.
    The object holds no state besides its table: every call computes afresh.

    Examples
    --------
    At ``q = 0`` the flange is at ``(d4, 0, d1 + a2)``:

    >>> robot = UMIRobot()
    >>> pose = robot.fkine([0, 0, 0, 0, 0])
    >>> np.round(pose.translation, 4).tolist(), np.round(pose.rotation, 4).tolist()
    ([0.1652, 0.0, 0.1058], [0.5, 0.5, -0.5, 0.5])
    >>> round(float(robot.q_max[0]), 4) == round(JOINT_LIMIT_RAD, 4) == 1.5708
    True
    >>> round(float(UMIRobot.paper().fkine(np.zeros(5)).translation[2]), 4)  # 22 mm lower
    0.0837
    """

    def __init__(self, dh: DHTable = UMIROBOT_DH):
        super().__init__(dh)
        self._fast = gen.FUNCTIONS.get(dh.fingerprint()) if dh.n_joints == gen.N_JOINTS else None
        if self._fast is not None:  # bound once: the hot path skips two attribute lookups
            self._fk, self._fk_jacobians = self._fast.fk, self._fast.fk_jacobians

    @classmethod
    def paper(cls) -> "UMIRobot":
        """The paper's printed DH table (d1 = 0.00245 m, alpha5 = pi/2)."""
        return cls(UMIROBOT_PAPER_DH)

    def _floats(self, q) -> list[float]:
        """``q`` as five plain finite numbers; a cheap check on the hot path, the full one on failure."""
        try:
            if type(q) is np.ndarray:
                values = q.tolist()  # a (5,) array gives five floats; any other shape fails below
            elif isinstance(q, (list, tuple)):
                values = [float(v) for v in q]
            else:
                values = None
            # one check for all five: inf and NaN propagate through the sum
            if values is not None and len(values) == 5 and math.isfinite(sum(values)):
                return values
        except (TypeError, ValueError):
            pass
        # the full check raises with a message saying what was wrong; if it passes
        # (huge values whose sum overflows), it gives the floats
        return self._check(q, allow_batch=False).tolist()

    def fkine(self, q) -> Pose:
        """Forward kinematics of the flange: ``t`` (m) and ``r`` ``[w, x, y, z]``.

        ``q`` (5,) gives one pose; an array (N, 5) gives a batched one (vectorised generated code).

        Examples
        --------
        >>> pose = UMIRobot().fkine([0, 0.3, 0, 0, 0])
        >>> np.round(pose.translation, 4).tolist(), np.round(pose.rotation, 4).tolist()
        ([0.1818, 0.0, 0.0534], [0.5691, 0.5691, -0.4197, 0.4197])
        >>> UMIRobot().fkine(np.zeros((3, 5))).translation.shape
        (3, 3)
        """
        if self._fast is None:
            return super().fkine(q)
        if isinstance(q, np.ndarray) and q.ndim == 2:
            return self._fkine_batch(self._check(q))
        buf = bytearray(_PACK_FK(*self._fk(*self._floats(q))))
        return Pose(np.ndarray(_T_SHAPE, _FLOAT, buf, _T_AT), np.ndarray(_R_SHAPE, _FLOAT, buf, _R_AT))

    def _fkine_batch(self, arr: np.ndarray) -> Pose:
        out = np.empty((arr.shape[0], gen.FK_SIZE))
        for start in range(0, arr.shape[0], _BATCH_CHUNK):
            self._fast.fk_batch(arr[start : start + _BATCH_CHUNK], out[start : start + _BATCH_CHUNK])
        return Pose(out[:, gen.TRANSLATION], out[:, gen.ROTATION])

    def fkine_and_jacobians(self, q) -> tuple[Pose, np.ndarray, np.ndarray]:
        """``(pose, J_t, J_r)`` at one configuration, from one evaluation of the generated code.

        ``vec4(t_dot) = J_t q_dot`` and ``vec4(r_dot) = J_r q_dot`` (4 x 5 each); the
        arrays share one fresh buffer, independent of any other call.

        Examples
        --------
        At ``q = 0`` the base joint moves the flange along +y at the forearm's reach d4:

        >>> pose, Jt, Jr = UMIRobot().fkine_and_jacobians(np.zeros(5))
        >>> (np.round(Jt[:, 0], 4) + 0.0).tolist(), Jt.shape, Jr.shape  # + 0.0: no -0.0
        ([0.0, 0.0, 0.1652, 0.0], (4, 5), (4, 5))
        >>> np.round(Jr[:, 0], 4).tolist()  # 1/2 k r
        [-0.25, 0.25, 0.25, 0.25]
        """
        if self._fast is None:
            return super().fkine_and_jacobians(q)
        buf = bytearray(_PACK_FK_JACOBIANS(*self._fk_jacobians(*self._floats(q))))
        pose = Pose(np.ndarray(_T_SHAPE, _FLOAT, buf, _T_AT), np.ndarray(_R_SHAPE, _FLOAT, buf, _R_AT))
        return pose, np.ndarray(_J_SHAPE, _FLOAT, buf, _JT_AT), np.ndarray(_J_SHAPE, _FLOAT, buf, _JR_AT)

    def to_urdf(self, name: str | None = None) -> str:
        """The arm as URDF, with each joint's servo: horn radius, stall torque, speed.

        See :func:`umirobot_edu.maths.urdf.to_urdf` (frames ``link_1 .. link_5``, ``flange``).

        Examples
        --------
        >>> import xml.etree.ElementTree as ET
        >>> root = ET.fromstring(UMIRobot().to_urdf())
        >>> root.get("name"), [j.find("limit").get("upper") for j in root.iter("joint") if j.get("type") == "revolute"]
        ('umirobot', ['1.5707963267948966', '1.5707963267948966', '1.5707963267948966', '1.5707963267948966', \
'1.5707963267948966'])
        """
        from .urdf import to_urdf

        return to_urdf(self.dh, name=name, joint_radii_m=[s.horn_radius_m for s in JOINT_SERVOS],
                       effort_nm=[s.stall_torque_nm for s in JOINT_SERVOS],
                       velocity_rad_s=[s.speed_rad_s for s in JOINT_SERVOS])
