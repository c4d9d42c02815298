"""Quaternion algebra on numpy arrays ``[w, x, y, z]``.

Notation of the lectures (and of the paper): a quaternion is
``h = w + x i + y j + z k`` with ``i^2 = j^2 = k^2 = ijk = -1``; ``vec4(h)``
stacks its coefficients as the column ``[w, x, y, z]^T``. A unit quaternion
``r = cos(phi/2) + sin(phi/2) n`` rotates by ``phi`` about the unit axis ``n``;
a translation ``t`` is written as the pure quaternion ``t = 0 + tx i + ty j + tz k``.

Every function accepts a single quaternion of shape (4,) and, where that is
natural, a batch of shape (N, 4) (the last axis holds ``[w, x, y, z]``).
"""
from __future__ import annotations

import numpy as np

__all__ = [
    "hamilton_product",
    "conjugate",
    "norm",
    "normalize",
    "vec4",
    "pure",
    "hamilton_plus",
    "hamilton_minus",
    "C4",
    "from_axis_angle",
    "to_axis_angle",
    "to_rotation_matrix",
    "from_rotation_matrix",
    "rotate",
    "angular_velocity",
    "identity",
]

#: ``C4 = diag(1, -1, -1, -1)``: ``vec4(h*) = C4 vec4(h)`` (the conjugation matrix).
C4 = np.diag([1.0, -1.0, -1.0, -1.0])


def _as_quat(h, name: str = "quaternion") -> np.ndarray:
    arr = np.asarray(h, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != 4:
        raise ValueError(f"{name} must have shape (4,) or (N, 4) as [w, x, y, z], got shape {arr.shape}")
    return arr


def _as_vec3(v, name: str = "vector") -> np.ndarray:
    arr = np.asarray(v, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (3,) or (N, 3), got shape {arr.shape}")
    return arr


def identity() -> np.ndarray:
    """The identity rotation ``1 = [1, 0, 0, 0]``.

    Examples
    --------
    >>> identity()
    array([1., 0., 0., 0.])
    """
    return np.array([1.0, 0.0, 0.0, 0.0])


def vec4(h) -> np.ndarray:
    """``vec4(h) = [w, x, y, z]^T``, the coefficients of ``h`` as a vector.

    For a translation ``t = tx i + ty j + tz k`` (a pure quaternion) this is
    ``[0, tx, ty, tz]``; give either a quaternion (4,) or a 3-vector (3,).

    Examples
    --------
    >>> vec4([0.1, 0.2, 0.3]), vec4([1, 2, 3, 4])
    (array([0. , 0.1, 0.2, 0.3]), array([1., 2., 3., 4.]))
    """
    arr = np.asarray(h, dtype=float)
    if arr.shape[-1:] == (3,):
        return pure(arr)
    return _as_quat(arr).copy()


def pure(v) -> np.ndarray:
    """The pure quaternion of a 3-vector: ``v = 0 + vx i + vy j + vz k``.

    Examples
    --------
    >>> pure([1, 2, 3])
    array([0., 1., 2., 3.])
    """
    v = _as_vec3(v)
    return np.concatenate([np.zeros(v.shape[:-1] + (1,)), v], axis=-1)


def hamilton_product(a, b) -> np.ndarray:
    """Hamilton product ``a b``.

    With ``a = a_w + a_v`` and ``b = b_w + b_v`` (scalar + vector parts)::

        a b = (a_w b_w - a_v . b_v) + (a_w b_v + b_w a_v + a_v x b_v)

    Equivalently ``vec4(a b) = H+(a) vec4(b) = H-(b) vec4(a)``.

    Examples
    --------
    ``i j = k``, and a general product:

    >>> hamilton_product([0, 1, 0, 0], [0, 0, 1, 0])
    array([0., 0., 0., 1.])
    >>> hamilton_product([1, 2, 3, 4], [5, 6, 7, 8])
    array([-60.,  12.,  30.,  24.])
    """
    a = _as_quat(a, "a")
    b = _as_quat(b, "b")
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def conjugate(h) -> np.ndarray:
    """Conjugate ``h* = w - x i - y j - z k``, i.e. ``vec4(h*) = C4 vec4(h)``.

    Examples
    --------
    >>> conjugate([1, 2, 3, 4])
    array([ 1., -2., -3., -4.])
    >>> C4 @ [1, 2, 3, 4]
    array([ 1., -2., -3., -4.])
    """
    h = _as_quat(h)
    return h * np.array([1.0, -1.0, -1.0, -1.0])


def norm(h) -> np.ndarray | float:
    """Norm ``||h|| = sqrt(h h*) = sqrt(w^2 + x^2 + y^2 + z^2)``.

    Examples
    --------
    >>> round(norm([1, 2, 3, 4]), 4), norm([[3, 4, 0, 0], [0, 0, 0, 2]])
    (5.4772, array([5., 2.]))
    """
    h = _as_quat(h)
    n = np.sqrt(np.sum(h * h, axis=-1))
    return float(n) if n.ndim == 0 else n


def normalize(h) -> np.ndarray:
    """``h / ||h||``; raises ``ValueError`` for a zero or non-finite quaternion.

    Examples
    --------
    >>> normalize([1, 1, 1, 1])
    array([0.5, 0.5, 0.5, 0.5])
    """
    h = _as_quat(h)
    n = np.sqrt(np.sum(h * h, axis=-1, keepdims=True))
    if not np.all(np.isfinite(h)) or np.any(n < 1e-12):
        raise ValueError(f"cannot normalise a zero or non-finite quaternion: {h.tolist()}")
    return h / n


def hamilton_plus(h) -> np.ndarray:
    """Hamilton plus matrix ``H+(h)``, such that ``vec4(h a) = H+(h) vec4(a)``::

        H+(h) = [[w, -x, -y, -z],
                 [x,  w, -z,  y],
                 [y,  z,  w, -x],
                 [z, -y,  x,  w]]

    Examples
    --------
    >>> hamilton_plus([1, 2, 3, 4])
    array([[ 1., -2., -3., -4.],
           [ 2.,  1., -4.,  3.],
           [ 3.,  4.,  1., -2.],
           [ 4., -3.,  2.,  1.]])
    >>> hamilton_plus([1, 2, 3, 4]) @ [5, 6, 7, 8]  # = vec4((1 + 2i + 3j + 4k)(5 + 6i + 7j + 8k))
    array([-60.,  12.,  30.,  24.])
    """
    w, x, y, z = _as_quat(h).reshape(4)
    return np.array([[w, -x, -y, -z], [x, w, -z, y], [y, z, w, -x], [z, -y, x, w]])


def hamilton_minus(h) -> np.ndarray:
    """Hamilton minus matrix ``H-(h)``, such that ``vec4(a h) = H-(h) vec4(a)``::

        H-(h) = [[w, -x, -y, -z],
                 [x,  w,  z, -y],
                 [y, -z,  w,  x],
                 [z,  y, -x,  w]]

    Examples
    --------
    >>> hamilton_minus([5, 6, 7, 8]) @ [1, 2, 3, 4]  # the same product, from the right
    array([-60.,  12.,  30.,  24.])
    """
    w, x, y, z = _as_quat(h).reshape(4)
    return np.array([[w, -x, -y, -z], [x, w, z, -y], [y, -z, w, x], [z, y, -x, w]])


def from_axis_angle(axis, angle) -> np.ndarray:
    """Unit quaternion of a rotation by ``angle`` (rad) about ``axis``:
    ``r = cos(angle/2) + sin(angle/2) n`` with ``n = axis / ||axis||``.

    Examples
    --------
    A quarter turn about z (the axis need not be unit length):

    >>> np.round(from_axis_angle([0, 0, 2], np.pi / 2), 4)
    array([0.7071, 0.    , 0.    , 0.7071])
    """
    axis = _as_vec3(axis, "axis")
    angle = np.asarray(angle, dtype=float)
    n = np.linalg.norm(axis, axis=-1, keepdims=True)
    if np.any(n < 1e-12) or not np.all(np.isfinite(axis)):
        raise ValueError(f"rotation axis must be a finite non-zero 3-vector, got {axis.tolist()}")
    half = 0.5 * angle[..., None]
    return np.concatenate([np.cos(half), np.sin(half) * axis / n], axis=-1)


def to_axis_angle(r) -> tuple[np.ndarray, float]:
    """Axis and angle of a unit quaternion: ``phi = 2 atan2(||r_v||, r_w)``,
    ``n = r_v / ||r_v||`` (``n = [0, 0, 1]`` for the identity). ``phi`` is in
    ``[0, 2 pi)``; ``r`` and ``-r`` give the same rotation (``phi`` and ``2 pi - phi``
    about opposite axes).

    Examples
    --------
    >>> axis, angle = to_axis_angle([0.7071068, 0, 0, 0.7071068])
    >>> axis, round(angle, 4)
    (array([0., 0., 1.]), 1.5708)
    """
    r = normalize(_as_quat(r).reshape(4))
    s = float(np.linalg.norm(r[1:]))
    angle = 2.0 * np.arctan2(s, r[0])
    axis = r[1:] / s if s > 1e-15 else np.array([0.0, 0.0, 1.0])
    return axis, float(angle)


def to_rotation_matrix(r) -> np.ndarray:
    """Rotation matrix ``R`` of a unit quaternion, such that ``R v = vec3(r v r*)``::

        R = [[1-2(y^2+z^2), 2(xy-wz),     2(xz+wy)],
             [2(xy+wz),     1-2(x^2+z^2), 2(yz-wx)],
             [2(xz-wy),     2(yz+wx),     1-2(x^2+y^2)]]

    Batched input (N, 4) gives (N, 3, 3).

    Examples
    --------
    >>> np.round(to_rotation_matrix(from_axis_angle([0, 0, 1], np.pi / 2)), 4) + 0.0  # + 0.0: no -0.
    array([[ 0., -1.,  0.],
           [ 1.,  0.,  0.],
           [ 0.,  0.,  1.]])
    """
    r = _as_quat(r)
    w, x, y, z = np.moveaxis(r, -1, 0)
    R = np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )
    return R.reshape(r.shape[:-1] + (3, 3))


def from_rotation_matrix(R) -> np.ndarray:
    """Unit quaternion of a rotation matrix (Shepperd's method, numerically stable).

    Returns the representative with ``w >= 0``; ``-r`` is the same rotation.

    Examples
    --------
    >>> np.round(from_rotation_matrix([[0, -1, 0], [1, 0, 0], [0, 0, 1]]), 4)
    array([0.7071, 0.    , 0.    , 0.7071])
    """
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3):
        raise ValueError(f"rotation matrix must have shape (3, 3), got {R.shape}")
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise ValueError("matrix is not a rotation (R R^T = I and det R = +1 expected)")
    tr = np.trace(R)
    # pick the largest of 4w^2, 4x^2, 4y^2, 4z^2 to divide by
    candidates = np.array([tr, R[0, 0], R[1, 1], R[2, 2]])
    i = int(np.argmax(candidates))
    if i == 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif i == 1:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif i == 2:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    q = q / np.linalg.norm(q)
    return -q if q[0] < 0 else q


def rotate(r, v) -> np.ndarray:
    """Rotate a 3-vector by a unit quaternion: ``v' = r v r*`` (``v`` as a pure quaternion).

    Examples
    --------
    A quarter turn about z takes x to y:

    >>> np.round(rotate(from_axis_angle([0, 0, 1], np.pi / 2), [1, 0, 0]), 4) + 0.0
    array([0., 1., 0.])
    """
    r = _as_quat(r, "r")
    v = _as_vec3(v, "v")
    return hamilton_product(hamilton_product(r, pure(v)), conjugate(r))[..., 1:]


def angular_velocity(r, r_dot) -> np.ndarray:
    """The angular velocity ``omega`` (rad/s, base frame) of a rotation ``r`` moving at ``r_dot``.

    A rotation about a fixed axis multiplies from the left (lecture 07), so a unit
    quaternion turning at ``omega`` moves as ``r_dot = 1/2 omega r`` (``omega`` as a
    pure quaternion). Multiplying by ``r*`` on the right (``r r* = 1``)::

        omega = 2 r_dot r*,   vec4(omega) = 2 H-(r*) vec4(r_dot)

    Only the vector part is returned: for a unit ``r`` the real part
    ``2 r . r_dot`` is zero, since ``||r|| = 1`` for all time.

    Parameters
    ----------
    r : array (4,) or (N, 4)
        The unit quaternion ``[w, x, y, z]``.
    r_dot : array like ``r``
        Its time derivative.

    Examples
    --------
    ``r = cos(theta/2) + k sin(theta/2)`` with ``theta`` growing at 2 rad/s turns about z at 2 rad/s:

    >>> theta, theta_dot = 0.7, 2.0
    >>> r = from_axis_angle([0, 0, 1], theta)
    >>> r_dot = theta_dot / 2 * np.array([-np.sin(theta / 2), 0, 0, np.cos(theta / 2)])
    >>> np.round(angular_velocity(r, r_dot), 6) + 0.0
    array([0., 0., 2.])
    """
    r = _as_quat(r, "r")
    r_dot = _as_quat(r_dot, "r_dot")
    return 2.0 * hamilton_product(r_dot, conjugate(r))[..., 1:]
