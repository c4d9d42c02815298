"""Forward kinematics and Jacobians symbolically, with sympy: what lectures 08 and 09 build step by step.

:func:`symbolic_dh_transform` is one DH transform, :func:`symbolic_fkine`
multiplies them, :func:`symbolic_pose` gives the translation and the rotation
quaternion as expressions in ``q0 .. q4``, and :func:`symbolic_jacobians`
differentiates those exactly (``sympy.diff``, no finite differences).
:mod:`umirobot_edu.maths.codegen` turns the same model into the fast code the
library runs.
"""
from __future__ import annotations

import sympy as sp

from .dh import DHTable
from .umirobot import UMIROBOT_DH

__all__ = [
    "exact", "exact_length", "joint_symbols", "symbolic_product",
    "symbolic_dh_transform", "symbolic_fkine", "symbolic_pose", "symbolic_jacobians",
]


def exact(value: float) -> sp.Expr:
    """An angle as an exact multiple of pi when it is one (``-pi/2``), else the float.

    Examples
    --------
    >>> exact(-1.5707963267948966), exact(3.141592653589793), exact(0.3)
    (-pi/2, pi, 0.300000000000000)
    """
    ratio = sp.nsimplify(value / float(sp.pi), tolerance=1e-12, rational=True)
    if ratio.q <= 12 and abs(float(ratio) * float(sp.pi) - value) < 1e-12:
        return ratio * sp.pi
    return sp.Float(repr(float(value)))


def exact_length(value: float) -> sp.Expr:
    """A length in metres: an exact zero, else the float as written (``0.0245``).

    Examples
    --------
    >>> exact_length(0.0), exact_length(0.0245)
    (0, 0.0245000000000000)
    """
    return sp.Integer(0) if value == 0 else sp.Float(repr(float(value)))


def joint_symbols(n: int = 5) -> tuple[sp.Symbol, ...]:
    """The joint variables ``q0 .. q{n-1}`` (real).

    Examples
    --------
    >>> joint_symbols(3)
    (q0, q1, q2)
    """
    return sp.symbols(f"q0:{n}", real=True)


def symbolic_product(a, b) -> tuple:
    """The Hamilton product ``a b`` of two quaternions given as 4 expressions ``(w, x, y, z)``::

        a b = (a_w b_w - a_v . b_v) + (a_w b_v + b_w a_v + a_v x b_v)

    Examples
    --------
    >>> c, s = sp.symbols("c s")
    >>> symbolic_product((c, 0, 0, s), (c, 0, 0, s))  # rz(h) rz(h)
    (c**2 - s**2, 0, 0, 2*c*s)
    """
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def symbolic_dh_transform(theta, d, a, alpha) -> sp.Matrix:
    """``Rz(theta) Tz(d) Tx(a) Rx(alpha)`` as a sympy 4x4 matrix (standard DH).

    Examples
    --------
    >>> q = sp.Symbol("q")
    >>> symbolic_dh_transform(q, 0, sp.Symbol("a"), -sp.pi / 2)
    Matrix([
    [cos(q),  0, -sin(q), a*cos(q)],
    [sin(q),  0,  cos(q), a*sin(q)],
    [     0, -1,       0,        0],
    [     0,  0,       0,        1]])
    """
    ct, st = sp.cos(theta), sp.sin(theta)
    ca, sa = sp.cos(alpha), sp.sin(alpha)
    return sp.Matrix(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0, sa, ca, d],
            [0, 0, 0, 1],
        ]
    )


def symbolic_fkine(dh: DHTable = UMIROBOT_DH, q=None) -> tuple[list[sp.Matrix], sp.Matrix]:
    """The joint transforms ``A_i(q_i)`` and their product ``T = A_1 ... A_n``.

    Examples
    --------
    >>> A, T = symbolic_fkine()
    >>> len(A), A[0][2, 3], sp.simplify(T[2, 3].subs({s: 0 for s in joint_symbols()}))
    (5, 0.0245000000000000, 0.105800000000000)
    """
    q = joint_symbols(dh.n_joints) if q is None else q
    A = [
        symbolic_dh_transform(exact(th) + qi, exact_length(d), exact_length(a), exact(al))
        for qi, th, d, a, al in zip(q, dh.theta, dh.d, dh.a, dh.alpha)
    ]
    T = sp.eye(4)
    for Ai in A:
        T = T * Ai
    return A, T


def symbolic_pose(dh: DHTable = UMIROBOT_DH, q=None) -> tuple[list[sp.Expr], list[sp.Expr]]:
    """Translation ``t`` (3 expressions) and rotation ``r = prod rz(theta_i+q_i) rx(alpha_i)``
    (4 expressions ``[w, x, y, z]``) of the flange.

    Examples
    --------
    >>> t, r = symbolic_pose()
    >>> q0 = joint_symbols()[0]
    >>> [round(float(e.subs({s: 0 for s in joint_symbols()})), 4) for e in t + r]
    [0.1652, 0.0, 0.1058, 0.5, 0.5, -0.5, 0.5]
    """
    q = joint_symbols(dh.n_joints) if q is None else q
    _, T = symbolic_fkine(dh, q)
    t = [T[0, 3], T[1, 3], T[2, 3]]
    r = (sp.Integer(1), sp.Integer(0), sp.Integer(0), sp.Integer(0))
    for qi, th, al in zip(q, dh.theta, dh.alpha):
        half = (exact(th) + qi) / 2
        r = symbolic_product(r, (sp.cos(half), 0, 0, sp.sin(half)))
        r = symbolic_product(r, (sp.cos(exact(al) / 2), sp.sin(exact(al) / 2), 0, 0))
    return t, list(r)


def symbolic_jacobians(dh: DHTable = UMIROBOT_DH, q=None) -> tuple[sp.Matrix, sp.Matrix]:
    """``J_t = d vec4(t)/dq`` and ``J_r = d vec4(r)/dq`` (4 x n each) by differentiation.

    Examples
    --------
    >>> Jt, Jr = symbolic_jacobians()
    >>> Jt.shape, Jr.shape, Jt[0, :].is_zero_matrix
    ((4, 5), (4, 5), True)
    """
    q = joint_symbols(dh.n_joints) if q is None else q
    t, r = symbolic_pose(dh, q)
    Jt = sp.Matrix([[0] * len(q)] + [[sp.diff(ti, qj) for qj in q] for ti in t])
    Jr = sp.Matrix([[sp.diff(ri, qj) for qj in q] for ri in r])
    return Jt, Jr
