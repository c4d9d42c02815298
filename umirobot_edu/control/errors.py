r"""The controller's task-space errors and their Jacobians, each written once.

With the flange translation ``t`` (a pure quaternion) and unit rotation ``r``
(``docs/robot-facts.md#task-space-controller``)::

    e_t = vec4(t - t_d)                                   translation_error
    e   = r* r_d - 1   or   r* r_d + 1, the smaller      switching_rotation_error
    J_e = H-(r_d) C4 J_r                                  switching_error_jacobian

``vec4(r* r_d) = H-(r_d) vec4(r*) = H-(r_d) C4 vec4(r)``, so one 4 x 4 matrix,
:func:`rotation_error_map`, gives both the error and its Jacobian; the
constant ``-/+ 1`` does not depend on ``q``, so **both branches have the same
Jacobian** (no sign to flip when the error switches). The switching rule itself
is :func:`branch_offset`; the fast quadprog step (:mod:`.qp_fast`) calls it too.
"""
from __future__ import annotations

import math

import numpy as np

from umirobot_edu.maths import quaternion as quat

from .validate import as_unit_quaternion, as_vector

__all__ = ["translation_error", "rotation_error_map", "branch_offset", "switch_branch", "switching_rotation_error",
           "switching_error_jacobian", "rotation_angle_error"]


def translation_error(t, t_d) -> np.ndarray:
    """``e_t = vec4(t - t_d) = [0, tx - tx_d, ty - ty_d, tz - tz_d]`` (metres).

    Its Jacobian is the translation Jacobian ``J_t`` itself (``t_d`` is constant).

    Examples
    --------
    >>> translation_error([0.2, 0.0, 0.1], [0.1, 0.0, 0.1])
    array([0. , 0.1, 0. , 0. ])
    """
    t = as_vector(t, 3, "t", "translation in metres")
    t_d = as_vector(t_d, 3, "t_d", "desired translation in metres")
    return quat.vec4(t - t_d)


def rotation_error_map(r_d) -> np.ndarray:
    """``H-(r_d) C4``, the 4 x 4 matrix with ``vec4(r* r_d) = H-(r_d) C4 vec4(r)``.

    ``r_d`` is normalised; the matrix is orthogonal. The same matrix maps
    ``J_r`` to ``J_e`` (:func:`switching_error_jacobian`).

    Examples
    --------
    >>> rotation_error_map([1.0, 0.0, 0.0, 0.0])      # r_d = 1: vec4(r*) = C4 vec4(r)
    array([[ 1.,  0.,  0.,  0.],
           [ 0., -1.,  0.,  0.],
           [ 0.,  0., -1.,  0.],
           [ 0.,  0.,  0., -1.]])
    """
    return quat.hamilton_minus(as_unit_quaternion(r_d, "r_d")) @ quat.C4


def branch_offset(re_p: float, one: float = 1.0) -> float:
    """The switching rule: the constant added to ``p = vec4(r* r_d)`` to make the error ``e``.

    ``||p -/+ 1||^2 = 2 -/+ 2 Re(p)`` for a unit ``p``, so ``e = p - 1`` (the smaller)
    when ``Re(p) > 0``, else ``e = p + 1``: the error always measures the short way
    round, and ``r_d``, ``-r_d`` (the same rotation) give errors of the same norm.
    At ``Re(p) = 0`` (a half turn away) both have norm ``sqrt(2)``; the strict ``>``
    takes ``e = p + 1`` there, as the paper's and the original code's strict
    ``||e-|| < ||e+||`` do.

    Parameters
    ----------
    re_p : float
        ``c Re(p)``, the real part of ``p`` scaled by ``c = one``.
    one : float
        ``c >= 0``, the scale of ``p`` (1 by default; the fast step passes
        ``sqrt(1 - alpha)``, the weight its ``p`` carries).

    Returns
    -------
    float
        ``-one`` if ``re_p > 0`` else ``+one``.

    Examples
    --------
    >>> branch_offset(0.3), branch_offset(-0.3)
    (-1.0, 1.0)
    """
    return -one if re_p > 0.0 else one


def switch_branch(p: np.ndarray) -> np.ndarray:
    """Turn ``p = vec4(r* r_d)`` into the switching error **in place** (:func:`branch_offset`); return it.

    Examples
    --------
    >>> switch_branch(np.array([-1.0, 0.0, 0.0, 0.0]))  # r = -r_d: the same rotation
    array([0., 0., 0., 0.])
    """
    p[0] += branch_offset(p[0])
    return p


def switching_rotation_error(r, r_d) -> np.ndarray:
    """The switching rotation error ``vec4(e)`` between ``r`` and ``r_d``::

        e = r* r_d - 1   if ||r* r_d - 1|| < ||r* r_d + 1||,   else   e = r* r_d + 1

    (the strict ``<`` of the paper and the original code: a half turn away, where
    both norms are ``sqrt(2)``, takes ``r* r_d + 1``).

    Parameters
    ----------
    r, r_d : array_like, shape (4,)
        Current and desired rotation ``[w, x, y, z]``; both are normalised.

    Returns
    -------
    numpy.ndarray, shape (4,)
        ``vec4(e)``; zero exactly when ``r = +/- r_d``.

    Raises
    ------
    ValueError
        If ``r`` or ``r_d`` is not a finite, non-zero quaternion.

    Examples
    --------
    >>> r_d = quat.from_axis_angle([0, 0, 1], 0.2)
    >>> bool(np.allclose(switching_rotation_error(-r_d, r_d), 0.0))
    True
    """
    r = as_unit_quaternion(r, "r")
    return switch_branch(rotation_error_map(r_d) @ r)


def switching_error_jacobian(r_d, J_r) -> np.ndarray:
    """``J_e = H-(r_d) C4 J_r``, the 4 x n Jacobian of :func:`switching_rotation_error`.

    The same for both branches: ``e = vec4(r* r_d) -/+ 1`` and the constant has no
    derivative. ``J_r`` is the Jacobian of ``vec4(r)`` for the sign of ``r`` the
    error uses (e.g. ``fkine(q).rotation`` and ``rotation_jacobian(q)`` together).

    Examples
    --------
    >>> J_e = switching_error_jacobian([1, 0, 0, 0], np.eye(4)[:, :2])
    >>> J_e.shape
    (4, 2)
    """
    J_r = np.asarray(J_r, dtype=float)
    if J_r.ndim != 2 or J_r.shape[0] != 4:
        raise ValueError(f"J_r must be the 4 x n Jacobian of vec4(r), got shape {J_r.shape}")
    return rotation_error_map(r_d) @ J_r


def rotation_angle_error(r, r_d) -> float:
    """The angle (rad, in ``[0, pi]``) of the rotation between ``r`` and ``r_d``: ``2 acos |<r, r_d>|``.

    Examples
    --------
    >>> round(rotation_angle_error([1, 0, 0, 0], quat.from_axis_angle([1, 0, 0], 0.5)), 12)
    0.5
    """
    c = abs(float(as_unit_quaternion(r, "r") @ as_unit_quaternion(r_d, "r_d")))
    return 2.0 * math.acos(min(1.0, c))
