"""Type checking and compilation of proposition predicates.

A proposition is defined by a predicate over environment quantities and named
points, e.g. ``x >= B`` or ``near(A, 0.8)``. Predicates are type-checked
(numbers, Booleans, points of a dimension) and compiled into a small tree of
closures that evaluates on scalars or on numpy arrays (a batch of envs) alike.
Nothing is ever ``eval``-ed.

The module also analyses simple predicates geometrically (intervals of one
quantity, discs around points) so that propositions that can never hold
together are found without the author declaring it.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from rmdsl.errors import SourceError
from rmdsl.syntax import ast

NUM, BOOL = "number", "Boolean"


def point_type(dim: int) -> str:
    """The type name of a point of ``dim`` coordinates."""
    return f"{dim}D point"


Values = Mapping[str, "np.ndarray | float"]
Evaluator = Callable[[Values], "np.ndarray | float | bool"]

# Plain operators work on Python floats and numpy arrays alike; on the scalar
# path of a single env they are several times faster than numpy ufuncs.
_COMPARE = {
    "<": operator.lt,
    "<=": operator.le,
    ">": operator.gt,
    ">=": operator.ge,
    "==": operator.eq,
    "!=": operator.ne,
}
_FUNCTIONS = ("dist", "near", "abs", "min", "max")


@dataclass(frozen=True, eq=False)
class Predicate:
    """A compiled, type-checked proposition predicate.

    Attributes:
        name: The proposition it defines.
        source: The predicate's source text.
        quantities: The environment quantities it reads.
        expr: The predicate's AST.
    """

    name: str
    source: str
    quantities: frozenset[str]
    expr: ast.Expr
    _fn: Evaluator

    def evaluate(self, values: Values) -> "np.ndarray | bool":
        """Evaluates on quantity values (scalars, or arrays for a batch).

        Raises:
            KeyError: A needed quantity is missing from ``values``.
        """
        missing = self.quantities - set(values)
        if missing:
            raise KeyError(f"proposition {self.name!r} needs {sorted(missing)} (have {sorted(values)})")
        out = self._fn(values)
        return np.asarray(out, dtype=bool) if np.ndim(out) else bool(out)


@dataclass(frozen=True)
class Scope:
    """What names mean inside predicates.

    Attributes:
        points: Point name -> coordinates (a tuple; 1D points have one).
        quantities: Known environment quantities, or ``None`` when the env is
            unknown (then any other name is taken to be a quantity).
        position: The position quantities (for ``dist``/``near``).
        props: Earlier propositions (name -> their predicate), usable by name.
    """

    points: Mapping[str, tuple[float, ...]]
    quantities: frozenset[str] | None
    position: tuple[str, ...]
    props: Mapping[str, Predicate]


class _Checker:
    def __init__(self, scope: Scope, text: str | None, filename: str | None) -> None:
        self.scope = scope
        self.text = text
        self.filename = filename
        self.used: set[str] = set()

    def error(self, node: ast.Expr, msg: str, hint: str | None = None) -> SourceError:
        return SourceError(msg, text=self.text, filename=self.filename, span=node.span, hint=hint)

    def expect(self, node: ast.Expr, want: str, got: str, what: str) -> None:
        if got != want:
            raise self.error(node, f"type error: {what} must be a {want}, not a {got}")

    def compile(self, node: ast.Expr) -> tuple[str, Evaluator]:
        match node:
            case ast.Number(value=v):
                return NUM, lambda _: v
            case ast.BoolLit(value=v):
                return BOOL, lambda _: v
            case ast.Name(name=n):
                return self.name(node, n)
            case ast.Unary(op="-", arg=a):
                t, f = self.compile(a)
                self.expect(a, NUM, t, "the operand of unary '-'")
                return NUM, lambda v: -f(v)
            case ast.Unary(op="!", arg=a):
                t, f = self.compile(a)
                self.expect(a, BOOL, t, "the operand of '!'")
                return BOOL, lambda v: f(v) ^ True  # `not` that also works elementwise
            case ast.Binary(op=op, left=a, right=b) if op in "&|":
                ta, fa = self.compile(a)
                tb, fb = self.compile(b)
                self.expect(a, BOOL, ta, f"the left operand of '{op}'")
                self.expect(b, BOOL, tb, f"the right operand of '{op}'")
                if op == "&":
                    return BOOL, lambda v: fa(v) & fb(v)
                return BOOL, lambda v: fa(v) | fb(v)
            case ast.Binary(op=op, left=a, right=b):
                ta, fa = self.compile(a)
                tb, fb = self.compile(b)
                self.expect(a, NUM, ta, f"the left operand of '{op}'")
                self.expect(b, NUM, tb, f"the right operand of '{op}'")
                arith = {"+": operator.add, "-": operator.sub, "*": operator.mul, "/": operator.truediv}[op]
                return NUM, lambda v: arith(fa(v), fb(v))
            case ast.Compare(operands=operands, ops=ops):
                fns = []
                for o in operands:
                    t, f = self.compile(o)
                    self.expect(o, NUM, t, "an operand of a comparison")
                    fns.append(f)
                pairs = [(_COMPARE[op], fns[i], fns[i + 1]) for i, op in enumerate(ops)]
                if len(pairs) == 1:
                    cmp, fa, fb = pairs[0]
                    return BOOL, lambda v: cmp(fa(v), fb(v))

                def compare(v: Values):
                    out = True
                    for cmp, fa, fb in pairs:
                        out = out & cmp(fa(v), fb(v))
                    return out

                return BOOL, compare
            case ast.Call():
                return self.call(node)
            case ast.TupleExpr():
                raise self.error(node, "type error: a coordinate tuple can only define a point")
        raise self.error(node, "unsupported expression")  # pragma: no cover

    def name(self, node: ast.Expr, n: str) -> tuple[str, Evaluator]:
        s = self.scope
        if n in s.points:
            coords = s.points[n]
            if len(coords) == 1:
                value = coords[0]
                return NUM, lambda _: value
            return point_type(len(coords)), lambda _: coords
        if n in s.props:
            pred = s.props[n]
            self.used |= pred.quantities
            return BOOL, pred._fn
        if s.quantities is None or n in s.quantities:
            self.used.add(n)
            return NUM, lambda v: v[n]
        known = sorted(set(s.points) | set(s.props) | (s.quantities or set()))
        raise self.error(
            node,
            f"unknown name {n!r}: not a point, a proposition or a quantity of this environment",
            f"available: {', '.join(known)}" if known else None,
        )

    def point_arg(self, node: ast.Call) -> tuple[float, ...]:
        arg = node.args[0]
        if not isinstance(arg, ast.Name) or arg.name not in self.scope.points:
            raise self.error(arg, f"{node.func}() needs a point name as its first argument")
        coords = self.scope.points[arg.name]
        if len(coords) != len(self.scope.position):
            raise self.error(
                arg,
                f"type error: {arg.name} is a {point_type(len(coords))} but positions in this environment "
                f"are {len(self.scope.position)}D ({', '.join(self.scope.position)})",
            )
        return coords

    def call(self, node: ast.Call) -> tuple[str, Evaluator]:
        func, args = node.func, node.args
        arity = {"dist": 1, "near": 2, "abs": 1}
        if func not in _FUNCTIONS:
            raise self.error(node, f"unknown function {func!r}", f"available: {', '.join(_FUNCTIONS)}")
        if func in arity and len(args) != arity[func]:
            raise self.error(node, f"{func}() takes {arity[func]} argument(s), got {len(args)}")
        if func in ("min", "max") and len(args) < 2:
            raise self.error(node, f"{func}() takes at least 2 arguments")
        if func in ("dist", "near"):
            if not self.scope.position:
                raise self.error(node, f"{func}() needs an environment with known position quantities")
            coords = self.point_arg(node)
            pos = self.scope.position
            self.used |= set(pos)

            pairs = tuple(zip(pos, coords))

            def squared(v: Values):
                total = 0.0
                for q, c in pairs:
                    d = v[q] - c
                    total = total + d * d
                return total

            if func == "dist":
                return NUM, lambda v: squared(v) ** 0.5
            t, fr = self.compile(args[1])
            self.expect(args[1], NUM, t, "the radius of near()")
            # Compare squared distances: no square root on the hot path.
            return BOOL, lambda v: squared(v) <= _square_nonneg(fr(v))
        fns = []
        for a in args:
            t, f = self.compile(a)
            self.expect(a, NUM, t, f"an argument of {func}()")
            fns.append(f)
        if func == "abs":
            f0 = fns[0]
            return NUM, lambda v: abs(f0(v))
        reduce = np.minimum if func == "min" else np.maximum

        def extreme(v: Values):
            out = fns[0](v)
            for f in fns[1:]:
                out = reduce(out, f(v))
            return out

        return NUM, extreme


def _square_nonneg(r):
    # A negative radius contains nothing; keep `d2 <= r*r` from accepting it.
    return np.where(np.asarray(r) < 0, -1.0, np.square(r)) if np.ndim(r) else (r * r if r >= 0 else -1.0)


def compile_predicate(
    name: str, expr: ast.Expr, scope: Scope, *, text: str | None = None, filename: str | None = None
) -> Predicate:
    """Type-checks and compiles the predicate defining proposition ``name``.

    Raises:
        SourceError: Type errors, unknown names or functions (located).
    """
    checker = _Checker(scope, text, filename)
    t, fn = checker.compile(expr)
    if t != BOOL:
        raise SourceError(
            f"type error: the predicate of {name!r} must be a Boolean, not a {t}",
            text=text,
            filename=filename,
            span=expr.span,
            hint="compare it with something, e.g. `x >= 2`",
        )
    source = _source_of(expr, text)
    return Predicate(name, source, frozenset(checker.used), expr, fn)


def constant_value(expr: ast.Expr, points: Mapping[str, tuple[float, ...]], *, text=None, filename=None) -> tuple[float, ...]:
    """Evaluates a constant (a number, a tuple, arithmetic on them, point names).

    Raises:
        SourceError: The expression is not constant.
    """

    def err(node: ast.Expr, msg: str) -> SourceError:
        return SourceError(msg, text=text, filename=filename, span=node.span)

    def go(node: ast.Expr) -> tuple[float, ...]:
        match node:
            case ast.Number(value=v):
                return (v,)
            case ast.Name(name=n) if n in points:
                return points[n]
            case ast.Unary(op="-", arg=a):
                return tuple(-x for x in go(a))
            case ast.TupleExpr(items=items):
                out: list[float] = []
                for it in items:
                    v = go(it)
                    if len(v) != 1:
                        raise err(it, "a coordinate must be a number")
                    out.extend(v)
                return tuple(out)
            case ast.Binary(op=op, left=a, right=b) if op in "+-*/":
                x, y = go(a), go(b)
                if len(x) != 1 or len(y) != 1:
                    raise err(node, "arithmetic on points is not supported")
                if op == "/" and y[0] == 0:
                    raise err(node, "division by zero")
                return ({"+": x[0] + y[0], "-": x[0] - y[0], "*": x[0] * y[0], "/": x[0] / y[0] if y[0] else 0.0}[op],)
        raise err(node, "expected a constant (a number, a coordinate tuple or a point name)")

    value = go(expr)
    if not all(math.isfinite(v) for v in value):
        raise err(expr, "constants must be finite")
    return value


def _source_of(expr: ast.Expr, text: str | None) -> str:
    span = expr.span
    if text is None or span is None or span.end_line is None or span.end_column is None:
        return ""
    lines = text.splitlines()
    if span.line == span.end_line:
        return lines[span.line - 1][span.column - 1 : span.end_column - 1]
    parts = [lines[span.line - 1][span.column - 1 :]]
    parts += lines[span.line : span.end_line - 1]
    parts.append(lines[span.end_line - 1][: span.end_column - 1])
    return " ".join(p.strip() for p in parts)


# ------------------------------------------------------------ geometry
@dataclass(frozen=True)
class Interval:
    """``lo <= q <= hi`` (ends open where flagged)."""

    quantity: str
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False

    def intersect(self, other: "Interval") -> "Interval":
        lo, lo_open = max((self.lo, self.lo_open), (other.lo, other.lo_open), key=lambda t: (t[0], t[1]))
        hi, hi_open = min((self.hi, not self.hi_open), (other.hi, not other.hi_open), key=lambda t: (t[0], t[1]))
        return Interval(self.quantity, lo, hi, lo_open, not hi_open)

    @property
    def empty(self) -> bool:
        return self.lo > self.hi or (self.lo == self.hi and (self.lo_open or self.hi_open))


@dataclass(frozen=True)
class Disc:
    """``dist(position, center) <= radius`` (``<`` when open)."""

    center: tuple[float, ...]
    radius: float
    open: bool = False


def region_of(pred: Predicate, scope: Scope) -> list[Interval | Disc] | None:
    """A conjunction of simple constraints equivalent to ``pred``, or ``None``."""

    def const(node: ast.Expr) -> float | None:
        try:
            v = constant_value(node, scope.points)
        except SourceError:
            return None
        return v[0] if len(v) == 1 else None

    def atoms(node: ast.Expr) -> list[Interval | Disc] | None:
        match node:
            case ast.Binary(op="&", left=a, right=b):
                x, y = atoms(a), atoms(b)
                return None if x is None or y is None else x + y
            case ast.Name(name=n) if n in scope.props:
                return region_of(scope.props[n], scope)
            case ast.Call(func="near", args=(ast.Name(name=p), r)) if p in scope.points:
                radius = const(r)
                return None if radius is None else [Disc(scope.points[p], radius)]
            case ast.Compare(operands=operands, ops=ops):
                out: list[Interval | Disc] = []
                for i, op in enumerate(ops):
                    c = _comparison(operands[i], op, operands[i + 1], const, scope)
                    if c is None:
                        return None
                    out.append(c)
                return out
        return None

    return atoms(pred.expr)


def _comparison(a, op, b, const, scope: Scope) -> Interval | Disc | None:
    flip = {"<": ">", "<=": ">=", ">": "<", ">=": "<=", "==": "==", "!=": "!="}
    ca, cb = const(a), const(b)
    if ca is not None and cb is None:
        a, b, op, cb = b, a, flip[op], ca
    if cb is None or op == "!=":
        return None
    if isinstance(a, ast.Call) and a.func == "dist" and len(a.args) == 1:
        arg = a.args[0]
        if isinstance(arg, ast.Name) and arg.name in scope.points and op in ("<", "<="):
            return Disc(scope.points[arg.name], cb, op == "<")
        return None
    if not isinstance(a, ast.Name) or a.name in scope.points or a.name in scope.props:
        return None
    q = a.name
    return {
        "<": Interval(q, hi=cb, hi_open=True),
        "<=": Interval(q, hi=cb),
        ">": Interval(q, lo=cb, lo_open=True),
        ">=": Interval(q, lo=cb),
        "==": Interval(q, lo=cb, hi=cb),
    }[op]


def disjoint(r1: list[Interval | Disc], r2: list[Interval | Disc], position: tuple[str, ...]) -> bool:
    """Whether two conjunctions of constraints can never hold together (sound, not complete)."""
    intervals: dict[str, Interval] = {}
    discs: list[Disc] = []
    for c in r1 + r2:
        if isinstance(c, Interval):
            intervals[c.quantity] = intervals[c.quantity].intersect(c) if c.quantity in intervals else c
        else:
            discs.append(c)
    if any(iv.empty for iv in intervals.values()):
        return True
    for i, d1 in enumerate(discs):
        for d2 in discs[i + 1 :]:
            gap = math.dist(d1.center, d2.center)
            if gap > d1.radius + d2.radius or (gap == d1.radius + d2.radius and (d1.open or d2.open)):
                return True
    for d in discs:
        for axis, q in enumerate(position[: len(d.center)]):
            if q in intervals:
                box = Interval(q, d.center[axis] - d.radius, d.center[axis] + d.radius, d.open, d.open)
                if box.intersect(intervals[q]).empty:
                    return True
    return False
