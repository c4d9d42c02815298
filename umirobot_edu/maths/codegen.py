"""The closed-form code generated from the symbolic kinematics, for :class:`~umirobot_edu.maths.umirobot.UMIRobot`.

The model of :mod:`umirobot_edu.maths.symbolic` becomes plain Python: common
subexpressions are eliminated once and printed as straight-line float code,
several times faster for one configuration than numpy (no array allocation per
operation). The result is ``umirobot_edu/maths/_generated.py``, committed, and
regenerated with::

    python -m umirobot_edu.maths.codegen

A test checks that the committed file is what this module generates.

What the generated module holds, per named table ``name``:

- ``name_fk_jacobians(q0, ..., q4)``: ``FK_JACOBIANS_SIZE`` floats in the order of the
  slices ``TRANSLATION`` (t, 3), ``ROTATION`` (r, 4), ``TRANSLATION_JACOBIAN`` and
  ``ROTATION_JACOBIAN`` (4 x 5 each, row-major: ``JACOBIAN_SHAPE``);
- ``name_fk(q0, ..., q4)``: the first ``FK_SIZE`` of them (t, r);
- ``name_fk_batch(q, out)``: t, r of every row of ``q`` (N, 5) into ``out`` (N, ``FK_SIZE``);
- ``name_pose_jacobians(q)`` and ``name_pose(q)``: the same results as numpy arrays,
  ``(t, r, J_t, J_r)`` and ``(t, r)``, for ``q`` a float64 array (5,) of finite angles,
  and ``None`` for any other ``q`` (the caller checks and converts it, then calls again);
- ``FUNCTIONS``: :meth:`DHTable.fingerprint` -> the five functions.

What :class:`~umirobot_edu.maths.umirobot.UMIRobot` needs for speed is all here, so that
its own code stays plain: the angles taken from ``q`` with one ``tolist`` and checked with
one sum (inf and NaN propagate through it), and the results turned into numpy with one
``struct`` pack into a fresh buffer, ``t``, ``r``, ``J_t`` and ``J_r`` being arrays over its
parts (about half the time of ``np.array`` of the floats and views of that).
"""
from __future__ import annotations

import ast
import math
import re
from pathlib import Path

import sympy as sp

from .dh import DHTable
from .symbolic import exact, exact_length, symbolic_product
from .umirobot import UMIROBOT_DH, UMIROBOT_PAPER_DH

__all__ = ["generate_source", "output_layout", "GENERATED_PATH"]


def _half_angle_model(dh: DHTable):
    """The pose (t, r) as polynomials in ``c_i = cos(h_i)``, ``s_i = sin(h_i)``,
    ``h_i = (theta_i + q_i)/2``: what the batched code evaluates.

    ``cos(theta_i + q_i) = c_i^2 - s_i^2`` and ``sin(theta_i + q_i) = 2 s_i c_i``, so ten
    sines and cosines feed everything.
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
        d, a = exact_length(dh.d[i]), exact_length(dh.a[i])
        A = sp.Matrix([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d], [0, 0, 0, 1]])
        T = T * A
        r = symbolic_product(r, (c[i], 0, 0, s[i]))
        r = symbolic_product(r, (sp.cos(al / 2), sp.sin(al / 2), 0, 0))
    return c, s, [T[0, 3], T[1, 3], T[2, 3]], list(r)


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
        self._shown: dict[sp.Expr, str] = {}
        self._op_counts: dict[sp.Expr, int] = {}

    def let(self, expr, named: bool = False) -> sp.Expr:
        """A variable for ``expr`` (or ``expr`` itself when it is a number times an atom,
        unless ``named``: then it is worth computing once for its many users)."""
        # irrational constants (sqrt(2)/2 of a quarter turn) become floats once, here
        expr = sp.sympify(expr).xreplace({sp.sqrt(2): sp.Float(math.sqrt(2.0), 17)})
        expr = sp.factor_terms(expr)  # 0.707*(a - b): one multiplication by the constant
        if expr.is_Atom or (not named and expr.is_Mul and len(expr.args) == 2 and expr.args[0].is_Number
                            and expr.args[1].is_Atom):
            return expr
        if expr in self._known:
            return self._known[expr]
        if -expr in self._known:  # e.g. z_2 = -z_1 on the UMIRobot: reuse, negated
            return -self._known[-expr]
        if expr.could_extract_minus_sign():
            # keep the variable positive and the sign symbolic: sympy folds it into the
            # users (a - b instead of a + (-b)), which saves a float negation each time
            return -self.let(-expr, named)
        name = next(self._names)
        self.lines.append((name, expr))
        self._known[expr] = name
        return name

    def show(self, expr) -> str:
        if expr not in self._shown:  # source() prints the same expressions many times
            # x*x is cheaper than x**2 for Python floats
            self._shown[expr] = re.sub(r"\b(\w+)\*\*2\b", r"\1*\1", self.printer.doprint(expr))
        return self._shown[expr]

    def _ops(self, expr) -> int:
        """Float operations of one printed expression (constants are folded by Python)."""
        if expr not in self._op_counts:
            tree = ast.parse(self.show(expr), mode="eval")
            self._op_counts[expr] = sum(
                isinstance(n, ast.BinOp) or (isinstance(n, ast.UnaryOp) and not isinstance(n.operand, ast.Constant))
                for n in ast.walk(tree))
        return self._op_counts[expr]

    def _cost(self, lines, outputs) -> int:
        return sum(self._ops(e) for _, e in lines) + sum(self._ops(e) for e in outputs)

    @staticmethod
    def _flip(lines, outputs, name):
        """The program with variable ``name`` holding minus its value (users adjusted)."""
        swap = {name: -name}
        lines = [(n, -e if n == name else e.xreplace(swap)) for n, e in lines]
        return lines, [sp.sympify(e).xreplace(swap) for e in outputs]

    def source(self, outputs: list[sp.Expr]) -> tuple[list[str], str]:
        """The assignments that the outputs need (dead ones dropped) and the outputs, comma-separated.

        Variables that the outputs use negated are flipped (``x = b - a`` instead of
        ``x = a - b`` and ``-x`` at the end) whenever that makes the program shorter.
        """
        outputs = [sp.sympify(e) for e in outputs]
        needed = set().union(*(e.free_symbols for e in outputs))
        kept = []
        for name, expr in reversed(self.lines):
            if name in needed:
                kept.append((name, expr))
                needed |= expr.free_symbols
        lines = list(reversed(kept))
        cost = self._cost(lines, outputs)
        negated = [(-e) for e in outputs if e.could_extract_minus_sign() and (-e).is_Symbol]
        for name in dict.fromkeys(negated):  # in order, once each
            flipped = self._flip(lines, outputs, name)
            flipped_cost = self._cost(*flipped)
            if flipped_cost < cost:
                (lines, outputs), cost = flipped, flipped_cost
        body = [f"    {name} = {self.show(expr)}" for name, expr in lines]
        return body, ", ".join(self.show(e) for e in outputs)


def _float_printer():
    """sympy's Python printer, writing sums with their positive terms first.

    ``x1*x2 - x3*x4`` is three float operations; sympy's own order may give
    ``-x3*x4 + x1*x2``, four (Python negates ``x3`` first).
    """
    from sympy.printing.precedence import precedence
    from sympy.printing.pycode import PythonCodePrinter  # imported here: only the generator needs it

    class FloatPrinter(PythonCodePrinter):
        def _print_Add(self, expr, order=None):
            terms = self._as_ordered_terms(expr, order=order)
            plus = [t for t in terms if not t.could_extract_minus_sign()]
            minus = [-t for t in terms if t.could_extract_minus_sign()]
            if not plus:
                return super()._print_Add(expr, order)
            prec = precedence(expr)
            text = self.parenthesize(plus[0], prec)
            text += "".join(" + " + self.parenthesize(t, prec) for t in plus[1:])
            return text + "".join(" - " + self.parenthesize(t, prec + 1) for t in minus)

    return FloatPrinter({"fully_qualified_modules": False})


def _scalar_functions(dh: DHTable, name: str, array_name: str, jacobians: bool = True) -> tuple[str, str]:
    """FK and both Jacobians as float code, built with the geometric formulas::

        p_i, z_i  from  R_i = R_{i-1} Rz(theta_i + q_i) Rx(alpha_i)
        J_t[:, i] = [0; z_{i-1} x (t - p_{i-1})],   J_r[:, i] = 1/2 H-(r) [0; z_{i-1}]

    What keeps it short (each float operation costs ~20 ns in Python): the DH
    constants folded by sympy, common subexpressions named once, signs kept
    symbolic (``b - a`` rather than ``-(a - b)``), the rx(alpha) factors
    ``cos(alpha/2)`` applied once at the end, and ``1/2 r`` named once for ``J_r``.

    Two functions of the same program: ``name(q0, ..., q4)``, the floats, and
    ``array_name(q)``, the same as numpy arrays (see :func:`_array_function`).
    """
    prog = _Program(_float_printer())
    n = dh.n_joints
    c = sp.symbols(f"c0:{n}", real=True)
    s = sp.symbols(f"s0:{n}", real=True)
    R = sp.eye(3)
    p = sp.zeros(3, 1)
    r = [sp.Integer(1), sp.Integer(0), sp.Integer(0), sp.Integer(0)]
    scale = sp.Integer(1)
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
        d, a = exact_length(dh.d[i]), exact_length(dh.a[i])
        p = sp.Matrix([prog.let(p[k] + a * Rz[k, 0] + d * Rz[k, 2]) for k in range(3)])
        al = exact(dh.alpha[i])
        Rx = sp.Matrix([[1, 0, 0], [0, sp.cos(al), -sp.sin(al)], [0, sp.sin(al), sp.cos(al)]])
        R = sp.Matrix(3, 3, [prog.let(e) for e in Rz * Rx])
        r = [prog.let(e) for e in symbolic_product(r, (c[i], 0, 0, s[i]))]
        # rx(alpha) = cos(alpha/2) (1 + i tan(alpha/2)): the factor cos(alpha/2) goes into
        # `scale`, applied once at the end (a quarter turn's 0.707 would cost 4 products per joint)
        ca, sa = sp.cos(al / 2), sp.sin(al / 2)
        if ca == 0:
            r = [prog.let(e) for e in symbolic_product(r, (0, sa, 0, 0))]
        else:
            scale *= ca
            r = [prog.let(e) for e in symbolic_product(r, (1, sp.nsimplify(sa / ca), 0, 0))]
    t = list(p)
    # r itself and 1/2 r (once, not in each of the 20 J_r entries), both scaled
    half_r = [prog.let(scale / 2 * e, named=True) for e in r]
    r = [prog.let(scale * e) for e in r]
    Jt = [[sp.Integer(0)] * n, [], [], []]
    Jr = [[], [], [], []]
    for i in range(n):
        z, o = axes[i], origins[i]
        dt = [prog.let(t[k] - o[k]) for k in range(3)]
        cross = (z[1] * dt[2] - z[2] * dt[1], z[2] * dt[0] - z[0] * dt[2], z[0] * dt[1] - z[1] * dt[0])
        for k in range(3):
            Jt[k + 1].append(prog.let(cross[k]))
        col = symbolic_product((0, z[0], z[1], z[2]), half_r)  # 1/2 z r
        for k in range(4):
            Jr[k].append(prog.let(col[k]))
    args = ", ".join(f"q{i}" for i in range(n))
    lines = [f"def {name}({args}):"]
    if jacobians:
        outs = t + r + [e for row in Jt for e in row] + [e for row in Jr for e in row]
        lines.append('    """FK_JACOBIANS_SIZE floats: TRANSLATION, ROTATION, TRANSLATION_JACOBIAN, ROTATION_JACOBIAN."""')
    else:  # the same program; unused lines (the Jacobians) are dropped
        outs = t + r
        lines.append('    """FK_SIZE floats: TRANSLATION, ROTATION."""')
    body, values = prog.source(outs)
    body = _half_angles(dh, "", "q") + body
    floats = "\n".join(lines + body + [f"    return ({values},)"])
    return floats, _array_function(array_name, n, jacobians, body, values)


def _array_function(name: str, n: int, jacobians: bool, body: list[str], values: str) -> str:
    """``name(q)``: the float code's ``body`` on the angles of ``q``, its ``values`` as arrays.

    ``q`` is taken as it is when it is a float64 array (n,) of finite angles (one
    ``tolist``; one sum tests them all, as inf and NaN propagate through it, and a sum
    that overflows is tested angle by angle); any other ``q`` gives ``None``. The values
    are packed into a fresh buffer (one ``struct`` pack) and ``t``, ``r`` (and ``J_t``,
    ``J_r``) returned as arrays over its parts: about half the time of ``np.array`` of
    the values and views of that.
    """
    layout = output_layout(n)
    results = [("t", layout["TRANSLATION"], (3,)), ("r", layout["ROTATION"], (4,))]
    if jacobians:
        results += [("J_t", layout["TRANSLATION_JACOBIAN"], layout["JACOBIAN_SHAPE"]),
                    ("J_r", layout["ROTATION_JACOBIAN"], layout["JACOBIAN_SHAPE"])]
    angles = [f"q{i}" for i in range(n)]
    views = ", ".join(f"ndarray({shape!r}, _DOUBLE, buf, {8 * part.start})" for _, part, shape in results)
    return "\n".join([
        f"def {name}(q):",
        f'    """({", ".join(label for label, _, _ in results)}) at q as arrays over one fresh buffer, for q a float64',
        '    array (N_JOINTS,) of finite angles; None for any other q (check and convert it, then call again)."""',
        "    if type(q) is not ndarray or q.shape != (N_JOINTS,) or q.dtype != _DOUBLE:",
        "        return None",
        f"    {', '.join(angles)}, = q.tolist()",
        f"    if not isfinite({' + '.join(angles)}) and not all(map(isfinite, ({', '.join(angles)},))):",
        "        return None",
        *body,
        f"    buf = bytearray({'_PACK_FK_JACOBIANS' if jacobians else '_PACK_FK'}({values}))",
        f"    return ({views})",
    ])


def _batch_function(dh: DHTable, name: str) -> str:
    from sympy.printing.numpy import NumPyPrinter

    c, s, t, r = _half_angle_model(dh)
    body, outs = _straight_line(t + r, NumPyPrinter({"fully_qualified_modules": True}))
    lines = [f"def {name}(q, out):"]
    lines.append('    """Batched pose of q (N, N_JOINTS) into out (N, FK_SIZE) = [t, r] per row."""')
    lines.append("    " + ", ".join(f"q{i}" for i in range(dh.n_joints)) + ("," if dh.n_joints == 1 else "") + " = q.T")
    lines += _half_angles(dh, "numpy.", "q") + body
    for i, o in enumerate(outs):
        lines.append(f"    out[:, {i}] = {o}")
    return "\n".join(lines)


#: What the array functions share: the dtype of their arrays and the packing of their values.
_ARRAY_HELPERS = """\
#: The array functions' dtype, and the packing of their values into one fresh buffer.
_DOUBLE = numpy.dtype(float)
_PACK_FK = struct.Struct(f"{FK_SIZE}d").pack
_PACK_FK_JACOBIANS = struct.Struct(f"{FK_JACOBIANS_SIZE}d").pack"""


def output_layout(n_joints: int) -> dict[str, object]:
    """Where each result sits in what the generated scalar functions return (a flat tuple).

    Examples
    --------
    >>> layout = output_layout(5)
    >>> layout["FK_JACOBIANS_SIZE"], layout["TRANSLATION_JACOBIAN"], layout["JACOBIAN_SHAPE"]
    (47, slice(7, 27, None), (4, 5))
    """
    jac = 4 * n_joints
    return {
        "N_JOINTS": n_joints,
        "FK_SIZE": 7,
        "FK_JACOBIANS_SIZE": 7 + 2 * jac,
        "TRANSLATION": slice(0, 3),
        "ROTATION": slice(3, 7),
        "TRANSLATION_JACOBIAN": slice(7, 7 + jac),
        "ROTATION_JACOBIAN": slice(7 + jac, 7 + 2 * jac),
        "JACOBIAN_SHAPE": (4, n_joints),
    }


def generate_source(tables: dict[str, DHTable] | None = None) -> str:
    """The source of ``_generated.py`` for the given named tables (default: the UMIRobot's two).

    Raises
    ------
    ValueError
        If the tables differ in their number of joints (the layout constants are shared).

    Examples
    --------
    One revolute joint turning a 0.2 m link: ``t = (0.2 cos q, 0.2 sin q, 0)``.

    >>> src = generate_source({"one": DHTable((0,), (0,), (0.2,), (0,), (-1,), (1,))})
    >>> namespace = {}
    >>> exec(src, namespace)
    >>> [round(v, 4) for v in namespace["one_fk"](math.pi / 2)]
    [0.0, 0.2, 0, 0.7071, 0, 0, 0.7071]
    """
    tables = tables or {"umirobot": UMIROBOT_DH, "umirobot_paper": UMIROBOT_PAPER_DH}
    sizes = {dh.n_joints for dh in tables.values()}
    if len(sizes) != 1:
        raise ValueError(f"all tables must have the same number of joints, got {sorted(sizes)}")
    layout = output_layout(sizes.pop())
    parts = [
        '"""Generated by umirobot_edu.maths.codegen: do not edit by hand.',
        "",
        "Closed-form forward kinematics and Jacobians of the UMIRobot's DH tables:",
        "straight-line float code (one configuration), the same results as numpy arrays",
        "(*_pose, *_pose_jacobians) and sympy.cse'd numpy code (a batch).",
        '"""',
        "# fmt: off",
        "import math",
        "import struct",
        "from math import cos, isfinite, sin, sqrt",
        "from types import SimpleNamespace",
        "",
        "import numpy",
        "from numpy import ndarray",
        "",
        "#: The number of joints of every table here.",
        f"N_JOINTS = {layout['N_JOINTS']!r}",
        "#: Every *_fk_jacobians function returns FK_JACOBIANS_SIZE floats, in the order of the slices below:",
        "#: t (3), r (4, [w, x, y, z]), J_t and J_r (JACOBIAN_SHAPE each, row-major).",
        f"FK_JACOBIANS_SIZE = {layout['FK_JACOBIANS_SIZE']!r}",
        "#: Every *_fk function returns the first FK_SIZE of them: t, r (and *_fk_batch writes them per row).",
        f"FK_SIZE = {layout['FK_SIZE']!r}",
        f"TRANSLATION = {layout['TRANSLATION']!r}",
        f"ROTATION = {layout['ROTATION']!r}",
        f"TRANSLATION_JACOBIAN = {layout['TRANSLATION_JACOBIAN']!r}",
        f"ROTATION_JACOBIAN = {layout['ROTATION_JACOBIAN']!r}",
        f"JACOBIAN_SHAPE = {layout['JACOBIAN_SHAPE']!r}",
        "",
        _ARRAY_HELPERS,
        "",
        "",
    ]
    registry = []
    for name, dh in tables.items():
        fk_jacobians, pose_jacobians = _scalar_functions(dh, f"{name}_fk_jacobians", f"{name}_pose_jacobians")
        fk, pose = _scalar_functions(dh, f"{name}_fk", f"{name}_pose", jacobians=False)
        for source in (fk_jacobians, fk, _batch_function(dh, f"{name}_fk_batch"), pose_jacobians, pose):
            parts += [source, "", ""]
        registry.append(
            f"    {dh.fingerprint()!r}: SimpleNamespace(fk={name}_fk, fk_jacobians={name}_fk_jacobians, "
            f"fk_batch={name}_fk_batch, pose={name}_pose, pose_jacobians={name}_pose_jacobians),"
        )
    parts.append("#: DHTable.fingerprint() -> the generated functions of that table")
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
