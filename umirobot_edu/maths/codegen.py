"""Symbolic forward kinematics with sympy, and the closed-form code it generates.

The lectures use the first half step by step: :func:`symbolic_dh_transform`
is one DH transform, :func:`symbolic_fkine` multiplies them, and
:func:`symbolic_pose` gives the translation and rotation quaternion as
expressions in ``q_0 .. q_4``. Differentiating those expressions gives the
analytic Jacobians exactly (``sympy.diff``, no finite differences).

The second half turns the expressions into plain Python: common
subexpressions are eliminated once (``sympy.cse``) and printed as straight-line
float code, which is several times faster for one configuration than numpy
(no array allocation per operation). The result is
``umirobot_edu/maths/_generated.py``, committed, and regenerated with::

    python -m umirobot_edu.maths.codegen

A test checks that the committed file is what this module generates.
"""
from __future__ import annotations

import math
import re
from pathlib import Path

import sympy as sp

from .kinematics import UMIROBOT_DH, UMIROBOT_PAPER_DH, DHTable, _table_key

__all__ = ["symbolic_dh_transform", "symbolic_fkine", "symbolic_pose", "symbolic_jacobians", "generate_source"]


def exact(value: float) -> sp.Expr:
    """An angle as an exact multiple of pi when it is one (``-pi/2``), else a float."""
    ratio = sp.nsimplify(value / float(sp.pi), tolerance=1e-12, rational=True)
    if ratio.q <= 12 and abs(float(ratio) * float(sp.pi) - value) < 1e-12:
        return ratio * sp.pi
    return sp.Float(repr(float(value)))


def _length(value: float) -> sp.Expr:
    """A length in metres: exact zero, else the float as written (0.0245)."""
    return sp.Integer(0) if value == 0 else sp.Float(repr(float(value)))


def joint_symbols(n: int = 5) -> tuple[sp.Symbol, ...]:
    """The joint variables ``q0 .. q{n-1}`` (real)."""
    return sp.symbols(f"q0:{n}", real=True)


def symbolic_dh_transform(theta, d, a, alpha) -> sp.Matrix:
    """``Rz(theta) Tz(d) Tx(a) Rx(alpha)`` as a sympy 4x4 matrix (standard DH)."""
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
    """The joint transforms ``A_i(q_i)`` and their product ``T = A_1 ... A_n``."""
    q = joint_symbols(dh.n_joints) if q is None else q
    A = [
        symbolic_dh_transform(exact(th) + qi, _length(d), _length(a), exact(al))
        for qi, th, d, a, al in zip(q, dh.theta, dh.d, dh.a, dh.alpha)
    ]
    T = sp.eye(4)
    for Ai in A:
        T = T * Ai
    return A, T


def _qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def symbolic_pose(dh: DHTable = UMIROBOT_DH, q=None) -> tuple[list[sp.Expr], list[sp.Expr]]:
    """Translation ``t`` (3 expressions) and rotation ``r = prod rz(theta_i+q_i) rx(alpha_i)``
    (4 expressions ``[w, x, y, z]``) of the flange."""
    q = joint_symbols(dh.n_joints) if q is None else q
    _, T = symbolic_fkine(dh, q)
    t = [T[0, 3], T[1, 3], T[2, 3]]
    r = (sp.Integer(1), sp.Integer(0), sp.Integer(0), sp.Integer(0))
    for qi, th, al in zip(q, dh.theta, dh.alpha):
        half = (exact(th) + qi) / 2
        r = _qmul(r, (sp.cos(half), 0, 0, sp.sin(half)))
        r = _qmul(r, (sp.cos(exact(al) / 2), sp.sin(exact(al) / 2), 0, 0))
    return t, list(r)


def symbolic_jacobians(dh: DHTable = UMIROBOT_DH, q=None) -> tuple[sp.Matrix, sp.Matrix]:
    """``J_t = d vec4(t)/dq`` and ``J_r = d vec4(r)/dq`` (4 x n each) by differentiation."""
    q = joint_symbols(dh.n_joints) if q is None else q
    t, r = symbolic_pose(dh, q)
    Jt = sp.Matrix([[0] * len(q)] + [[sp.diff(ti, qj) for qj in q] for ti in t])
    Jr = sp.Matrix([[sp.diff(ri, qj) for qj in q] for ri in r])
    return Jt, Jr


def _half_angle_model(dh: DHTable):
    """Pose and Jacobians as polynomials in ``c_i = cos(h_i)``, ``s_i = sin(h_i)``,
    ``h_i = (theta_i + q_i)/2``.

    ``cos(theta_i + q_i) = c_i^2 - s_i^2`` and ``sin(theta_i + q_i) = 2 s_i c_i``, so ten
    sines and cosines feed everything; ``d/dq_i`` is ``-s_i/2 d/dc_i + c_i/2 d/ds_i``.
    """
    n = dh.n_joints
    c = sp.symbols(f"c0:{n}", real=True)
    s = sp.symbols(f"s0:{n}", real=True)
    T = sp.eye(4)
    r = (sp.Integer(1), sp.Integer(0), sp.Integer(0), sp.Integer(0))
    for i in range(n):
        al = exact(dh.alpha[i])
        ca, sa = sp.cos(al), sp.sin(al)
        ct, st = c[i] ** 2 - s[i] ** 2, 2 * s[i] * c[i]
        d, a = _length(dh.d[i]), _length(dh.a[i])
        A = sp.Matrix([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d], [0, 0, 0, 1]])
        T = T * A
        r = _qmul(r, (c[i], 0, 0, s[i]))
        r = _qmul(r, (sp.cos(al / 2), sp.sin(al / 2), 0, 0))
    t = [T[0, 3], T[1, 3], T[2, 3]]

    def d_dq(expr, i):
        return -s[i] / 2 * sp.diff(expr, c[i]) + c[i] / 2 * sp.diff(expr, s[i])

    Jt = [[sp.Integer(0)] * n] + [[d_dq(ti, j) for j in range(n)] for ti in t]
    Jr = [[d_dq(ri, j) for j in range(n)] for ri in r]
    return c, s, list(t), list(r), Jt, Jr


def _straight_line(exprs: list[sp.Expr], printer) -> tuple[list[str], list[str]]:
    """Assignments of the common subexpressions of ``exprs`` and the reduced outputs."""
    replacements, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("x"), optimizations="basic")
    lines = [f"    {sym} = {printer.doprint(expr)}" for sym, expr in replacements]
    return lines, [printer.doprint(e) for e in reduced]


def _half_angles(dh: DHTable, module: str, q: str) -> list[str]:
    lines = []
    for i, th in enumerate(dh.theta):
        h = f"0.5 * {q}{i}" if th == 0 else f"0.5 * ({q}{i} + {float(th)!r})"
        lines.append(f"    h{i} = {h}")
        lines.append(f"    c{i} = {module}cos(h{i})")
        lines.append(f"    s{i} = {module}sin(h{i})")
    return lines


class _Program:
    """A straight-line program: each non-trivial expression gets its own variable.

    Building the kinematics step by step through ``let`` keeps every
    intermediate small (no expression swell), and sympy folds the constants
    of the DH table (``cos(-pi/2) = 0``) as it goes.
    """

    def __init__(self, printer):
        self.printer = printer
        self.lines: list[str] = []
        self._names = sp.numbered_symbols("x")
        self._known: dict[sp.Expr, sp.Symbol] = {}  # expression -> its variable (and -expression)

    def let(self, expr) -> sp.Expr:
        # irrational constants (sqrt(2)/2 of a quarter turn) become floats once, here
        expr = sp.sympify(expr).xreplace({sp.sqrt(2): sp.Float(math.sqrt(2.0), 17)})
        expr = sp.factor_terms(expr)  # 0.707*(a - b): one multiplication by the constant
        if expr.is_Atom or (expr.is_Mul and len(expr.args) == 2 and expr.args[0].is_Number and expr.args[1].is_Atom):
            return expr
        if expr in self._known:
            return self._known[expr]
        if -expr in self._known:  # e.g. z_2 = -z_1 on the UMIRobot: reuse, negated
            return -self._known[-expr]
        name = next(self._names)
        self.lines.append((name, expr))
        self._known[expr] = name
        return name

    def source(self, outputs: list[sp.Expr]) -> tuple[list[str], str]:
        """The assignments that the outputs need (dead ones dropped) and the return tuple."""
        needed = set().union(*(sp.sympify(e).free_symbols for e in outputs))
        kept = []
        for name, expr in reversed(self.lines):
            if name in needed:
                kept.append((name, expr))
                needed |= expr.free_symbols
        def show(e):
            # x*x is cheaper than x**2 for Python floats
            return re.sub(r"\b(\w+)\*\*2\b", r"\1*\1", self.printer.doprint(e))
        body = [f"    {name} = {show(expr)}" for name, expr in reversed(kept)]
        return body, "    return (" + ", ".join(show(e) for e in outputs) + ",)"


def _scalar_function(dh: DHTable, name: str, jacobians: bool = True) -> str:
    """FK and both Jacobians as float code, built with the geometric formulas::

        p_i, z_i  from  R_i = R_{i-1} Rz(theta_i + q_i) Rx(alpha_i)
        J_t[:, i] = [0; z_{i-1} x (t - p_{i-1})],   J_r[:, i] = 1/2 H-(r) [0; z_{i-1}]
    """
    from sympy.printing.pycode import PythonCodePrinter

    prog = _Program(PythonCodePrinter({"fully_qualified_modules": False}))
    n = dh.n_joints
    c = sp.symbols(f"c0:{n}", real=True)
    s = sp.symbols(f"s0:{n}", real=True)
    R = sp.eye(3)
    p = sp.zeros(3, 1)
    r = [sp.Integer(1), sp.Integer(0), sp.Integer(0), sp.Integer(0)]
    axes, origins = [], []
    for i in range(n):
        axes.append(R[:, 2])
        origins.append(p)
        ct = prog.let(c[i] ** 2 - s[i] ** 2)
        st = prog.let(2 * c[i] * s[i])
        # R Rz(theta + q): only the first two columns change
        col0 = [prog.let(ct * R[k, 0] + st * R[k, 1]) for k in range(3)]
        col1 = [prog.let(-st * R[k, 0] + ct * R[k, 1]) for k in range(3)]
        Rz = sp.Matrix([[col0[k], col1[k], R[k, 2]] for k in range(3)])
        d, a = _length(dh.d[i]), _length(dh.a[i])
        p = sp.Matrix([prog.let(p[k] + a * Rz[k, 0] + d * Rz[k, 2]) for k in range(3)])
        al = exact(dh.alpha[i])
        Rx = sp.Matrix([[1, 0, 0], [0, sp.cos(al), -sp.sin(al)], [0, sp.sin(al), sp.cos(al)]])
        R = sp.Matrix(3, 3, [prog.let(e) for e in Rz * Rx])
        r = [prog.let(e) for e in _qmul(r, (c[i], 0, 0, s[i]))]
        r = [prog.let(e) for e in _qmul(r, (sp.cos(al / 2), sp.sin(al / 2), 0, 0))]
    t = list(p)
    half_r = [prog.let(e / 2) for e in r]
    Jt = [[sp.Integer(0)] * n, [], [], []]
    Jr = [[], [], [], []]
    for i in range(n):
        z, o = axes[i], origins[i]
        dt = [prog.let(t[k] - o[k]) for k in range(3)]
        cross = (z[1] * dt[2] - z[2] * dt[1], z[2] * dt[0] - z[0] * dt[2], z[0] * dt[1] - z[1] * dt[0])
        for k in range(3):
            Jt[k + 1].append(prog.let(cross[k]))
        col = _qmul((0, z[0], z[1], z[2]), half_r)  # 1/2 z r
        for k in range(4):
            Jr[k].append(prog.let(col[k]))
    lines = [f"def {name}(q0, q1, q2, q3, q4):"]
    if jacobians:
        outs = t + r + [e for row in Jt for e in row] + [e for row in Jr for e in row]
        lines.append('    """t (3), r (4), J_t (20, row-major), J_r (20, row-major): 47 floats."""')
    else:  # the same program; unused lines (the Jacobians) are dropped
        outs = t + r
        lines.append('    """t (3), r (4): 7 floats."""')
    body, ret = prog.source(outs)
    lines += _half_angles(dh, "", "q") + body + [ret]
    return "\n".join(lines)


def _batch_function(dh: DHTable, name: str) -> str:
    from sympy.printing.numpy import NumPyPrinter

    c, s, t, r, _, _ = _half_angle_model(dh)
    body, outs = _straight_line(t + r, NumPyPrinter({"fully_qualified_modules": True}))
    lines = [f"def {name}(q, out):"]
    lines.append('    """Batched pose of q (N, 5) into out (N, 7) = [t, r] per row."""')
    lines.append("    q0, q1, q2, q3, q4 = q.T")
    lines += _half_angles(dh, "numpy.", "q") + body
    for i, o in enumerate(outs):
        lines.append(f"    out[:, {i}] = {o}")
    return "\n".join(lines)


def generate_source(tables: dict[str, DHTable] | None = None) -> str:
    """The source of ``_kinematics_generated.py`` for the given named tables."""
    tables = tables or {"umirobot": UMIROBOT_DH, "umirobot_paper": UMIROBOT_PAPER_DH}
    parts = [
        '"""Generated by umirobot_edu.maths.codegen: do not edit by hand.',
        "",
        "Closed-form forward kinematics and Jacobians of the UMIRobot's DH tables,",
        "with common subexpressions eliminated by sympy.cse.",
        '"""',
        "# fmt: off",
        "import math",
        "from math import cos, sin, sqrt",
        "from types import SimpleNamespace",
        "",
        "import numpy",
        "",
    ]
    registry = []
    for name, dh in tables.items():
        parts.append(_scalar_function(dh, f"{name}_fk_jacobians"))
        parts.append("")
        parts.append("")
        parts.append(_scalar_function(dh, f"{name}_fk", jacobians=False))
        parts.append("")
        parts.append("")
        batch = _batch_function(dh, f"{name}_fk_batch")
        parts.append(batch)
        parts.append("")
        parts.append("")
        registry.append(
            f"    {_table_key(dh)!r}: SimpleNamespace(fk={name}_fk, fk_jacobians={name}_fk_jacobians, "
            f"fk_batch={name}_fk_batch),"
        )
    parts.append("#: DH table fingerprint -> generated functions")
    parts.append("FUNCTIONS = {")
    parts.extend(registry)
    parts.append("}")
    return "\n".join(parts) + "\n"


GENERATED_PATH = Path(__file__).with_name("_generated.py")


def main() -> None:  # pragma: no cover - run by hand
    GENERATED_PATH.write_text(generate_source())
    print(f"wrote {GENERATED_PATH}")


if __name__ == "__main__":  # pragma: no cover
    main()
