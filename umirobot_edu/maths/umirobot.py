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

Inverse kinematics in closed form (the on-demand lecture A): the flange's origin is the
wrist point, frame 4's origin, which ``q3`` and ``q4`` do not move, so ``q0, q1, q2``
follow from the position alone (:meth:`UMIRobot.wrist_ik`, every branch), and ``q3, q4``
from the gripper's approach direction (:meth:`UMIRobot.approach_ik`).
"""
from __future__ import annotations

import math

import numpy as np

from . import _generated as gen
from . import quaternion as quat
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

_BATCH_CHUNK = 4096  # rows per call of the batched code: its ~100 temporaries stay in cache
#: the shape of both tables that the closed-form inverse kinematics relies on: (theta, alpha) of rows 0..3
_IK_THETA, _IK_ALPHA = (0.0, -_HALF_PI, 0.0, 0.0), (-_HALF_PI, math.pi, _HALF_PI, -_HALF_PI)
_RIM = 1e-12  # |sin q2| this close to 1 is on the reach's rim: stretched or folded (a position error ~1e-14 m)
_LIMIT_SLACK_RAD = 1e-12  # a branch exactly on a limit (q0 = +/- pi/2 for a target at x = 0) is inside


def _wrap(angle: float) -> float:
    """``angle`` in (-pi, pi]."""
    wrapped = math.atan2(math.sin(angle), math.cos(angle))
    return math.pi if wrapped == -math.pi else wrapped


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

    @classmethod
    def paper(cls) -> "UMIRobot":
        """The paper's printed DH table (d1 = 0.00245 m, alpha5 = pi/2)."""
        return cls(UMIROBOT_PAPER_DH)

    def _generated(self, function, q) -> tuple[np.ndarray, ...]:
        """The arrays that the generated ``function`` (``pose`` or ``pose_jacobians``) gives at ``q``.

        It takes ``q`` as it is when ``q`` is a float array (5,) of finite angles, the
        usual case, and returns ``None`` for anything else: then the general check
        (:func:`~umirobot_edu.maths.dh.check_q`) converts ``q``, or raises saying what is wrong.
        """
        arrays = function(q)
        if arrays is None:
            arrays = function(self._check(q, allow_batch=False))
        return arrays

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
        t, r = self._generated(self._fast.pose, q)
        return Pose(t, r)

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
        t, r, J_t, J_r = self._generated(self._fast.pose_jacobians, q)
        return Pose(t, r), J_t, J_r

    def geometric_jacobian(self, q) -> np.ndarray:
        """The geometric Jacobian, 6 x 5: ``[t_dot; omega] = J q_dot``, from the generated ``J_t`` and ``J_r``.

        With ``r_dot = 1/2 omega r`` (lecture 07: a turn about a base-frame axis multiplies
        from the left), ``omega = 2 r_dot r*``, so ``vec4(omega) = 2 H-(r*) vec4(r_dot)``::

            J[:3] = rows x, y, z of J_t,     J[3:] = rows x, y, z of 2 H-(r*) J_r

        (the w row of ``2 H-(r*) J_r`` is ``2 r . r_dot = 0``). The general path
        (:meth:`SerialManipulator.geometric_jacobian`) builds the same matrix from the
        frames, column by column: ``[z_i x (t - p_i); z_i]``.

        Examples
        --------
        At ``q = 0`` the base turns the flange about z at the forearm's reach; the
        forearm roll q3 turns it about the forearm (along x) without moving it:

        >>> J = UMIRobot().geometric_jacobian(np.zeros(5))
        >>> (np.round(J[:, 0], 4) + 0.0).tolist(), (np.round(J[:, 3], 4) + 0.0).tolist()
        ([0.0, 0.1652, 0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0, 0.0, 0.0])
        """
        if self._fast is None:
            return super().geometric_jacobian(q)
        pose, Jt, Jr = self.fkine_and_jacobians(q)
        Jw = 2.0 * quat.hamilton_minus(quat.conjugate(pose.rotation)) @ Jr
        return np.vstack([Jt[1:], Jw[1:]])

    # -- inverse kinematics in closed form ----------------------------------------------
    def _arm_lengths(self) -> tuple[float, float, float]:
        """``(d0, a1, d3)``: shoulder height, upper arm, forearm; ValueError for a table of another shape."""
        dh = self.dh
        same = (all(abs(a - b) < 1e-12 for a, b in zip(dh.theta[:4], _IK_THETA))
                and all(abs(a - b) < 1e-12 for a, b in zip(dh.alpha[:4], _IK_ALPHA))
                and dh.a[0] == dh.a[2] == dh.a[3] == 0.0 and dh.d[1] == dh.d[2] == 0.0
                and dh.a[1] > 0 and dh.d[3] > 0 and dh.a[4] == dh.d[4] == 0.0)
        if not same:
            raise ValueError(f"the closed-form inverse kinematics needs the UMIRobot's table shape "
                             f"(UMIROBOT_DH or UMIROBOT_PAPER_DH, any lengths); {dh.name!r} differs")
        return dh.d[0], dh.a[1], dh.d[3]

    def _inside(self, q: np.ndarray, joints: slice) -> bool:
        lo, hi = self.q_min[joints] - _LIMIT_SLACK_RAD, self.q_max[joints] + _LIMIT_SLACK_RAD
        return bool(np.all((q >= lo) & (q <= hi)))

    @staticmethod
    def _point(p, name: str) -> np.ndarray:
        arr = np.asarray(p, dtype=float) if not isinstance(p, str) else np.array([])
        if arr.shape != (3,) or not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be a finite 3-vector [x, y, z] in metres (base frame), got {p!r}")
        return arr

    def wrist_ik(self, p, within_limits: bool = False) -> np.ndarray:
        """Every ``(q0, q1, q2)`` that puts the wrist point (frame 4's origin, the flange's) at ``p``.

        ``q3`` and ``q4`` turn about axes through the wrist, so three joints place it. In
        the arm's vertical plane, with reach ``r`` from the base axis and height
        ``h = z - d0`` above the shoulder, upper arm ``a1`` and forearm ``d3``::

            r = a1 sin q1 + d3 cos(q1 - q2),    h = a1 cos q1 - d3 sin(q1 - q2)

        hence (squares added) ``r^2 + h^2 = a1^2 + d3^2 + 2 a1 d3 sin q2`` and, with
        ``A = a1 + d3 sin q2``, ``B = d3 cos q2``: ``h + i r = (A + i B) e^(i q1)``::

            q0 = atan2(y, x)        (r = +sqrt(x^2 + y^2))   or  q0 + pi  (r = -sqrt(x^2 + y^2))
            q2 = asin(s)  or  pi - asin(s),   s = (r^2 + h^2 - a1^2 - d3^2) / (2 a1 d3)
            q1 = atan2(r, h) - atan2(B, A)

        Parameters
        ----------
        p : array (3,)
            The wrist point in the base frame (m).
        within_limits : bool
            Keep only the branches inside the joint limits (+/- pi/2 each).

        Returns
        -------
        array (k, 3)
            One row ``[q0, q1, q2]`` per branch, angles in (-pi, pi]: four in general (base
            turned to the target or away from it, times two elbows), two on the reach's
            boundary (the elbows coincide), **none (shape (0, 3)) when p is out of reach**,
            ``|a1 - d3| <= sqrt(r^2 + h^2) <= a1 + d3``. On the base axis (``x = y = 0``) q0 is
            arbitrary; the branches use q0 = 0 and pi.

        Raises
        ------
        ValueError
            If ``p`` is not a finite 3-vector, or the table is not of the UMIRobot's shape.

        Examples
        --------
        The wrist at ``q = (0.3, 0.5, -0.4)``, found again among the four branches, of which
        only that one is inside the limits; a point 0.3 m from the shoulder is out of reach:

        >>> robot = UMIRobot()
        >>> p = robot.fkine([0.3, 0.5, -0.4, 0.0, 0.0]).translation
        >>> branches = robot.wrist_ik(p)
        >>> branches.shape, np.round(robot.wrist_ik(p, within_limits=True), 6).tolist()
        ((4, 3), [[0.3, 0.5, -0.4]])
        >>> robot.wrist_ik([0.0, 0.0, 0.0245 + 0.3]).shape
        (0, 3)
        """
        x, y, z = self._point(p, "p")
        d0, a1, d3 = self._arm_lengths()
        rxy, h = math.hypot(x, y), z - d0
        s = (rxy * rxy + h * h - a1 * a1 - d3 * d3) / (2.0 * a1 * d3)
        if abs(s) > 1.0 + _RIM:
            return np.empty((0, 3))
        # on the rim (within rounding) the two elbows are one: snap, or asin's infinite slope there splits them by 1e-8
        elbow = math.copysign(_HALF_PI, s) if abs(s) >= 1.0 - _RIM else math.asin(s)
        heading = math.atan2(y, x) if rxy > 0.0 else 0.0
        rows: list[list[float]] = []
        for q0, r in ((heading, rxy), (_wrap(heading + math.pi), -rxy)):
            for q2 in (elbow, _wrap(math.pi - elbow)):
                q1 = _wrap(math.atan2(r, h) - math.atan2(d3 * math.cos(q2), a1 + d3 * math.sin(q2)))
                row = [_wrap(q0), q1, q2]
                if not any(np.allclose(row, other, atol=1e-12, rtol=0) for other in rows):
                    rows.append(row)
        out = np.array(rows)
        if within_limits:
            out = out[[self._inside(row, slice(0, 3)) for row in out]].reshape(-1, 3)
        return out

    @property
    def approach_in_flange(self) -> np.ndarray:
        """The gripper's approach direction in the flange frame: ``(0, -cos alpha_4, sin alpha_4)``.

        The direction of the forearm when ``q4 = 0``: ``-y`` of the code's frame 5 (the
        grasp point's, ``GRASP_POINT_IN_FLANGE_M``), ``z`` of the paper's.

        Examples
        --------
        >>> (UMIRobot().approach_in_flange + 0.0).tolist(), np.round(UMIRobot.paper().approach_in_flange, 12).tolist()
        ([0.0, -1.0, 0.0], [0.0, -0.0, 1.0])
        """
        alpha4 = self.dh.alpha[4]
        return np.array([0.0, -math.cos(alpha4), math.sin(alpha4)])

    def approach_ik(self, p, approach, within_limits: bool = False) -> np.ndarray:
        """Every configuration with the flange at ``p`` and the gripper pointing along ``approach``.

        For each :meth:`wrist_ik` branch the forearm's axis ``f = z3`` is fixed. The roll
        ``q3`` turns ``x4 = cos q3 x3 + sin q3 y3`` about ``f`` and the pitch ``q4`` tilts
        the approach ``a = R(r) approach_in_flange`` from ``f`` towards ``x4``::

            a = cos q4 f + sin q4 x4
            q4 = atan2(||a_perp||, a . f),   q3 = atan2(a_perp . y3, a_perp . x3),   a_perp = a - (a . f) f

        or ``(q3 + pi, -q4)``. A 5-DoF arm chooses two of an orientation's three
        angles: the roll about ``a`` follows (the wrist's axis ``z4`` is normal to both
        ``f`` and ``a``), and within the limits ``a . f >= 0`` (``|q4| <= pi/2``). When
        ``a`` is along ``f`` the roll is free: q3 = 0 is given.

        Parameters
        ----------
        p : array (3,)
            The flange's origin (the wrist point) in the base frame (m).
        approach : array (3,)
            The direction the gripper should point (any length but zero).
        within_limits : bool
            Keep only configurations inside every joint limit.

        Returns
        -------
        array (k, 5)
            One configuration per row (up to eight; none when ``p`` is out of reach).

        Raises
        ------
        ValueError
            For a non-finite ``p`` or ``approach``, or a zero ``approach``.

        Examples
        --------
        The flange 0.1 m up and 0.15 m forward, the gripper pointing straight down:

        >>> robot = UMIRobot()
        >>> (q,) = robot.approach_ik([0.15, 0.0, 0.1], [0, 0, -1], within_limits=True)
        >>> (np.round(np.degrees(q), 1) + 0.0).tolist()  # + 0.0: no -0.0
        [0.0, -10.7, -12.2, 0.0, -88.5]
        >>> pose = robot.fkine(q)
        >>> (np.round(quat.rotate(pose.rotation, robot.approach_in_flange), 6) + 0.0).tolist()
        [0.0, 0.0, -1.0]
        """
        a = self._point(approach, "approach")
        norm = float(np.linalg.norm(a))
        if norm < 1e-12:
            raise ValueError("approach must be a non-zero direction, got [0, 0, 0]")
        a = a / norm
        rows: list[np.ndarray] = []
        for arm in self.wrist_ik(p):
            R3 = self.frames(np.concatenate([arm, [0.0, 0.0]]))[3, :3, :3]
            x3, y3, f = R3[:, 0], R3[:, 1], R3[:, 2]
            along = float(a @ f)
            perp = a - along * f
            sideways = float(np.linalg.norm(perp))
            if sideways < 1e-12:
                wrists = [(0.0, 0.0 if along > 0 else math.pi)]
            else:
                q3 = math.atan2(float(perp @ y3), float(perp @ x3))
                q4 = math.atan2(sideways, along)
                wrists = [(q3, q4), (_wrap(q3 + math.pi), -q4)]
            rows += [np.concatenate([arm, wrist]) for wrist in wrists]
        out = np.array(rows).reshape(-1, 5)
        if within_limits:
            out = out[[self._inside(row, slice(0, 5)) for row in out]].reshape(-1, 5)
        return out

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
