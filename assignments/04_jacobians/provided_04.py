"""Provided with Assignment 04: Jacobians: code from earlier assignments, ready to use.

Written by ``umirobot-edu assign`` from the course library (umirobot_edu.maths.dh.dh_transform, umirobot_edu.maths.quaternion.hamilton_product)
and the assignment's own provided code. Read it, use it; the grader uses its own copy.
"""
from __future__ import annotations

import numpy as np


# -- from umirobot_edu.maths.dh -------------------------------------------------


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

# -- provided code (provided_code.py) ----------------------------------------
# Assignment 04's own provided code: `umirobot-edu assign` appends it to provided_04.py,
# after the library functions the manifest lists (dh_transform, hamilton_product), which it uses.
import numpy as np


UMIROBOT_DH = {
    "theta": np.array([0.0, -np.pi / 2, 0.0, 0.0, 0.0]),
    "d": np.array([0.0245, 0.0, 0.0, 0.16519, 0.0]),
    "a": np.array([0.0, 0.0813, 0.0, 0.0, 0.0]),
    "alpha": np.array([-np.pi / 2, np.pi, np.pi / 2, -np.pi / 2, 0.0]),
}


def frames(q):
    """The transforms 0T0 (identity), 0T1, ..., 0T5 for joint angles q = (q0, ..., q4)."""
    q = np.asarray(q, dtype=float)
    out = [np.eye(4)]
    for i in range(5):
        out.append(out[-1] @ dh_transform(UMIROBOT_DH["theta"][i] + q[i], UMIROBOT_DH["d"][i],
                                          UMIROBOT_DH["a"][i], UMIROBOT_DH["alpha"][i]))
    return out
