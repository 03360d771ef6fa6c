"""Compiling bare formulas given as text (the ``rmdsl.compile_formula`` entry point)."""

from __future__ import annotations

import re

from rmdsl.automaton.guards import Guard
from rmdsl.automaton.machine import RewardMachine
from rmdsl.compiler.ltlf import compile_ltlf, propositions_of
from rmdsl.errors import SourceError
from rmdsl.syntax import ast, parse_formula

_PROP_RE = re.compile(r"[a-z_][a-z0-9_]*\Z")
#: Words of the formula language that cannot be proposition names.
KEYWORDS = frozenset({"then", "either", "forever", "true", "false", "X", "WX", "F", "G", "U", "R"})


def compile_formula(
    text: str,
    *,
    reward: float = 1.0,
    domain: str | Guard | None = None,
    name: str | None = None,
) -> RewardMachine:
    """Compiles a bare LTLf formula to its minimal DFA, as a reward machine.

    Propositions are lowercase identifiers; operators are ``! & | -> <->``,
    ``X WX F G U R``, ``true``/``false`` and the sequencing forms
    ``then``/``either(...)``. The machine's :meth:`~RewardMachine.accepts` is LTLf
    satisfaction on finite non-empty traces; entering an accepting state pays
    ``reward``; the accepting/rejecting sinks are terminal.

    Args:
        text: The formula.
        reward: Reward paid on becoming accepting.
        domain: Optional constraint on valuations (a propositional formula or
            a :class:`Guard`), e.g. ``"!(a & b)"``.
        name: Optional machine name.

    Raises:
        SourceError: Syntax errors or misnamed propositions, located in ``text``.
        TypeError: ``text`` is not a string.
    """
    if not isinstance(text, str):
        raise TypeError(
            f"compile_formula() takes the formula as a string, e.g. \"F(a & X F b)\", not {type(text).__name__} {text!r}"
        )
    f = parse_formula(text)
    for p in ast.prop_nodes(f):
        if not _PROP_RE.match(p.name) or p.name in KEYWORDS:
            raise SourceError(
                f"{p.name!r} is not a proposition name",
                text=text,
                span=p.span,
                hint="propositions are lowercase identifiers; operators are the uppercase keywords X WX F G U R",
            )
    if isinstance(domain, str):
        from rmdsl.compiler.guards import guard_from_ast
        from rmdsl.syntax import parse_guard

        domain = guard_from_ast(parse_guard(domain))
    props = propositions_of(f)
    if domain is not None:
        props += [p for p in sorted(domain.support) if p not in props]
    return compile_ltlf(f, props, domain=domain, reward=reward, name=name or text, text=text)
