"""Denavit-Hartenberg kinematics of any serial arm of revolute joints: the readable general path.

Convention: **standard (distal) DH**. Joint ``i`` contributes the transform::

    A_i(q_i) = Rz(theta_i + q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)

and the flange pose is ``T(q) = A_1(q_1) A_2(q_2) ... A_n(q_n)``. The pose is
given as a translation ``t`` (metres) and a unit rotation quaternion
``r = r_1 r_2 ... r_n`` with ``r_i = rz(theta_i + q_i) rx(alpha_i)`` and
``rz(phi) = cos(phi/2) + k sin(phi/2)``, ``rx(phi) = cos(phi/2) + i sin(phi/2)``.

Jacobians (both 4 x n, of ``vec4(t)`` and ``vec4(r)``), with ``z_{i-1}`` the
z axis and ``p_{i-1}`` the origin of frame ``i-1`` in the base frame::

    J_t[:, i] = vec4( z_{i-1} x (t - p_{i-1}) )       (first row is zero)
    J_r[:, i] = vec4( 1/2 z_{i-1} r ) = 1/2 H+(z_{i-1}) vec4(r)

The second holds because ``d rz(theta+q)/dq = 1/2 k rz(theta+q)`` and
``r_{0,i-1} k r_{0,i-1}^* = z_{i-1}``. The geometric Jacobian (6 x n) stacks the
flange's velocity over its angular velocity ``omega`` (``r_dot = 1/2 omega r``)::

    J[:, i] = [ z_{i-1} x (t - p_{i-1}) ;  z_{i-1} ]

:class:`umirobot_edu.maths.umirobot.UMIRobot` runs the same maths through
generated closed-form code for its own two tables.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import quaternion as quat

__all__ = ["DHTable", "Pose", "SerialManipulator", "dh_transform", "check_q", "manipulability"]


@dataclass(frozen=True)
class DHTable:
    """A standard-DH table, one entry per joint, with joint limits.

    ``A_i(q_i) = Rz(theta_i + q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``; lengths in
    metres, angles and limits in radians.

    Raises
    ------
    ValueError
        If the columns differ in length, hold a non-finite value, or a limit has ``q_min >= q_max``.

    Examples
    --------
    >>> two_link = DHTable(theta=(0, 0), d=(0, 0), a=(0.3, 0.2), alpha=(0, 0),
    ...                    q_min=(-1, -1), q_max=(1, 1), name="planar")
    >>> two_link.n_joints
    2
    >>> two_link.as_array()
    array([[0. , 0. , 0.3, 0. ],
           [0. , 0. , 0.2, 0. ]])
    """

    theta: tuple[float, ...]
    d: tuple[float, ...]
    a: tuple[float, ...]
    alpha: tuple[float, ...]
    q_min: tuple[float, ...]
    q_max: tuple[float, ...]
    name: str = "custom"

    def __post_init__(self) -> None:
        n = len(self.theta)
        for field_name in ("d", "a", "alpha", "q_min", "q_max"):
            values = getattr(self, field_name)
            if len(values) != n:
                raise ValueError(f"DH table column {field_name!r} has {len(values)} entries, expected {n}")
        for field_name in ("theta", "d", "a", "alpha", "q_min", "q_max"):
            values = tuple(float(v) for v in getattr(self, field_name))
            if not all(math.isfinite(v) for v in values):
                raise ValueError(f"DH table column {field_name!r} must be finite, got {values}")
            object.__setattr__(self, field_name, values)
        if any(lo >= hi for lo, hi in zip(self.q_min, self.q_max)):
            raise ValueError(f"joint limits need q_min < q_max, got {self.q_min} and {self.q_max}")

    @property
    def n_joints(self) -> int:
        """The number of joints (rows)."""
        return len(self.theta)

    def as_array(self) -> np.ndarray:
        """The table as an (n, 4) array of rows ``[theta, d, a, alpha]``."""
        return np.column_stack([self.theta, self.d, self.a, self.alpha])

    def fingerprint(self) -> tuple[float, ...]:
        """A hashable key of the kinematic columns (theta, d, a, alpha, rounded to 1e-12).

        Two tables with the same fingerprint have the same kinematics, whatever their
        names and limits; the generated code is looked up by it.

        Examples
        --------
        >>> DHTable((0,), (0.1,), (0,), (math.pi,), (-1,), (1,)).fingerprint()
        (0.0, 0.1, 0.0, 3.14159265359)
        """
        return tuple(round(v, 12) for col in (self.theta, self.d, self.a, self.alpha) for v in col)


def dh_transform(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """One standard-DH transform ``Rz(theta) Tz(d) Tx(a) Rx(alpha)``::

        [[cos th, -sin th cos al,  sin th sin al, a cos th],
         [sin th,  cos th cos al, -cos th sin al, a sin th],
         [0,       sin al,         cos al,        d       ],
         [0,       0,              0,             1       ]]

    Parameters
    ----------
    theta : float or array
        Rotation about z (rad), joint angle plus offset; an array of shape S gives (S, 4, 4).
    d, a : float or array
        Translation along z, then along the new x (m).
    alpha : float or array
        Rotation about the new x (rad). Arrays broadcast with ``theta``: one
        call gives every joint's transform (``theta + q``, ``d``, ``a``, ``alpha``
        of a whole table).

    Examples
    --------
    A quarter turn about z, then 0.1 m up and 0.2 m along the turned x:

    >>> np.round(dh_transform(math.pi / 2, 0.1, 0.2, 0.0), 4) + 0.0  # + 0.0: no -0.
    array([[ 0. , -1. ,  0. ,  0. ],
           [ 1. ,  0. ,  0. ,  0.2],
           [ 0. ,  0. ,  1. ,  0.1],
           [ 0. ,  0. ,  0. ,  1. ]])
    >>> dh_transform(np.zeros(3), 0.0, 0.0, 0.0).shape
    (3, 4, 4)
    """
    # every argument may be an array (one value per joint, or per configuration): they broadcast together
    th, d, a, alpha = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (theta, d, a, alpha)))
    ct, st = np.cos(th), np.sin(th)
    ca, sa = np.cos(alpha), np.sin(alpha)
    zero, one = np.zeros_like(th), np.ones_like(th)
    T = np.stack(
        [
            ct, -st * ca, st * sa, a * ct,
            st, ct * ca, -ct * sa, a * st,
            zero, sa, ca, d,
            zero, zero, zero, one,
        ],
        axis=-1,
    )
    return T.reshape(th.shape + (4, 4))


class Pose:
    """A pose: translation ``t`` (metres) and unit rotation quaternion ``r`` ``[w, x, y, z]``.

    Batched poses hold ``translation`` (N, 3) and ``rotation`` (N, 4).

    Examples
    --------
    >>> pose = Pose(np.array([0.1, 0.0, 0.2]), np.array([1.0, 0.0, 0.0, 0.0]))
    >>> pose
    Pose(translation=[0.1, 0.0, 0.2], rotation=[1.0, 0.0, 0.0, 0.0])
    >>> pose.as_matrix()[:3, 3]
    array([0.1, 0. , 0.2])
    """

    __slots__ = ("translation", "rotation")

    def __init__(self, translation: np.ndarray, rotation: np.ndarray):
        self.translation = translation
        self.rotation = rotation

    def as_matrix(self) -> np.ndarray:
        """The homogeneous transform ``[[R(r), t], [0, 1]]``, (4, 4) or (N, 4, 4)."""
        R = quat.to_rotation_matrix(self.rotation)
        T = np.zeros(R.shape[:-2] + (4, 4))
        T[..., :3, :3] = R
        T[..., :3, 3] = self.translation
        T[..., 3, 3] = 1.0
        return T

    def __len__(self) -> int:
        if self.translation.ndim == 1:
            raise TypeError("a single pose has no length; batched poses do")
        return self.translation.shape[0]

    def __repr__(self) -> str:
        if self.translation.ndim == 1:
            return f"Pose(translation={self.translation.tolist()}, rotation={self.rotation.tolist()})"
        return f"Pose(<batch of {self.translation.shape[0]}>)"


def check_q(q, n_joints: int, allow_batch: bool = True) -> np.ndarray:
    """Validate joint angles: shape (n,) or (N, n), all finite; return a float array.

    Raises
    ------
    ValueError
        Saying what the shape or content was and what was expected.

    Examples
    --------
    >>> check_q([0, 1, 2], 3)
    array([0., 1., 2.])
    >>> check_q([0, 1], 3)
    Traceback (most recent call last):
    ...
    ValueError: q must have shape (3,) or (N, 3) (radians), got shape (2,)
    """
    try:
        arr = np.asarray(q, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"q must be {n_joints} joint angles in radians, got {q!r}") from exc
    ok_shape = arr.shape == (n_joints,) or (allow_batch and arr.ndim == 2 and arr.shape[1] == n_joints)
    if not ok_shape:
        expected = f"({n_joints},)" + (f" or (N, {n_joints})" if allow_batch else "")
        raise ValueError(f"q must have shape {expected} (radians), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))
        raise ValueError(f"q must be finite; found NaN or inf at index {bad[0].tolist()} of q")
    return arr


class SerialManipulator:
    """A serial arm of revolute joints described by a :class:`DHTable`.

    This is the readable, general implementation (numpy, any table, batched).
    :class:`~umirobot_edu.maths.umirobot.UMIRobot` adds generated closed-form code for its own tables.

    Examples
    --------
    A planar two-link arm, 0.3 m and 0.2 m, with its elbow at a right angle:

    >>> arm = SerialManipulator(DHTable((0, 0), (0, 0), (0.3, 0.2), (0, 0), (-2, -2), (2, 2)))
    >>> np.round(arm.fkine([0.0, math.pi / 2]).translation, 4)
    array([0.3, 0.2, 0. ])
    """

    def __init__(self, dh: DHTable):
        self.dh = dh
        self.n = dh.n_joints
        self.q_min = np.array(dh.q_min)
        self.q_max = np.array(dh.q_max)
        self._theta = np.array(dh.theta)
        # the constant part of each joint's rotation, rx(alpha_i)
        self._rx = [quat.from_axis_angle([1.0, 0.0, 0.0], al) for al in dh.alpha]

    # -- validation ----------------------------------------------------------------
    def _check(self, q, allow_batch: bool = True) -> np.ndarray:
        return check_q(q, self.n, allow_batch)

    def within_limits(self, q) -> bool | np.ndarray:
        """``q_min <= q <= q_max`` for every joint (per row for a batch).

        Examples
        --------
        >>> arm = SerialManipulator(DHTable((0,), (0,), (0.1,), (0,), (-1,), (1,)))
        >>> arm.within_limits([0.5]), arm.within_limits([[0.5], [1.5]]).tolist()
        (True, [True, False])
        """
        arr = self._check(q)
        inside = np.all((arr >= self.q_min) & (arr <= self.q_max), axis=-1)
        return bool(inside) if inside.ndim == 0 else inside

    # -- forward kinematics --------------------------------------------------------
    def frames(self, q) -> np.ndarray:
        """Every frame's transform in the base frame: ``[I, A_1, A_1 A_2, ..., T]``.

        Returns (n+1, 4, 4) for one configuration, (N, n+1, 4, 4) for a batch.

        Examples
        --------
        >>> arm = SerialManipulator(DHTable((0, 0), (0, 0), (0.3, 0.2), (0, 0), (-2, -2), (2, 2)))
        >>> np.round(arm.frames([0.0, 0.0])[:, :3, 3], 4)  # the origins of frames 0, 1, 2
        array([[0. , 0. , 0. ],
               [0.3, 0. , 0. ],
               [0.5, 0. , 0. ]])
        """
        arr = self._check(q)
        # every joint's A_i at once (the table's rows broadcast over the configurations), then the product
        A = dh_transform(self._theta + arr, self.dh.d, self.dh.a, self.dh.alpha)  # (..., n, 4, 4)
        out = np.empty(arr.shape[:-1] + (self.n + 1, 4, 4))
        out[..., 0, :, :] = np.eye(4)
        for i in range(self.n):
            out[..., i + 1, :, :] = out[..., i, :, :] @ A[..., i, :, :]
        return out

    def _fkine_general(self, arr: np.ndarray) -> Pose:
        """``t`` and ``r`` by composing quaternions joint by joint (vectorised over N)."""
        batch = arr.ndim == 2
        qq = arr if batch else arr[None, :]
        N = qq.shape[0]
        r = np.tile(quat.identity(), (N, 1))
        t = np.zeros((N, 3))
        for i in range(self.n):
            half = 0.5 * (self._theta[i] + qq[:, i])
            rz = np.zeros((N, 4))
            rz[:, 0], rz[:, 3] = np.cos(half), np.sin(half)
            r_joint = quat.hamilton_product(r, rz)  # frame after Rz(theta+q)
            # Tz(d) Tx(a) happen in that rotated frame: offset r_joint (a x + d z) r_joint*
            offset = np.array([self.dh.a[i], 0.0, 0.0]) + np.array([0.0, 0.0, self.dh.d[i]])
            if np.any(offset):
                t = t + quat.rotate(r_joint, np.broadcast_to(offset, (N, 3)))
            r = quat.hamilton_product(r_joint, self._rx[i])
        return Pose(t if batch else t[0], r if batch else r[0])

    def fkine(self, q) -> Pose:
        """Forward kinematics ``T(q) = A_1(q_1) ... A_n(q_n)`` of the flange as a :class:`Pose`.

        ``q`` (n,) gives one pose; (N, n) gives a batched pose, computed vectorised.

        Examples
        --------
        One joint turning a 0.1 m link a quarter turn about z: ``r = rz(pi/2)``.

        >>> arm = SerialManipulator(DHTable((0,), (0,), (0.1,), (0,), (-2,), (2,)))
        >>> pose = arm.fkine([math.pi / 2])
        >>> np.round(pose.translation, 4) + 0.0, np.round(pose.rotation, 4)
        (array([0. , 0.1, 0. ]), array([0.7071, 0.    , 0.    , 0.7071]))
        """
        return self._fkine_general(self._check(q))

    # -- differential kinematics ---------------------------------------------------
    def _jacobians_general(self, q1: np.ndarray) -> tuple[Pose, np.ndarray, np.ndarray]:
        F = self.frames(q1)
        pose = self._fkine_general(q1)
        t, r = pose.translation, pose.rotation
        Jt = np.zeros((4, self.n))
        Jr = np.zeros((4, self.n))
        for i in range(self.n):
            z = F[i, :3, 2]
            p = F[i, :3, 3]
            Jt[1:, i] = np.cross(z, t - p)
            Jr[:, i] = 0.5 * quat.hamilton_plus(quat.pure(z)) @ r
        return pose, Jt, Jr

    def fkine_and_jacobians(self, q) -> tuple[Pose, np.ndarray, np.ndarray]:
        """``(pose, J_t, J_r)`` at one configuration, computed together (what a controller needs).

        ``J_t[:, i] = vec4(z_{i-1} x (t - p_{i-1}))`` and ``J_r[:, i] = 1/2 H+(z_{i-1}) vec4(r)``.

        Examples
        --------
        >>> arm = SerialManipulator(DHTable((0,), (0,), (0.1,), (0,), (-2,), (2,)))
        >>> pose, Jt, Jr = arm.fkine_and_jacobians([0.0])
        >>> Jt.ravel().tolist(), Jr.ravel().tolist()  # t moves along y; r along k/2
        ([0.0, 0.0, 0.1, 0.0], [0.0, 0.0, 0.0, 0.5])
        """
        return self._jacobians_general(self._check(q, allow_batch=False))

    def translation_jacobian(self, q) -> np.ndarray:
        """``J_t(q)``, 4 x n, with ``vec4(t_dot) = J_t q_dot`` (first row zero).

        Examples
        --------
        >>> arm = SerialManipulator(DHTable((0,), (0,), (0.1,), (0,), (-2,), (2,)))
        >>> np.round(arm.translation_jacobian([math.pi / 2]), 4).ravel() + 0.0
        array([ 0. , -0.1,  0. ,  0. ])
        """
        return self.fkine_and_jacobians(q)[1]

    def rotation_jacobian(self, q) -> np.ndarray:
        """``J_r(q)``, 4 x n, with ``vec4(r_dot) = J_r q_dot``, for the sign of ``fkine(q).rotation``.

        Examples
        --------
        ``r = cos(q/2) + k sin(q/2)``, so ``dr/dq = -sin(q/2)/2 + k cos(q/2)/2``:

        >>> arm = SerialManipulator(DHTable((0,), (0,), (0.1,), (0,), (-2,), (2,)))
        >>> np.round(arm.rotation_jacobian([math.pi / 2]), 4).ravel() + 0.0
        array([-0.3536,  0.    ,  0.    ,  0.3536])
        """
        return self.fkine_and_jacobians(q)[2]

    def geometric_jacobian(self, q) -> np.ndarray:
        """The geometric Jacobian, 6 x n: ``[t_dot; omega] = J(q) q_dot``, both in the base frame.

        Joint ``q_i`` turns everything after it about the unit axis ``z_i`` through
        ``p_i`` (frame ``i``'s z axis and origin, frame 0 the base; the module's
        ``z_{i-1}`` counted from 1), so at 1 rad/s it moves the flange at
        ``z_i x (t - p_i)`` and turns it at ``z_i``::

            J[:3, i] = z_i x (t - p_i),    J[3:, i] = z_i

        ``omega`` is the angular velocity of ``r_dot = 1/2 omega r``, i.e. ``omega = 2 r_dot r*``
        (:func:`umirobot_edu.maths.quaternion.angular_velocity`).

        Examples
        --------
        One joint turning a 0.1 m link about z: the tip moves along y and turns about z.

        >>> arm = SerialManipulator(DHTable((0,), (0,), (0.1,), (0,), (-2,), (2,)))
        >>> arm.geometric_jacobian([0.0]).ravel().tolist()
        [0.0, 0.1, 0.0, 0.0, 0.0, 1.0]
        """
        q1 = self._check(q, allow_batch=False)
        F = self.frames(q1)
        t = F[self.n, :3, 3]
        J = np.zeros((6, self.n))
        for i in range(self.n):
            z, p = F[i, :3, 2], F[i, :3, 3]
            J[:3, i] = np.cross(z, t - p)
            J[3:, i] = z
        return J

    def to_urdf(self, name: str | None = None) -> str:
        """This arm as a URDF document (links, revolute joints with limits, simple visuals).

        See :func:`umirobot_edu.maths.urdf.to_urdf`.

        Examples
        --------
        >>> arm = SerialManipulator(DHTable((0,), (0,), (0.1,), (0,), (-1,), (1,), name="one"))
        >>> arm.to_urdf().startswith('<robot name="one">')
        True
        """
        from .urdf import to_urdf

        return to_urdf(self.dh, name=name)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(dh={self.dh.name!r}, n={self.n})"


def manipulability(J) -> float:
    """Yoshikawa's manipulability of a Jacobian ``J`` (m x n): the product of its singular values.

    ``w = sqrt(det(J J^T))`` when ``m <= n`` (the usual form), ``w = sqrt(det(J^T J))`` when
    ``m > n`` (a 6 x 5 geometric Jacobian, whose ``J J^T`` is always singular); both are
    ``sigma_1 sigma_2 ... sigma_min(m,n)``, computed from the SVD so that nothing cancels.
    ``w = 0`` exactly where ``J`` loses rank, and ``w`` is the volume of the image of the unit
    ball of joint speeds (up to a constant).

    Examples
    --------
    >>> manipulability([[2.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    6.0
    >>> manipulability([[1.0, 0.0], [0.0, 0.5], [0.0, 0.0]])  # 3 x 2: sqrt(det(J^T J))
    0.5
    >>> manipulability([[1.0, 2.0], [2.0, 4.0]])  # rank 1
    0.0
    """
    arr = np.asarray(J, dtype=float)
    if arr.ndim != 2 or arr.size == 0 or not np.all(np.isfinite(arr)):
        raise ValueError(f"J must be a finite 2-D matrix, got shape {arr.shape}")
    sigma = np.linalg.svd(arr, compute_uv=False)
    w = float(np.prod(sigma))
    return 0.0 if w < 1e-15 * max(1.0, float(sigma[0])) ** len(sigma) else w
