"""Denavit-Hartenberg kinematics of the UMIRobot: forward kinematics and Jacobians.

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
``r_{0,i-1} k r_{0,i-1}^* = z_{i-1}``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import quaternion as quat

__all__ = ["DHTable", "Pose", "SerialManipulator", "UMIRobot", "dh_transform", "check_q"]


@dataclass(frozen=True)
class DHTable:
    """A standard-DH table, one entry per joint, with joint limits.

    ``A_i(q_i) = Rz(theta_i + q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``; lengths in
    metres, angles and limits in radians.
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
        return len(self.theta)

    def as_array(self) -> np.ndarray:
        """The table as an (n, 4) array of rows ``[theta, d, a, alpha]``."""
        return np.column_stack([self.theta, self.d, self.a, self.alpha])


def dh_transform(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """One standard-DH transform ``Rz(theta) Tz(d) Tx(a) Rx(alpha)``::

        [[cos th, -sin th cos al,  sin th sin al, a cos th],
         [sin th,  cos th cos al, -cos th sin al, a sin th],
         [0,       sin al,         cos al,        d       ],
         [0,       0,              0,             1       ]]

    ``theta`` may be an array (N,): the result is then (N, 4, 4).
    """
    th = np.asarray(theta, dtype=float)
    ct, st = np.cos(th), np.sin(th)
    ca, sa = math.cos(alpha), math.sin(alpha)
    zero, one = np.zeros_like(th), np.ones_like(th)
    T = np.stack(
        [
            ct, -st * ca, st * sa, a * ct,
            st, ct * ca, -ct * sa, a * st,
            zero, zero + sa, zero + ca, zero + d,
            zero, zero, zero, one,
        ],
        axis=-1,
    )
    return T.reshape(th.shape + (4, 4))


class Pose:
    """A pose: translation ``t`` (metres) and unit rotation quaternion ``r`` ``[w, x, y, z]``.

    Batched poses hold ``translation`` (N, 3) and ``rotation`` (N, 4).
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
    :class:`UMIRobot` adds generated closed-form code for its own tables.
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
        """``q_min <= q <= q_max`` for every joint (per row for a batch)."""
        arr = self._check(q)
        inside = np.all((arr >= self.q_min) & (arr <= self.q_max), axis=-1)
        return bool(inside) if inside.ndim == 0 else inside

    # -- forward kinematics --------------------------------------------------------
    def frames(self, q) -> np.ndarray:
        """Every frame's transform in the base frame: ``[I, A_1, A_1 A_2, ..., T]``.

        Returns (n+1, 4, 4) for one configuration, (N, n+1, 4, 4) for a batch.
        """
        arr = self._check(q)
        batch = arr.ndim == 2
        qq = arr if batch else arr[None, :]
        out = np.empty((qq.shape[0], self.n + 1, 4, 4))
        out[:, 0] = np.eye(4)
        for i in range(self.n):
            A = dh_transform(self._theta[i] + qq[:, i], self.dh.d[i], self.dh.a[i], self.dh.alpha[i])
            out[:, i + 1] = out[:, i] @ A
        return out if batch else out[0]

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
        """Forward kinematics ``T(q)`` of the flange as a :class:`Pose`.

        ``q`` (n,) gives one pose; (N, n) gives a batched pose, computed vectorised.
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
        """``(pose, J_t, J_r)`` at one configuration, computed together (what a controller needs)."""
        return self._jacobians_general(self._check(q, allow_batch=False))

    def translation_jacobian(self, q) -> np.ndarray:
        """``J_t(q)``, 4 x n, with ``vec4(t_dot) = J_t q_dot`` (first row zero)."""
        return self.fkine_and_jacobians(q)[1]

    def rotation_jacobian(self, q) -> np.ndarray:
        """``J_r(q)``, 4 x n, with ``vec4(r_dot) = J_r q_dot``, for the sign of ``fkine(q).rotation``."""
        return self.fkine_and_jacobians(q)[2]

    def __repr__(self) -> str:
        return f"{type(self).__name__}(dh={self.dh.name!r}, n={self.n})"


_HALF_PI = math.pi / 2

#: The original working control code's table (the default; see the facts page).
UMIROBOT_DH = DHTable(
    theta=(0.0, -_HALF_PI, 0.0, 0.0, 0.0),
    d=(0.0245, 0.0, 0.0, 0.16519, 0.0),
    a=(0.0, 0.0813, 0.0, 0.0, 0.0),
    alpha=(-_HALF_PI, math.pi, _HALF_PI, -_HALF_PI, 0.0),
    q_min=(-_HALF_PI,) * 5,
    q_max=(_HALF_PI,) * 5,
    name="umirobot",
)

#: The table as printed in the paper: d1 = 0.00245 m (a dropped zero), alpha5 = pi/2.
UMIROBOT_PAPER_DH = DHTable(
    theta=UMIROBOT_DH.theta,
    d=(0.00245, 0.0, 0.0, 0.16519, 0.0),
    a=UMIROBOT_DH.a,
    alpha=(-_HALF_PI, math.pi, _HALF_PI, -_HALF_PI, _HALF_PI),
    q_min=UMIROBOT_DH.q_min,
    q_max=UMIROBOT_DH.q_max,
    name="umirobot-paper",
)


class UMIRobot(SerialManipulator):
    """The UMIRobot: 5 revolute joints, each limited to +/- pi/2.

    ``UMIRobot()`` uses the original control code's DH table, ``UMIRobot.paper()``
    the table printed in the paper. For these tables forward kinematics and the
    Jacobians run closed-form code generated once with sympy
    (:mod:`umirobot_edu.maths.codegen`); other tables use the general path.
    """

    def __init__(self, dh: DHTable = UMIROBOT_DH):
        super().__init__(dh)
        from . import _generated as gen

        self._fast = gen.FUNCTIONS.get(_table_key(dh))
        self._cache_key: tuple | None = None
        self._cache_value = None

    @classmethod
    def paper(cls) -> "UMIRobot":
        """The paper's printed DH table (d1 = 0.00245 m, alpha5 = pi/2)."""
        return cls(UMIROBOT_PAPER_DH)

    def _scalar_q(self, q) -> tuple[float, ...]:
        # fast validation for the hot path: a plain tuple of 5 finite floats
        if isinstance(q, np.ndarray) and q.shape == (5,):
            values = tuple(q.tolist())
        elif isinstance(q, (list, tuple)) and len(q) == 5:
            try:
                values = tuple(float(v) for v in q)
            except (TypeError, ValueError):
                self._check(q, allow_batch=False)
                raise
        else:
            return tuple(self._check(q, allow_batch=False).tolist())
        if not math.isfinite(sum(values)):  # one check for all five (inf/NaN propagate)
            self._check(q, allow_batch=False)  # raises with the full message
        return values

    def fkine(self, q) -> Pose:
        if self._fast is None:
            return super().fkine(q)
        if isinstance(q, np.ndarray) and q.ndim == 2:
            return self._fkine_batch(self._check(q))
        key = self._scalar_q(q)
        if key == self._cache_key:  # the Jacobians of this q were just computed
            values = np.fromiter(self._cache_value[:7], float, 7)
        else:
            values = np.fromiter(self._fast.fk(*key), float, 7)
        return Pose(values[0:3], values[3:7])

    def _fkine_batch(self, arr: np.ndarray, chunk: int = 4096) -> Pose:
        # chunks that fit in cache: the generated code makes ~100 temporaries
        out = np.empty((arr.shape[0], 7))
        for start in range(0, arr.shape[0], chunk):
            self._fast.fk_batch(arr[start : start + chunk], out[start : start + chunk])
        return Pose(out[:, :3], out[:, 3:])

    def fkine_and_jacobians(self, q) -> tuple[Pose, np.ndarray, np.ndarray]:
        if self._fast is None:
            return super().fkine_and_jacobians(q)
        key = self._scalar_q(q)
        if key != self._cache_key:
            # one entry: fkine(q) then translation_jacobian(q) evaluate the code once
            self._cache_value = self._fast.fk_jacobians(*key)
            self._cache_key = key
        # one allocation; t, r, J_t, J_r are views into separate parts of it
        values = np.fromiter(self._cache_value, float, 47)
        pose = Pose(values[0:3], values[3:7])
        return pose, values[7:27].reshape(4, 5), values[27:47].reshape(4, 5)


def _table_key(dh: DHTable) -> tuple:
    """A hashable fingerprint of a table's kinematic columns (rounded to 1e-12)."""
    return tuple(round(v, 12) for col in (dh.theta, dh.d, dh.a, dh.alpha) for v in col)
