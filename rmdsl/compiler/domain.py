"""The domain of a task's propositions: the valuations that can occur.

Propositions are defined by predicates over environment quantities, so not
every set of true propositions can happen: ``x >= 2`` implies ``x >= 1``, and
two discs far apart are never entered at once. Giving the LTLf construction
those facts keeps machines small (``F p0 & ... & F p31`` over nested
thresholds has 33 states with them and 2**32 without). The facts are derived
here, without the author declaring them, by two analyses. Both are *sound*: a
valuation is ruled out only when no values of the quantities give it (NaN and
the infinities included), because the machine refuses valuations outside its
domain at run time.

Lines (exact, any number of propositions)
    A predicate that reads a single quantity ``q``, and only by comparing it
    with constants (``x >= 2``, ``1 <= x < 3``, ``!(x == 0) | x > 5``, other
    such propositions), is a function of ``q`` that is constant between the
    constants it compares with. All such predicates over ``q`` together are
    therefore decided by the *cells* of the line cut at every one of their
    constants: each constant itself, the floats strictly between two
    consecutive constants, the two ends (with ``-inf``/``+inf``), and NaN.
    Evaluating the compiled predicates once on one point per cell yields
    exactly the valuations that can occur: every implication, exclusion and
    coverage among them at once. The comparisons are the very float
    comparisons the predicates make at run time, so no rounding is involved.

Regions (pairwise, where cheap)
    A predicate that is a conjunction of intervals of several quantities (a
    box) and discs (``near(P, r)``, ``dist(P) <= r``) is compared with every
    other predicate that has such a region: disjoint regions exclude each
    other, a region inside another implies it. Where the geometry is computed
    differently from the predicate (a square root, a disc's bounding box, two
    centres) a relation is only claimed with a safety margin, so float
    rounding at a boundary cannot make a possible valuation impossible.

Predicates that read no quantity at all are constants and are decided
outright. A proposition that can never hold is reported as such (a fact with
:attr:`Fact.never` set); the compiler shows it as a finding rather than
folding it into the domain.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from rmdsl.automaton.guards import Guard
from rmdsl.compiler.predicates import Predicate, Scope
from rmdsl.syntax import ast

#: Relative safety margin for relations computed with different arithmetic
#: than the predicates use (square roots, bounding boxes, distances of centres).
MARGIN = 1e-9


@dataclass(frozen=True)
class Fact:
    """One derived domain constraint.

    Attributes:
        description: What it says, e.g. ``"at_c implies at_b (from their comparisons of x)"``.
        guard: The valuations it allows.
        never: The proposition it rules out entirely, if it says so.
    """

    description: str
    guard: Guard
    never: str | None = None


def derive_domain(predicates: Mapping[str, Predicate], scope: Scope) -> list[Fact]:
    """Derives the domain facts of a task's propositions (see the module docstring).

    Args:
        predicates: Proposition -> compiled predicate, in definition order
            (later ones may use earlier ones by name).
        scope: The names the predicates were compiled in.

    Returns:
        The facts, lines first (by quantity, in order of first use), then
        pairwise region relations; their conjunction is the derived domain.
    """
    facts: list[Fact] = []
    lines: dict[str, tuple[str, frozenset[float]] | None] = {}
    # What a proposition used by name contributes to a line: constants too.
    line_parts: dict[str, tuple[str | None, frozenset[float]] | None] = {}
    regions: dict[str, _Region | None] = {}
    families: dict[str, list[str]] = {}
    for name, pred in predicates.items():
        if not pred.quantities:
            facts.extend(_constant_fact(name, pred))
            lines[name] = None
            line_parts[name] = (None, frozenset())
            regions[name] = None
            continue
        lines[name] = line_parts[name] = _line_of(pred.expr, scope, line_parts)
        regions[name] = _region_of(pred.expr, scope, regions)
        if lines[name] is not None:
            families.setdefault(lines[name][0], []).append(name)
    for q, names in families.items():
        breakpoints: set[float] = set()
        for n in names:
            breakpoints |= lines[n][1]  # type: ignore[index]
        facts.extend(_line_facts(q, names, breakpoints, predicates))
    facts.extend(_region_facts(predicates, lines, regions, scope.position))
    return facts


# ------------------------------------------------------------------ lines
def _const(node: ast.Expr, points: Mapping[str, tuple[float, ...]]) -> float | None:
    """The value of a constant number expression, computed as the predicate computes it.

    ``None`` when ``node`` is not a constant number, or not a finite one (a
    division by zero, an overflow): such a predicate is left unanalysed.
    """
    value = _const_value(node, points)
    return value if value is not None and math.isfinite(value) else None


def _const_value(node: ast.Expr, points: Mapping[str, tuple[float, ...]]) -> float | None:
    match node:
        case ast.Number(value=v):
            return v
        case ast.Name(name=n) if n in points and len(points[n]) == 1:
            return points[n][0]
        case ast.Unary(op="-", arg=a):
            v = _const_value(a, points)
            return None if v is None else -v
        case ast.Binary(op=op, left=a, right=b) if op in "+-*/":
            x, y = _const_value(a, points), _const_value(b, points)
            if x is None or y is None or (op == "/" and y == 0):
                return None
            return {"+": x + y, "-": x - y, "*": x * y, "/": x / y if y else 0.0}[op]
    return None


def _monotone(node: ast.Expr, scope: Scope) -> tuple[str, int] | None:
    """``(quantity, +1 or -1)`` when ``node`` is a monotone function of one quantity built from it and constants.

    Sums, differences, negations, and products and quotients by non-zero
    constants of the quantity (``2*x``, ``x - 2``, ``-x``, ``x + x``,
    ``x / 4``): float rounding is monotone, so each such expression is a
    non-decreasing (+1) or non-increasing (-1) function of the quantity,
    which is what :func:`_crossings` needs. Anything else: ``None``.
    """
    match node:
        case ast.Name(name=n) if n not in scope.points and n not in scope.props:
            return (n, 1) if scope.quantities is None or n in scope.quantities else None
        case ast.Unary(op="-", arg=a):
            inner = _monotone(a, scope)
            return None if inner is None else (inner[0], -inner[1])
        case ast.Binary(op=op, left=a, right=b) if op in "+-":
            ma, mb = _monotone(a, scope), _monotone(b, scope)
            ca, cb = _const(a, scope.points), _const(b, scope.points)
            sign = 1 if op == "+" else -1
            if ma is not None and cb is not None:
                return ma
            if mb is not None and ca is not None:
                return (mb[0], sign * mb[1])
            if ma is not None and mb is not None and ma[0] == mb[0] and ma[1] == sign * mb[1]:
                return ma
        case ast.Binary(op=op, left=a, right=b) if op in "*/":
            ma, cb = _monotone(a, scope), _const(b, scope.points)
            if ma is not None and cb is not None and cb != 0:
                return (ma[0], ma[1] * (1 if cb > 0 else -1))
            if op == "*":
                mb, ca = _monotone(b, scope), _const(a, scope.points)
                if mb is not None and ca is not None and ca != 0:
                    return (mb[0], mb[1] * (1 if ca > 0 else -1))
    return None


def _evaluate(node: ast.Expr, q: np.float64, scope: Scope) -> np.float64:
    """A :func:`_monotone` expression at ``q``, with the float64 arithmetic the compiled predicate uses."""
    match node:
        case ast.Name(name=n) if n not in scope.points:
            return q
        case ast.Unary(op="-", arg=a):
            return -_evaluate(a, q, scope)
        case ast.Binary(op=op, left=a, right=b):
            x, y = _evaluate(a, q, scope), _evaluate(b, q, scope)
            return {"+": x + y, "-": x - y, "*": x * y, "/": x / y}[op]
    return np.float64(_const(node, scope.points))


def _ordered(x: float) -> int:
    """Floats as integers in the same order (``-inf`` smallest, ``+inf`` largest; no NaN)."""
    i = int(np.float64(x).view(np.int64))
    return i if i >= 0 else -(i & 0x7FFFFFFFFFFFFFFF)


def _from_ordered(i: int) -> float:
    return float(np.int64(i if i >= 0 else (-i) | -0x8000000000000000).view(np.float64))


def _crossings(node: ast.Expr, shape: tuple[str, int], c: float, scope: Scope) -> frozenset[float]:
    """The floats of the quantity where ``f(q) >= c`` and ``f(q) > c`` switch, and the floats just below.

    ``f`` is monotone (:func:`_monotone`), so each comparison of ``f(q)`` with
    ``c`` changes at most at these points (``==``/``!=`` between the two):
    found exactly by bisection over the ordered floats, evaluating ``f`` as
    the predicate does, so the line's cells remain exact however ``f``
    rounds.
    """
    direction = shape[1]
    lo0, hi0 = _ordered(-math.inf), _ordered(math.inf)
    out: set[float] = set()
    with np.errstate(all="ignore"):
        for strict in (False, True):
            def holds(i: int) -> bool:
                v = _evaluate(node, np.float64(_from_ordered(i)), scope)
                return bool(v > c) if strict else bool(v >= c)

            # The first float where the comparison holds when f rises (or stops holding when it falls).
            want = direction > 0
            lo, hi = lo0, hi0
            if holds(lo) == want:
                edge = lo
            elif holds(hi) != want:
                continue  # never switches
            else:
                while hi - lo > 1:
                    mid = (lo + hi) // 2
                    if holds(mid) == want:
                        hi = mid
                    else:
                        lo = mid
                edge = hi
            for i in (edge - 1, edge):
                value = _from_ordered(i)
                if math.isfinite(value):
                    out.add(value)
    return frozenset(out)


def _merge(a: tuple[str | None, frozenset[float]] | None, b: tuple[str | None, frozenset[float]] | None):
    if a is None or b is None:
        return None
    if a[0] is not None and b[0] is not None and a[0] != b[0]:
        return None
    return (a[0] if a[0] is not None else b[0], a[1] | b[1])


def _line_of(expr: ast.Expr, scope: Scope, known: Mapping[str, tuple[str, frozenset[float]] | None]):
    """``(quantity, constants)`` if ``expr`` is a line predicate (see the module docstring), else ``None``.

    Propositions used by name are looked up in ``known`` (they come earlier),
    so a chain of definitions costs no recursion. Expressions themselves are
    at most :data:`rmdsl.syntax.parser.MAX_DEPTH` deep.
    """

    def go(node: ast.Expr) -> tuple[str | None, frozenset[float]] | None:
        match node:
            case ast.BoolLit():
                return (None, frozenset())
            case ast.Name(name=n) if n in scope.props:
                return known.get(n)
            case ast.Unary(op="!", arg=a):
                return go(a)
            case ast.Binary(op=op, left=a, right=b) if op in "&|":
                return _merge(go(a), go(b))
            case ast.Compare(operands=operands):
                out: tuple[str | None, frozenset[float]] | None = (None, frozenset())
                quantity: list[str | None] = []
                values: list[float | None] = []
                shapes: list[tuple[str, int] | None] = []
                for o in operands:
                    if isinstance(o, ast.Name) and o.name not in scope.points and o.name not in scope.props:
                        quantity.append(o.name)
                        values.append(None)
                        shapes.append(None)
                        continue
                    c = _const(o, scope.points)
                    if c is None:
                        shape = _monotone(o, scope)  # 2*x, x - 2, -x, x + x: one quantity, monotone
                        if shape is None:
                            return None
                        quantity.append(shape[0])
                        values.append(None)
                        shapes.append(shape)
                        continue
                    quantity.append(None)
                    values.append(c)
                    shapes.append(None)
                for i in range(len(operands) - 1):
                    pair = [(quantity[j], values[j]) for j in (i, i + 1)]
                    qs = {q for q, _ in pair if q is not None}
                    cs = frozenset(v for q, v in pair if q is None and v is not None)
                    if len(qs) > 1:
                        return None
                    for j, other in ((i, i + 1), (i + 1, i)):
                        if shapes[j] is not None and values[other] is not None:
                            # f(q) compared with c switches where f crosses c: those floats are the cuts.
                            cs = cs | _crossings(operands[j], shapes[j], values[other], scope)
                        elif shapes[j] is not None and (values[other] is None or shapes[other] is not None):
                            return None  # f(q) against q or g(q): not analysed
                    out = _merge(out, (next(iter(qs)) if qs else None, cs if qs else frozenset()))
                return out
        return None

    result = go(expr)
    if result is None or result[0] is None:
        return None
    return (result[0], result[1])


def _cell_points(breakpoints: set[float]) -> np.ndarray:
    """One value of every cell of the float line cut at ``breakpoints`` (see the module docstring)."""
    points = [-math.inf, math.inf, math.nan]
    for b in sorted(breakpoints):
        points.append(b)
        points.append(math.nextafter(b, math.inf))  # in the open cell above b, or the next breakpoint
    return np.array(points, dtype=np.float64)


def _line_facts(q: str, names: list[str], breakpoints: set[float], predicates: Mapping[str, Predicate]) -> list[Fact]:
    values = _cell_points(breakpoints)
    with np.errstate(all="ignore"):
        truth = np.stack(
            [np.broadcast_to(np.asarray(predicates[n].evaluate({q: values}), dtype=bool), values.shape) for n in names],
            axis=1,
        )
    rows = np.unique(truth, axis=0)
    where = f"from their comparisons of {q}"
    facts: list[Fact] = []
    can_hold = rows.any(axis=0)
    for i, n in enumerate(names):
        if not can_hold[i]:
            facts.append(Fact(f"{n} can never hold: its predicate is false for every value of {q}", ~Guard.var(n), never=n))
    live = [i for i in range(len(names)) if can_hold[i]]
    # Implications a -> b and exclusions, reduced: a fact that follows from the
    # others by chaining is left out (nested thresholds give k - 1 lines, not
    # k * (k - 1) / 2).
    t = rows[:, live]
    implies = ~np.any(t[:, :, None] & ~t[:, None, :], axis=0)  # implies[a, b]: a -> b
    excludes = ~np.any(t[:, :, None] & t[:, None, :], axis=0)
    m = len(live)
    np.fill_diagonal(implies, False)
    equivalent = implies & implies.T
    reported = Guard.true()
    for a in range(m):
        for b in range(m):
            if not implies[a, b]:
                continue
            if equivalent[a, b]:
                if a < b:
                    g = Guard.var(names[live[a]]) >> Guard.var(names[live[b]])
                    g = g & (Guard.var(names[live[b]]) >> Guard.var(names[live[a]]))
                    facts.append(Fact(f"{names[live[a]]} and {names[live[b]]} are equivalent ({where})", g))
                    reported = reported & g
                continue
            # a -> c -> b for a c strictly between (not equivalent to either end)?
            between = implies[a] & implies[:, b] & ~equivalent[a] & ~equivalent[:, b]
            between[a] = between[b] = False
            if between.any():
                continue
            g = Guard.var(names[live[a]]) >> Guard.var(names[live[b]])
            facts.append(Fact(f"{names[live[a]]} implies {names[live[b]]} ({where})", g))
            reported = reported & g
    for a in range(m):
        for b in range(a + 1, m):
            if not excludes[a, b]:
                continue
            # Implied by an exclusion of something weaker: a -> a2, a2 excludes b.
            weaker_a = implies[a] & excludes[:, b] & ~equivalent[a]
            weaker_b = implies[b] & excludes[a] & ~equivalent[b]
            weaker_a[a] = weaker_b[b] = False
            if weaker_a.any() or weaker_b.any():
                continue
            g = ~(Guard.var(names[live[a]]) & Guard.var(names[live[b]]))
            facts.append(Fact(f"{names[live[a]]} and {names[live[b]]} exclude each other ({where})", g))
            reported = reported & g
    exact = Guard.of_valuations([names[i] for i in live], t.tolist())
    if not reported.implies(exact):
        facts.append(
            Fact(f"only the {len(rows)} combinations of {', '.join(names[i] for i in live)} that values of {q} give", exact)
        )
    return facts


def _constant_fact(name: str, pred: Predicate) -> list[Fact]:
    try:
        with np.errstate(all="ignore"):
            value = bool(pred.evaluate({}))
    except (ArithmeticError, ValueError, TypeError):  # e.g. 1 / 0: leave it to run time
        return []
    if value:
        return [Fact(f"{name} always holds: its predicate reads no quantity", Guard.var(name))]
    return [Fact(f"{name} can never hold: its predicate reads no quantity and is false", ~Guard.var(name), never=name)]


# ---------------------------------------------------------------- regions
@dataclass(frozen=True)
class _Interval:
    """``lo <= q <= hi`` on a bare quantity (ends open where flagged): exact."""

    quantity: str
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False

    def intersect(self, other: "_Interval") -> "_Interval":
        lo, lo_open = max((self.lo, self.lo_open), (other.lo, other.lo_open))
        hi, hi_closed = min((self.hi, not self.hi_open), (other.hi, not other.hi_open))
        return _Interval(self.quantity, lo, hi, lo_open, not hi_closed)

    @property
    def empty(self) -> bool:
        return self.lo > self.hi or (self.lo == self.hi and (self.lo_open or self.hi_open))

    def contains(self, other: "_Interval") -> bool:
        """Whether ``other`` lies inside (exact: both are the same float comparisons)."""
        if other.empty:
            return True
        lo_ok = self.lo < other.lo or (self.lo == other.lo and (not self.lo_open or other.lo_open))
        hi_ok = other.hi < self.hi or (other.hi == self.hi and (not self.hi_open or other.hi_open))
        return lo_ok and hi_ok


@dataclass(frozen=True)
class _Disc:
    """Points within ``radius`` of ``center``.

    ``kind`` is ``"near"`` (``near(P, r)``: squared distance <= r * r) or
    ``"dist"`` (``dist(P) <= r``, ``<`` when ``open``: a square root).
    """

    center: tuple[float, ...]
    radius: float
    kind: str
    open: bool = False

    @property
    def empty(self) -> bool:
        return self.radius < 0 or (self.radius == 0 and self.open)


@dataclass(frozen=True)
class _Region:
    """A conjunction: one interval per constrained quantity, and discs."""

    intervals: tuple[_Interval, ...]
    discs: tuple[_Disc, ...]

    @property
    def empty(self) -> bool:
        return any(i.empty for i in self.intervals) or any(d.empty for d in self.discs)

    def interval(self, q: str) -> _Interval | None:
        return next((i for i in self.intervals if i.quantity == q), None)


def _conjoin(a: _Region | None, b: _Region | None) -> _Region | None:
    if a is None or b is None:
        return None
    by_q = {i.quantity: i for i in a.intervals}
    for i in b.intervals:
        by_q[i.quantity] = by_q[i.quantity].intersect(i) if i.quantity in by_q else i
    return _Region(tuple(by_q.values()), a.discs + b.discs)


_FLIP = {"<": ">", "<=": ">=", ">": "<", ">=": "<=", "==": "==", "!=": "!="}


def _region_of(expr: ast.Expr, scope: Scope, known: Mapping[str, _Region | None]) -> _Region | None:
    """The region of a conjunction of intervals and discs, or ``None`` (propositions from ``known``)."""

    def atom(a: ast.Expr, op: str, b: ast.Expr) -> _Region | None:
        ca, cb = _const(a, scope.points), _const(b, scope.points)
        if ca is not None and cb is None:
            a, b, op, cb = b, a, _FLIP[op], ca
        if cb is None or op == "!=":
            return None
        if isinstance(a, ast.Call) and a.func == "dist" and len(a.args) == 1:
            arg = a.args[0]
            center = scope.points.get(arg.name) if isinstance(arg, ast.Name) else None
            if center is None or len(center) != len(scope.position) or op not in ("<", "<="):
                return None
            return _Region((), (_Disc(center, cb, "dist", op == "<"),))
        if not isinstance(a, ast.Name) or a.name in scope.points or a.name in scope.props:
            return None
        q = a.name
        interval = {
            "<": _Interval(q, hi=cb, hi_open=True),
            "<=": _Interval(q, hi=cb),
            ">": _Interval(q, lo=cb, lo_open=True),
            ">=": _Interval(q, lo=cb),
            "==": _Interval(q, lo=cb, hi=cb),
        }[op]
        return _Region((interval,), ())

    def go(node: ast.Expr) -> _Region | None:
        match node:
            case ast.Binary(op="&", left=a, right=b):
                return _conjoin(go(a), go(b))
            case ast.Name(name=n) if n in scope.props:
                return known.get(n)
            case ast.Call(func="near", args=(ast.Name(name=p), r)) if p in scope.points:
                radius = _const(r, scope.points)
                center = scope.points[p]
                if radius is None or len(center) != len(scope.position):
                    return None
                return _Region((), (_Disc(center, radius, "near"),))
            case ast.Compare(operands=operands, ops=ops):
                out: _Region | None = _Region((), ())
                for i, op in enumerate(ops):
                    out = _conjoin(out, atom(operands[i], op, operands[i + 1]))
                return out
        return None

    return go(expr)


def _clearly_less(a: float, b: float) -> bool:
    """``a < b`` with room to spare for rounding."""
    return a < b - MARGIN * max(1.0, abs(a), abs(b))


def _disjoint(r1: _Region, r2: _Region, position: tuple[str, ...]) -> bool:
    """Whether no point lies in both (sound, not complete)."""
    both = _conjoin(r1, r2)
    assert both is not None
    if any(i.empty for i in both.intervals):
        return True
    discs = both.discs
    for i, d1 in enumerate(discs):
        for d2 in discs[i + 1 :]:
            if _clearly_less(d1.radius + d2.radius, math.dist(d1.center, d2.center)):
                return True
    for d in discs:
        for axis, q in enumerate(position[: len(d.center)]):
            iv = both.interval(q)
            if iv is None:
                continue
            lo, hi = d.center[axis] - d.radius, d.center[axis] + d.radius
            if _clearly_less(hi, iv.lo) or _clearly_less(iv.hi, lo):
                return True
    return False


def _disc_inside(a: _Disc, b: _Disc) -> bool:
    """Whether disc ``a`` lies inside disc ``b`` (sound)."""
    if a.center == b.center and a.kind == b.kind == "near":
        # Both compare the same squared distance with r * r; rounding is monotone.
        return a.radius * a.radius <= b.radius * b.radius
    if a.center == b.center and a.kind == b.kind == "dist":
        return a.radius < b.radius or (a.radius == b.radius and (a.open or not b.open))
    return _clearly_less(math.dist(a.center, b.center) + a.radius, b.radius)


def _inside(r1: _Region, r2: _Region, position: tuple[str, ...]) -> bool:
    """Whether every point of ``r1`` lies in ``r2`` (sound, not complete)."""
    for iv in r2.intervals:
        own = r1.interval(iv.quantity)
        if own is not None and iv.contains(own):
            continue
        axis = position.index(iv.quantity) if iv.quantity in position else None
        if axis is None or not any(
            axis < len(d.center)
            and _clearly_less(iv.lo, d.center[axis] - d.radius)
            and _clearly_less(d.center[axis] + d.radius, iv.hi)
            for d in r1.discs
        ):
            return False
    return all(any(_disc_inside(a, b) for a in r1.discs) for b in r2.discs)


def _region_facts(predicates, lines, regions, position) -> list[Fact]:
    names = list(predicates)
    facts: list[Fact] = []
    with_region = [n for n in names if regions[n] is not None]
    for n in with_region:
        if regions[n].empty and lines[n] is None:  # lines report this exactly themselves
            facts.append(Fact(f"{n} can never hold: its region is empty", ~Guard.var(n), never=n))
    # Pairs of line predicates are settled by the lines (the same quantity) or
    # unrelated (different quantities), so each pair has a non-line member.
    geometric = [n for n in with_region if lines[n] is None and not regions[n].empty]
    index = {n: i for i, n in enumerate(names)}
    seen: set[tuple[str, str]] = set()
    for a in geometric:
        for b in with_region:
            if a == b or regions[b].empty:
                continue
            pair = (a, b) if index[a] < index[b] else (b, a)
            if pair in seen:
                continue
            seen.add(pair)
            x, y = pair
            rx, ry = regions[x], regions[y]
            if _disjoint(rx, ry, position):
                facts.append(Fact(f"{x} and {y} exclude each other (disjoint regions)", ~(Guard.var(x) & Guard.var(y))))
                continue
            if _inside(rx, ry, position):
                facts.append(Fact(f"{x} implies {y} (region inside region)", Guard.var(x) >> Guard.var(y)))
            if _inside(ry, rx, position):
                facts.append(Fact(f"{y} implies {x} (region inside region)", Guard.var(y) >> Guard.var(x)))
    return facts
