"""Type checking and compilation of proposition predicates.

A proposition is defined by a predicate over environment quantities and named
points, e.g. ``x >= B`` or ``near(A, 0.8)``. Predicates are type-checked
(numbers, Booleans, points of a dimension) and compiled into a small tree of
closures that evaluates on scalars or on numpy arrays (a batch of envs) alike.
Nothing is ever ``eval``-ed.

Which propositions can hold together follows from their predicates; that
analysis is :mod:`rmdsl.compiler.domain`.

Predicates are evaluated by nested closures, one call per level of the
expression, and a proposition used by name calls its own closure: the depth
of a predicate counts the propositions it uses, and is limited to
:data:`MAX_PREDICATE_DEPTH` so that evaluating it can never exhaust the stack
(a chain ``p1 = p0 & ...``, ``p2 = p1 & ...``, ... is refused where it gets
too deep, with the location).
"""

from __future__ import annotations

import functools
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

#: Comparison symbol -> the operator that evaluates it. Plain operators work on
#: Python floats and numpy arrays alike (on the scalar path of a single env they
#: are several times faster than numpy ufuncs), with IEEE semantics for NaN:
#: every comparison with NaN is false, ``!=`` true.
COMPARISONS = {
    "<": operator.lt,
    "<=": operator.le,
    ">": operator.gt,
    ">=": operator.ge,
    "==": operator.eq,
    "!=": operator.ne,
}
_FUNCTIONS = ("dist", "near", "abs", "min", "max")
#: Deepest evaluation of a predicate, counting the propositions it uses.
MAX_PREDICATE_DEPTH = 200


@dataclass(frozen=True, eq=False)
class Predicate:
    """A compiled, type-checked proposition predicate.

    Attributes:
        name: The proposition it defines.
        source: The predicate's source text.
        quantities: The environment quantities it reads.
        expr: The predicate's AST.
        fn: The compiled evaluator: quantity values (scalars, or arrays for a
            batch) -> its value, without the check :meth:`evaluate` makes that
            every quantity is there (for hot loops that checked once, e.g.
            :mod:`rmdsl.compiler.label_plan`'s consumers). A missing quantity
            raises ``KeyError``; arithmetic is Python's on the values given
            (IEEE on numpy floats and arrays).
        depth: How deep its evaluation nests, counting the propositions it
            uses (at most :data:`MAX_PREDICATE_DEPTH`).
    """

    name: str
    source: str
    quantities: frozenset[str]
    expr: ast.Expr
    fn: Evaluator
    depth: int = 1

    def evaluate(self, values: Values) -> "np.ndarray | bool":
        """Evaluates on quantity values (scalars, or arrays for a batch).

        Raises:
            KeyError: A needed quantity is missing from ``values``.
        """
        missing = self.quantities - set(values)
        if missing:
            raise KeyError(f"proposition {self.name!r} needs {sorted(missing)} (have {sorted(values)})")
        out = self.fn(values)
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
                ca, cb = self.constant(a), self.constant(b)
                if ca is not None and cb is not None:
                    return NUM, self.folded(node, op, arith, ca, cb)
                return NUM, lambda v: arith(fa(v), fb(v))
            case ast.Compare(operands=operands, ops=ops):
                fns = []
                for o in operands:
                    t, f = self.compile(o)
                    self.expect(o, NUM, t, "an operand of a comparison")
                    fns.append(f)
                pairs = [(COMPARISONS[op], fns[i], fns[i + 1]) for i, op in enumerate(ops)]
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

    def constant(self, node: ast.Expr) -> float | None:
        """The value of a subexpression that reads no quantity (numbers, 1D points, arithmetic), else ``None``."""
        match node:
            case ast.Number(value=v):
                return float(v)
            case ast.Name(name=n) if len(self.scope.points.get(n, ())) == 1:
                return float(self.scope.points[n][0])
            case ast.Unary(op="-", arg=a):
                c = self.constant(a)
                return None if c is None else -c
            case ast.Binary(op=op, left=a, right=b) if op in "+-*/":
                ca, cb = self.constant(a), self.constant(b)
                if ca is None or cb is None:
                    return None
                arith = {"+": operator.add, "-": operator.sub, "*": operator.mul, "/": operator.truediv}[op]
                with np.errstate(all="ignore"):
                    return float(arith(np.float64(ca), np.float64(cb)))
        return None

    def folded(self, node: ast.Expr, op: str, arith, a: float, b: float) -> Evaluator:
        """The evaluator of a constant ``a op b``, refused at its span when it is not a finite number.

        Evaluated as at run time (IEEE 754 on ``float64``); a constant
        division by zero or an overflow would otherwise compile, pass
        ``rmc check`` and only fail, or silently compare with an infinity,
        when an environment runs the task.
        """
        with np.errstate(all="ignore"):
            value = float(arith(np.float64(a), np.float64(b)))
        if not math.isfinite(value):
            why = "divides by zero" if op == "/" and b == 0 else "overflows" if math.isinf(value) else "is not a number"
            raise self.error(node, f"this constant {why} ({a:g} {op} {b:g} = {value})",
                             "constants in predicates must be finite numbers")
        return lambda _: value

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
            return BOOL, pred.fn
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
                raise self.error(node, f"{func}() needs an environment with known position quantities",
                                 "declare them, e.g. `position tip_x, tip_y`")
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
            return BOOL, lambda v: squared(v) <= squared_radius(fr(v))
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


def squared_radius(r):
    """The bound ``near(P, r)`` puts on the squared distance: ``r * r``, or ``-1.0`` for ``r < 0``.

    A negative radius contains nothing, so ``d2 <= r * r`` must not accept it;
    no squared distance is ``<= -1.0``. Works on scalars and arrays. A NaN
    radius contains nothing either way (``-1.0`` for a scalar, NaN in an
    array: no comparison with NaN is true).
    """
    return np.where(np.asarray(r) < 0, -1.0, np.square(r)) if np.ndim(r) else (r * r if r >= 0 else -1.0)


def compile_predicate(
    name: str, expr: ast.Expr, scope: Scope, *, text: str | None = None, filename: str | None = None
) -> Predicate:
    """Type-checks and compiles the predicate defining proposition ``name``.

    Raises:
        SourceError: Type errors, unknown names or functions (located).
    """
    depth = _depth(expr, scope.props)
    if depth > MAX_PREDICATE_DEPTH:
        raise SourceError(
            f"the predicate of {name!r} nests {depth} levels deep, counting the propositions it uses; "
            f"the limit is {MAX_PREDICATE_DEPTH}",
            text=text,
            filename=filename,
            span=expr.span,
            hint="define it from fewer levels of propositions, e.g. directly from the quantities",
        )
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
    return Predicate(name, source, frozenset(checker.used), expr, fn, depth)


def _children(e: ast.Expr) -> tuple[ast.Expr, ...]:
    match e:
        case ast.Unary(arg=a):
            return (a,)
        case ast.Binary(left=a, right=b):
            return (a, b)
        case ast.Compare(operands=ops):
            return ops
        case ast.Call(args=args):
            return args
        case ast.TupleExpr(items=items):
            return items
    return ()


def _depth(expr: ast.Expr, props: Mapping[str, Predicate]) -> int:
    """Nesting depth of ``expr``'s evaluation; a proposition used by name counts its own depth."""
    deepest = 0
    stack = [(expr, 1)]
    while stack:
        e, d = stack.pop()
        if isinstance(e, ast.Name) and e.name in props:
            d += props[e.name].depth
        elif isinstance(e, ast.Call):
            d += 1  # near/dist evaluate through a helper
        deepest = max(deepest, d)
        stack.extend((c, d + 1) for c in _children(e))
    return deepest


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


@functools.lru_cache(maxsize=4)
def _lines(text: str) -> list[str]:
    # Split once per text, not once per predicate (a file may have hundreds),
    # and by \n only: that is how the parser counts lines (splitlines() would
    # also split at form feeds and \u2028, shifting every later line).
    return text.split("\n")


def _source_of(expr: ast.Expr, text: str | None) -> str:
    span = expr.span
    if text is None or span is None or span.end_line is None or span.end_column is None:
        return ""
    lines = _lines(text)
    if span.line == span.end_line:
        return lines[span.line - 1][span.column - 1 : span.end_column - 1]
    parts = [lines[span.line - 1][span.column - 1 :]]
    parts += lines[span.line : span.end_line - 1]
    parts.append(lines[span.end_line - 1][: span.end_column - 1])
    return " ".join(p.strip() for p in parts)
