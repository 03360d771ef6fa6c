"""Abstract syntax of the rmdsl language.

Every node is a frozen dataclass. Positions (:class:`~rmdsl.errors.Span`) are
kept on each node for error messages but excluded from equality and hashing,
so structurally equal formulas compare equal wherever they were written.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from rmdsl.errors import Span


def _span() -> Span | None:
    return field(default=None, compare=False, repr=False, kw_only=True)  # type: ignore[return-value]


# ----------------------------------------------------------------- formulas
@dataclass(frozen=True)
class Formula:
    """Base class of temporal (and propositional) formulas."""

    span: Span | None = _span()


@dataclass(frozen=True)
class Const(Formula):
    """``true`` or ``false``."""

    value: bool


@dataclass(frozen=True)
class Prop(Formula):
    """A proposition."""

    name: str


@dataclass(frozen=True)
class Not(Formula):
    """``!arg``."""

    arg: Formula


@dataclass(frozen=True)
class Next(Formula):
    """``X arg``: a next step exists and ``arg`` holds there (strong next)."""

    arg: Formula


@dataclass(frozen=True)
class WeakNext(Formula):
    """``WX arg``: the trace ends here or ``arg`` holds at the next step."""

    arg: Formula


@dataclass(frozen=True)
class Eventually(Formula):
    """``F arg``."""

    arg: Formula


@dataclass(frozen=True)
class Always(Formula):
    """``G arg``."""

    arg: Formula


@dataclass(frozen=True)
class And(Formula):
    """``left & right``."""

    left: Formula
    right: Formula


@dataclass(frozen=True)
class Or(Formula):
    """``left | right``."""

    left: Formula
    right: Formula


@dataclass(frozen=True)
class Implies(Formula):
    """``left -> right``."""

    left: Formula
    right: Formula


@dataclass(frozen=True)
class Iff(Formula):
    """``left <-> right``."""

    left: Formula
    right: Formula


@dataclass(frozen=True)
class Until(Formula):
    """``left U right``."""

    left: Formula
    right: Formula


@dataclass(frozen=True)
class Release(Formula):
    """``left R right``."""

    left: Formula
    right: Formula


@dataclass(frozen=True)
class Then(Formula):
    """``s1 then s2 then ...``: strict sequence of goals.

    Each step is reached at some time; the next step counts only from the
    step after.
    """

    steps: tuple[Formula, ...]


@dataclass(frozen=True)
class Either(Formula):
    """``either(b1, b2, ...)``: committed choice by the first goal reached."""

    branches: tuple[Formula, ...]


@dataclass(frozen=True)
class Forever(Formula):
    """``forever(body)``: repeat ``body`` forever, paying per completed cycle."""

    body: Formula


UNARY = (Not, Next, WeakNext, Eventually, Always)
BINARY = (And, Or, Implies, Iff, Until, Release)


def children(f: Formula) -> tuple[Formula, ...]:
    """The direct subformulas of ``f``, left to right."""
    if isinstance(f, UNARY):
        return (f.arg,)  # type: ignore[attr-defined]
    if isinstance(f, BINARY):
        return (f.left, f.right)  # type: ignore[attr-defined]
    if isinstance(f, Then):
        return f.steps
    if isinstance(f, Either):
        return f.branches
    if isinstance(f, Forever):
        return (f.body,)
    return ()


def prop_nodes(f: Formula) -> list[Prop]:
    """Every proposition occurrence in ``f``, in source order (iteratively, so deep formulas are fine)."""
    out: list[Prop] = []
    stack = [f]
    while stack:
        g = stack.pop()
        if isinstance(g, Prop):
            out.append(g)
        else:
            stack.extend(reversed(children(g)))
    return out


# --------------------------------------------------------------- expressions
@dataclass(frozen=True)
class Expr:
    """Base class of predicate expressions (numbers, Booleans, points)."""

    span: Span | None = _span()


@dataclass(frozen=True)
class Number(Expr):
    """A numeric literal."""

    value: float


@dataclass(frozen=True)
class BoolLit(Expr):
    """``true`` / ``false`` in an expression."""

    value: bool


@dataclass(frozen=True)
class Name(Expr):
    """A reference to a point, an env quantity or a proposition."""

    name: str


@dataclass(frozen=True)
class Call(Expr):
    """A function call such as ``near(A, 0.8)`` or ``abs(x)``."""

    func: str
    args: tuple[Expr, ...]


@dataclass(frozen=True)
class TupleExpr(Expr):
    """A coordinate tuple ``(x, y)``."""

    items: tuple[Expr, ...]


@dataclass(frozen=True)
class Unary(Expr):
    """``-e`` or ``!e``."""

    op: str
    arg: Expr


@dataclass(frozen=True)
class Binary(Expr):
    """Arithmetic ``+ - * /`` or logical ``& |``."""

    op: str
    left: Expr
    right: Expr


@dataclass(frozen=True)
class Compare(Expr):
    """A (possibly chained) comparison ``a <= b < c``."""

    operands: tuple[Expr, ...]
    ops: tuple[str, ...]


# ------------------------------------------------------------------ rewards
@dataclass(frozen=True)
class RewardExpr:
    """A linear reward: ``constant + sum(coefficient * info[term])``."""

    constant: float
    terms: tuple[tuple[str, float, Span | None], ...]
    span: Span | None = _span()


# --------------------------------------------------------------- task files
@dataclass(frozen=True)
class Statement:
    """Base class of task-file statements."""

    span: Span | None = _span()


@dataclass(frozen=True)
class TaskStmt(Statement):
    """``task NAME "description"``."""

    name: str
    description: str | None


@dataclass(frozen=True)
class DescriptionStmt(Statement):
    """``description "..."``."""

    text: str


@dataclass(frozen=True)
class EnvArg:
    """One keyword argument of the environment binding."""

    name: str
    value: object
    span: Span | None = _span()


@dataclass(frozen=True)
class EnvStmt(Statement):
    """``env "Id" { key = value, ... }``."""

    env_id: str
    args: tuple[EnvArg, ...]


@dataclass(frozen=True)
class MaxStepsStmt(Statement):
    """``max_steps N``: the time limit (truncation)."""

    steps: float


@dataclass(frozen=True)
class StartStmt(Statement):
    """``start q ~ dist(args)`` or ``start q = value``."""

    quantity: str
    distribution: str
    args: tuple[Expr, ...]


@dataclass(frozen=True)
class PointStmt(Statement):
    """``point NAME = expr``."""

    name: str
    value: Expr


@dataclass(frozen=True)
class PropStmt(Statement):
    """``prop NAME = predicate``."""

    name: str
    predicate: Expr


@dataclass(frozen=True)
class ExclusiveStmt(Statement):
    """``exclusive a, b, c``: at most one of them holds at a time."""

    names: tuple[tuple[str, Span | None], ...]


@dataclass(frozen=True)
class AssumeStmt(Statement):
    """``assume formula``: a propositional invariant of every valuation."""

    formula: Formula


@dataclass(frozen=True)
class SpecStmt(Statement):
    """``spec formula``."""

    formula: Formula


@dataclass(frozen=True)
class RewardStmt(Statement):
    """``reward complete|cycle|step|fail|env_end expr``."""

    kind: str
    reward: RewardExpr


@dataclass(frozen=True)
class MachineInitial(Statement):
    """``initial u`` inside a machine block."""

    state: str


@dataclass(frozen=True)
class MachineTerminal(Statement):
    """``terminal u, v`` inside a machine block."""

    states: tuple[str, ...]


@dataclass(frozen=True)
class MachineEdge(Statement):
    """``u -> v : guard [reward r]``; ``guard`` is ``None`` for ``else``."""

    source: str
    target: str
    guard: Formula | None
    reward: RewardExpr | None


@dataclass(frozen=True)
class MachineStmt(Statement):
    """``machine { ... }``: an explicit reward machine."""

    items: tuple[Statement, ...]


@dataclass(frozen=True)
class SourceExpr:
    """Where a declared quantity is read: ``kind[key]`` or ``kind[key].field``.

    The parser keeps what was written; the compiler
    (:mod:`rmdsl.compiler.quantities`) checks the kind, the key and the field.

    Attributes:
        kind: The name before the bracket (``info``, ``obs``, ``body``, ...).
        key: The text inside the bracket: a string's value, or a number as written.
        quoted: Whether ``key`` was a string.
        field: The name after the dot, or ``None``.
    """

    kind: str
    key: str
    quoted: bool
    field: str | None
    span: Span | None = _span()


@dataclass(frozen=True)
class QuantityStmt(Statement):
    """``quantity NAME = source else source ...``."""

    name: str
    sources: tuple[SourceExpr, ...]


@dataclass(frozen=True)
class PositionStmt(Statement):
    """``position a, b``: the position quantities, in coordinate order."""

    names: tuple[tuple[str, Span | None], ...]


@dataclass(frozen=True)
class TermStmt(Statement):
    """``term a, b`` (reward terms) or ``cost a, b`` (reward terms that are never positive)."""

    names: tuple[tuple[str, Span | None], ...]
    cost: bool


@dataclass(frozen=True)
class DomainStmt(Statement):
    """``domain "Id", ... { key = value, ... }`` in a domain file."""

    env_ids: tuple[str, ...]
    args: tuple[EnvArg, ...]


@dataclass(frozen=True)
class TaskFile:
    """A parsed task file."""

    statements: tuple[Statement, ...]
    text: str = field(compare=False, repr=False)
    filename: str | None = field(default=None, compare=False)
