"""Propositional formulas (AST) to :class:`~rmdsl.automaton.guards.Guard`."""

from __future__ import annotations

from collections.abc import Callable

from rmdsl.automaton.guards import Guard
from rmdsl.compiler.ltlf import is_propositional
from rmdsl.errors import SourceError
from rmdsl.syntax import ast


def guard_from_ast(
    f: ast.Formula,
    check_name: Callable[[ast.Prop], None] | None = None,
    *,
    text: str | None = None,
    filename: str | None = None,
) -> Guard:
    """Converts a propositional formula to a guard.

    Args:
        f: The formula; temporal operators are refused.
        check_name: Called on every proposition (e.g. to refuse undefined ones).
        text: Source text, for error messages.
        filename: Source file name, for error messages.

    Raises:
        SourceError: The formula uses temporal operators.
    """
    if not is_propositional(f):
        raise SourceError(
            "a guard must be propositional (only ! & | -> <-> true false)",
            text=text,
            filename=filename,
            span=f.span,
        )

    def go(g: ast.Formula) -> Guard:
        match g:
            case ast.Const(value=v):
                return Guard.true() if v else Guard.false()
            case ast.Prop():
                if check_name is not None:
                    check_name(g)
                return Guard.var(g.name)
            case ast.Not(arg=a):
                return ~go(a)
            case ast.And(left=a, right=b):
                return go(a) & go(b)
            case ast.Or(left=a, right=b):
                return go(a) | go(b)
            case ast.Implies(left=a, right=b):
                return go(a) >> go(b)
            case ast.Iff(left=a, right=b):
                x, y = go(a), go(b)
                return (x & y) | (~x & ~y)
        raise TypeError(g)  # pragma: no cover - is_propositional() guards this

    return go(f)
