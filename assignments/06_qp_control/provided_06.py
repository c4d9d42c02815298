"""Provided with Assignment 06: the QP controller in cvxpy: code from earlier assignments, ready to use.

Written by ``umirobot-edu assign`` from the course library (umirobot_edu.maths.quaternion.hamilton_product, umirobot_edu.maths.quaternion.conjugate, umirobot_edu.maths.quaternion.hamilton_minus)
and the assignment's own provided code. Read it, use it; the grader uses its own copy.
"""
from __future__ import annotations

import numpy as np


# -- from umirobot_edu.maths.quaternion -----------------------------------------


def _as_quat(h, name: str = "quaternion") -> np.ndarray:
    arr = np.asarray(h, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != 4:
        raise ValueError(f"{name} must have shape (4,) or (N, 4) as [w, x, y, z], got shape {arr.shape}")
    return arr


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

# -- provided code (../05_switching_control/provided_code.py) ----------------------------------------
# Provided code of assignments 05 and 06 (both manifests list this file): `umirobot-edu assign` appends it
# to provided_05.py / provided_06.py, after the library functions the manifest lists (hamilton_product,
# conjugate, ...), which it uses. 04's solution, as plain code: 04 is due before 05 opens.
import numpy as np


UMIROBOT_DH = {
    "theta": np.array([0.0, -np.pi / 2, 0.0, 0.0, 0.0]),
    "d": np.array([0.0245, 0.0, 0.0, 0.16519, 0.0]),
    "a": np.array([0.0, 0.0813, 0.0, 0.0, 0.0]),
    "alpha": np.array([-np.pi / 2, np.pi, np.pi / 2, -np.pi / 2, 0.0]),
}


Q_MIN, Q_MAX = -np.pi / 2 * np.ones(5), np.pi / 2 * np.ones(5)


def pose_and_jacobians(q):
    """(t (3,), r (4,), Jt (4, 5), Jr (4, 5)) of the flange for joint angles q (5,)."""
    q = np.asarray(q, dtype=float)
    T, r, frames = np.eye(4), np.array([1.0, 0.0, 0.0, 0.0]), [np.eye(4)]
    for i in range(5):
        th, al = UMIROBOT_DH["theta"][i] + q[i], UMIROBOT_DH["alpha"][i]
        ct, st, ca, sa = np.cos(th), np.sin(th), np.cos(al), np.sin(al)
        T = T @ np.array([[ct, -st * ca, st * sa, UMIROBOT_DH["a"][i] * ct],
                          [st, ct * ca, -ct * sa, UMIROBOT_DH["a"][i] * st],
                          [0.0, sa, ca, UMIROBOT_DH["d"][i]], [0.0, 0.0, 0.0, 1.0]])
        frames.append(T)
        r = hamilton_product(hamilton_product(r, np.array([np.cos(th / 2), 0, 0, np.sin(th / 2)])),
                             np.array([np.cos(al / 2), np.sin(al / 2), 0, 0]))
    t = T[:3, 3].copy()
    Jt, Jr = np.zeros((4, 5)), np.zeros((4, 5))
    for i in range(5):
        z, p = frames[i][:3, 2], frames[i][:3, 3]
        Jt[1:, i] = np.cross(z, t - p)
        Jr[:, i] = 0.5 * hamilton_product(np.concatenate([[0.0], z]), r)
    return t, r, Jt, Jr

# -- provided code (provided_code.py) ----------------------------------------
# Assignment 06's own provided code, appended to provided_06.py after 05's provided code (the UMIRobot's
# pose and Jacobians) and the library functions the manifest lists (hamilton_product, conjugate,
# hamilton_minus). 05's solution, as plain code: 05 is due before 06 opens.
import numpy as np


def task_errors_and_jacobians(q, td, rd):
    """(e_t, e_r, Jt, Je) for the controller (assignment 05)."""
    t, r, Jt, Jr = pose_and_jacobians(q)
    x = hamilton_product(conjugate(r), np.asarray(rd, dtype=float))
    one = np.array([1.0, 0.0, 0.0, 0.0])
    e_r = x - one if np.linalg.norm(x - one) < np.linalg.norm(x + one) else x + one
    e_t = np.concatenate([[0.0], t - np.asarray(td, dtype=float)])
    Je = hamilton_minus(rd) @ np.diag([1.0, -1.0, -1.0, -1.0]) @ Jr
    return e_t, e_r, Jt, Je
