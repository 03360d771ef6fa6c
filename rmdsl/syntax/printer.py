"""Printing formulas back to source text with minimal parentheses.

``parse_formula(to_text(f)) == f`` holds for every formula (tested with
hypothesis), so printed formulas can be pasted back into task files.
"""

from __future__ import annotations

from rmdsl.syntax import ast

_UNARY_OPS = {ast.Not: "!", ast.Next: "X ", ast.WeakNext: "WX ", ast.Eventually: "F ", ast.Always: "G "}
# Binary operators: symbol, precedence (higher binds tighter), right-associative?
_BINARY_OPS = {
    ast.Iff: ("<->", 1, False),
    ast.Implies: ("->", 2, True),
    ast.Or: ("|", 3, False),
    ast.And: ("&", 4, False),
    ast.Until: ("U", 5, True),
    ast.Release: ("R", 5, True),
}
_THEN, _UNARY, _ATOM = 0, 6, 7


def _prec(f: ast.Formula) -> int:
    if isinstance(f, ast.Then):
        return _THEN
    if isinstance(f, tuple(_BINARY_OPS)):
        return _BINARY_OPS[type(f)][1]
    if isinstance(f, tuple(_UNARY_OPS)):
        return _UNARY
    return _ATOM


def to_text(f: ast.Formula) -> str:
    """Renders a formula in the concrete syntax of :func:`parse_formula`."""

    def wrap(g: ast.Formula, min_prec: int) -> str:
        text = go(g)
        return f"({text})" if _prec(g) < min_prec else text

    def go(g: ast.Formula) -> str:
        match g:
            case ast.Const(value=v):
                return "true" if v else "false"
            case ast.Prop(name=n):
                return n
            case ast.Then(steps=steps):
                return " then ".join(wrap(s, _THEN + 1) for s in steps)
            case ast.Either(branches=bs):
                return "either(" + ", ".join(go(b) for b in bs) + ")"
            case ast.Forever(body=b):
                return f"forever({go(b)})"
        if type(g) in _UNARY_OPS:
            return _UNARY_OPS[type(g)] + wrap(g.arg, _UNARY)  # type: ignore[attr-defined]
        if type(g) in _BINARY_OPS:
            sym, prec, right = _BINARY_OPS[type(g)]
            left_min, right_min = (prec + 1, prec) if right else (prec, prec + 1)
            return f"{wrap(g.left, left_min)} {sym} {wrap(g.right, right_min)}"  # type: ignore[attr-defined]
        raise TypeError(f"not a formula: {g!r}")

    return go(f)
