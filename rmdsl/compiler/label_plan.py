"""The label plan: how each proposition of a task is computed from environment quantities.

The compiler owns what a predicate means; whoever evaluates predicates fast
(the single-env wrapper once per step, the batched vector env, a future
backend such as a JAX one) needs their *shape*, and should not re-derive it
from the AST. :func:`plan_labels` states the shape once, as data, one entry
per proposition, in machine order (entry ``i`` is bit ``i`` of a valuation
id):

* :class:`Threshold`: ``quantity <op> constant``, the quantity on either side
  of a single comparison (``B < x`` is planned as ``x > B``);
* :class:`Disc`: ``near(P, r)`` with a constant radius, the squared distance
  of the position quantities from ``P`` at most ``r * r``;
* :class:`General`: anything else, evaluated by its compiled predicate.
  When it is a conjunction (``&``) of such thresholds on the *position*
  quantities only (``x >= -2.5 & x <= -0.5 & y >= 0.5``, chained comparisons
  ``-2.5 <= x <= -0.5`` and propositions of that form named inside it
  included), its :attr:`General.box` states the box of positions it holds
  in, for consumers of geometry (:mod:`rmdsl.compiler.regions`); it is still
  evaluated by its predicate.

A constant is a number, a negated number or a 1D point name, exactly the
values the predicate compiler would produce for them, so no rounding differs.

Every entry carries its compiled :class:`~rmdsl.compiler.predicates.Predicate`
too: a consumer may evaluate any entry through ``entry.predicate.fn`` and use
the shapes only where it has a faster path. Both give the same value on every
input, NaN and infinities included, because the shapes are defined by the
same IEEE 754 arithmetic and comparisons as the compiled predicates:

* a comparison with NaN is false, ``!=`` true (``x != c`` holds at NaN);
* a disc sums ``d * d`` for ``d = q - c`` over its axes in order, from ``0.0``,
  and compares with ``<=`` (a NaN coordinate is never near); a negative
  radius contains nothing (:func:`~rmdsl.compiler.predicates.squared_radius`).

Division is IEEE 754 as well (``x / 0`` is ``±inf``, ``0 / 0`` NaN), but
Python's float arithmetic raises ``ZeroDivisionError`` instead: a consumer
evaluating a plan whose :attr:`LabelPlan.divides` is set on Python scalars
must pass numpy floats (``np.float64``) to get those semantics, and report a
``ZeroDivisionError`` that remains (only a constant divided by a constant zero,
``x > 1 / 0``, can raise then) as a mistake in the task file.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from rmdsl.compiler.predicates import COMPARISONS, Predicate, squared_radius
from rmdsl.syntax import ast

__all__ = ["Disc", "General", "LabelPlan", "PlanEntry", "Threshold", "plan_labels"]

# a <op> b  ==  b <mirror(op)> a, also for NaN (every comparison is then false, != true).
_MIRROR = {"<": ">", "<=": ">=", ">": "<", ">=": "<=", "==": "==", "!=": "!="}


@dataclass(frozen=True)
class Threshold:
    """A proposition true iff ``quantity <operator> constant``.

    Attributes:
        index: The proposition's position in the machine (its bit is ``1 << index``).
        proposition: Its name.
        predicate: Its compiled predicate (same value on every input).
        quantity: The one quantity it reads.
        operator: One of ``<``, ``<=``, ``>``, ``>=``, ``==``, ``!=``, with the
            quantity on the left.
        constant: The value compared with (finite or not, as written).
    """

    index: int
    proposition: str
    predicate: Predicate
    quantity: str
    operator: str
    constant: float

    @property
    def compare(self) -> Callable[[object, object], object]:
        """The Python operator for :attr:`operator` (on floats and numpy arrays alike)."""
        return COMPARISONS[self.operator]


@dataclass(frozen=True)
class Disc:
    """A proposition true iff the squared distance of ``axes`` from ``centre`` is ``<= radius_squared``.

    The squared distance is ``d * d`` summed over the axes in order, from
    ``0.0``, with ``d = q_i - centre_i`` (the compiled ``near`` computes it so).

    Attributes:
        index: The proposition's position in the machine (its bit is ``1 << index``).
        proposition: Its name.
        predicate: Its compiled predicate (same value on every input).
        axes: The position quantities, in coordinate order (summed in this order).
        centre: The point's coordinates, one per axis.
        radius: The radius as written (negative contains nothing).
        radius_squared: The bound on the squared distance: ``radius ** 2``,
            or ``-1.0`` for a negative radius.
    """

    index: int
    proposition: str
    predicate: Predicate
    axes: tuple[str, ...]
    centre: tuple[float, ...]
    radius: float
    radius_squared: float


@dataclass(frozen=True)
class General:
    """A proposition of any other shape: evaluate ``predicate.fn``.

    Attributes:
        index: The proposition's position in the machine (its bit is ``1 << index``).
        proposition: Its name.
        predicate: Its compiled predicate.
        divides: Whether it divides, itself or through a proposition it uses
            (see the module docstring for what that asks of a consumer).
        box: For a conjunction of thresholds on the position quantities, per
            position axis the closed ``(low, high)`` bounds it implies
            (``±inf`` where unbounded; strictness dropped, as a distance does
            not see it); ``None`` for any other shape, or when the bounds
            leave no position (``low > high`` on an axis).
    """

    index: int
    proposition: str
    predicate: Predicate
    divides: bool
    box: tuple[tuple[float, float], ...] | None = None


PlanEntry = Threshold | Disc | General


@dataclass(frozen=True)
class LabelPlan:
    """How to compute every proposition of a task.

    Attributes:
        propositions: The propositions in machine order (bit ``i`` of a
            valuation id is ``propositions[i]``).
        entries: One entry per proposition, in the same order.
        quantities: Every quantity the propositions read, sorted.
        divides: Whether any proposition divides.
    """

    propositions: tuple[str, ...]
    entries: tuple[PlanEntry, ...]
    quantities: tuple[str, ...]
    divides: bool

    @property
    def thresholds(self) -> tuple[Threshold, ...]:
        """The :class:`Threshold` entries, in order."""
        return tuple(e for e in self.entries if isinstance(e, Threshold))

    @property
    def discs(self) -> tuple[Disc, ...]:
        """The :class:`Disc` entries, in order."""
        return tuple(e for e in self.entries if isinstance(e, Disc))

    @property
    def general(self) -> tuple[General, ...]:
        """The :class:`General` entries, in order."""
        return tuple(e for e in self.entries if isinstance(e, General))


def plan_labels(
    propositions: tuple[str, ...],
    predicates: Mapping[str, Predicate],
    points: Mapping[str, tuple[float, ...]],
    position: tuple[str, ...],
) -> LabelPlan:
    """The label plan of a task's propositions.

    Args:
        propositions: The machine's propositions, in order.
        predicates: Proposition -> its compiled predicate (every proposition,
            and every one they use by name).
        points: The task's named points.
        position: The environment's position quantities (what ``near`` measures).
    """
    entries = tuple(_entry(i, p, predicates, points, position) for i, p in enumerate(propositions))
    quantities: set[str] = set()
    for e in entries:
        quantities |= e.predicate.quantities
    divides = any(isinstance(e, General) and e.divides for e in entries)
    return LabelPlan(tuple(propositions), entries, tuple(sorted(quantities)), divides)


def _entry(index, name, predicates, points, position) -> PlanEntry:
    pred = predicates[name]
    e = pred.expr
    if isinstance(e, ast.Compare) and len(e.ops) == 1:
        a, b = e.operands
        qa, cb = _quantity(a, pred, predicates, points), _constant(b, points)
        if qa is not None and cb is not None:
            return Threshold(index, name, pred, qa, e.ops[0], cb)
        ca, qb = _constant(a, points), _quantity(b, pred, predicates, points)
        if ca is not None and qb is not None:
            return Threshold(index, name, pred, qb, _MIRROR[e.ops[0]], ca)
    elif isinstance(e, ast.Call) and e.func == "near" and len(e.args) == 2:
        point, radius = e.args
        r = _constant(radius, points)
        # The compiler refuses a point of another dimension; checked anyway, as it is the shape's premise.
        if isinstance(point, ast.Name) and point.name in points and r is not None:
            centre = points[point.name]
            if len(centre) == len(position):
                return Disc(index, name, pred, tuple(position), centre, r, squared_radius(r))
    return General(index, name, pred, _divides(pred.expr, predicates, frozenset({name})),
                   _box(e, pred, predicates, points, position))


def _box(node, pred, predicates, points, position) -> tuple[tuple[float, float], ...] | None:
    """The bounds a conjunction of position thresholds implies (see :attr:`General.box`), else ``None``."""
    lows = [-math.inf] * len(position)
    highs = [math.inf] * len(position)

    def bound(q: str | None, op: str, c: float | None) -> bool:
        if q is None or c is None or q not in position or op not in ("<", "<=", ">", ">=") or math.isnan(c):
            return False
        axis = position.index(q)
        if op in (">", ">="):
            lows[axis] = max(lows[axis], c)
        else:
            highs[axis] = min(highs[axis], c)
        return True

    def walk(e, seen: frozenset[str], owner: Predicate) -> bool:
        if isinstance(e, ast.Binary) and e.op == "&":
            return walk(e.left, seen, owner) and walk(e.right, seen, owner)
        if isinstance(e, ast.Name) and e.name in predicates and e.name not in points and e.name not in seen:
            used = predicates[e.name]
            return walk(used.expr, seen | {e.name}, used)
        if isinstance(e, ast.Compare):
            for a, op, b in zip(e.operands, e.ops, e.operands[1:]):
                qa, cb = _quantity(a, owner, predicates, points), _constant(b, points)
                if not (bound(qa, op, cb) or bound(_quantity(b, owner, predicates, points), _MIRROR[op], _constant(a, points))):
                    return False
            return True
        return False

    conjunction = (isinstance(node, ast.Binary) and node.op == "&") or (isinstance(node, ast.Compare) and len(node.ops) > 1)
    if not conjunction or not walk(node, frozenset({pred.name}), pred):
        return None
    if any(lo > hi for lo, hi in zip(lows, highs)):
        return None
    return tuple(zip(lows, highs))


def _constant(node: ast.Expr, points: Mapping[str, tuple[float, ...]]) -> float | None:
    """The value of a number, a negated number or a 1D point name, as the predicate compiler computes it."""
    if isinstance(node, ast.Number):
        return node.value
    if isinstance(node, ast.Unary) and node.op == "-" and isinstance(node.arg, ast.Number):
        return -node.arg.value  # negation is exact: the same float as the compiled `-f(v)`
    if isinstance(node, ast.Name) and len(points.get(node.name, ())) == 1:
        return points[node.name][0]
    return None


def _quantity(node: ast.Expr, pred: Predicate, predicates, points) -> str | None:
    """The quantity a name stands for (points and propositions take precedence, as in the compiler)."""
    if isinstance(node, ast.Name):
        n = node.name
        if n not in points and n not in predicates and n in pred.quantities:
            return n
    return None


def _divides(node: ast.Expr, predicates: Mapping[str, Predicate], seen: frozenset[str]) -> bool:
    """Whether ``node`` (or a proposition it names) contains a division."""
    if isinstance(node, ast.Binary) and node.op == "/":
        return True
    if isinstance(node, ast.Name):
        if node.name in predicates and node.name not in seen:
            return _divides(predicates[node.name].expr, predicates, seen | {node.name})
        return False
    if not dataclasses.is_dataclass(node):
        return False
    for f in dataclasses.fields(node):
        value = getattr(node, f.name)
        for child in value if isinstance(value, tuple) else (value,):
            if isinstance(child, ast.Expr) and _divides(child, predicates, seen):
                return True
    return False
