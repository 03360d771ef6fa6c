"""Hypothesis strategies for formulas, traces and sequencing forms."""

from __future__ import annotations

import functools
import itertools

from hypothesis import strategies as st

from rmdsl.syntax import ast

ALPHABET = ("a", "b", "c")
#: Names the parser must read as propositions although they start like
#: operators or keywords (only for print/parse round trips: compile_formula
#: refuses uppercase names).
TRICKY_NAMES = ("Xa", "Fb", "Gc", "WXd", "Ue", "Rf", "then_", "eithers", "forever1", "truex", "_p", "x9")

props = st.sampled_from(ALPHABET)


def all_valuations(alphabet=ALPHABET) -> list[frozenset[str]]:
    """Every subset of ``alphabet``."""
    return [
        frozenset(c)
        for k in range(len(alphabet) + 1)
        for c in itertools.combinations(alphabet, k)
    ]


def all_traces(max_len: int, alphabet=ALPHABET, min_len: int = 1, valuations=None):
    """Every trace of length ``min_len .. max_len`` (iterator)."""
    vals = all_valuations(alphabet) if valuations is None else list(valuations)
    for n in range(min_len, max_len + 1):
        yield from (list(t) for t in itertools.product(vals, repeat=n))


def leaves(names=props, const_weight: int = 1) -> st.SearchStrategy[ast.Formula]:
    consts = st.booleans().map(ast.Const)
    return st.one_of(*([names.map(ast.Prop)] * 4 + [consts] * const_weight))


_UNARY = (ast.Not, ast.Next, ast.WeakNext, ast.Eventually, ast.Always)
_BINARY = (ast.And, ast.Or, ast.Implies, ast.Iff, ast.Until, ast.Release)
_PROP_BINARY = (ast.And, ast.Or, ast.Implies, ast.Iff)


def _unary(sub, ops=_UNARY):
    return st.tuples(st.sampled_from(ops), sub).map(lambda t: t[0](t[1]))


def _binary(sub, ops):
    return st.tuples(st.sampled_from(ops), sub, sub).map(lambda t: t[0](t[1], t[2]))


@functools.cache
def propositional(depth: int = 2, names=props) -> st.SearchStrategy[ast.Formula]:
    """Propositional formulas (``! & | -> <->``) of depth 1..``depth`` (an operator on top)."""
    if depth <= 0:
        return leaves(names)
    sub = propositional_any(depth - 1, names)
    return st.one_of(_unary(sub, (ast.Not,)), _binary(sub, _PROP_BINARY), _binary(sub, _PROP_BINARY))


@functools.cache
def propositional_any(depth: int, names=props) -> st.SearchStrategy[ast.Formula]:
    """Like :func:`propositional`, but may also be a bare leaf."""
    return leaves(names) if depth <= 0 else st.one_of(leaves(names), propositional(depth, names))


@functools.cache
def ltl(depth: int = 3, names=props) -> st.SearchStrategy[ast.Formula]:
    """Plain LTLf formulas (all operators) of depth 1..``depth`` (an operator on top)."""
    if depth <= 0:
        return leaves(names)
    sub = ltl_any(depth - 1, names)
    return st.one_of(_unary(sub), _binary(sub, _BINARY), _binary(sub, _BINARY))


@functools.cache
def ltl_any(depth: int, names=props) -> st.SearchStrategy[ast.Formula]:
    """Like :func:`ltl`, but may also be a bare leaf."""
    return leaves(names) if depth <= 0 else st.one_of(leaves(names), ltl(depth, names))


def traces(alphabet=ALPHABET, min_size: int = 1, max_size: int = 6, valuations=None):
    """Random non-empty traces (lists of frozensets)."""
    vals = all_valuations(alphabet) if valuations is None else list(valuations)
    return st.lists(st.sampled_from(vals), min_size=min_size, max_size=max_size)


# ------------------------------------------------------------- sequencing
def goals():
    """Propositional goals of sequence steps (mostly single propositions)."""
    return st.one_of(props.map(ast.Prop), props.map(ast.Prop), propositional_any(1))


@functools.cache
def seq_steps(depth: int) -> st.SearchStrategy[ast.Formula]:
    """One step of a sequence: a goal, or (depth permitting) a nested either/then."""
    if depth <= 0:
        return goals()
    return st.one_of(goals(), goals(), either(depth - 1), then(depth - 1))


@functools.cache
def then(depth: int = 2) -> st.SearchStrategy[ast.Formula]:
    """``s1 then s2 ...`` with 2..4 steps (steps may be nested Then: the parser flattens them)."""
    return st.lists(seq_steps(depth), min_size=2, max_size=4).map(lambda s: ast.Then(tuple(s)))


@functools.cache
def branch(depth: int) -> st.SearchStrategy[ast.Formula]:
    """A branch of either(...): a goal, or a Then whose first step is a goal."""
    rest = st.lists(seq_steps(depth), min_size=1, max_size=2)
    as_then = st.tuples(goals(), rest).map(lambda t: ast.Then((t[0], *t[1])))
    return st.one_of(goals(), as_then)


@functools.cache
def either(depth: int = 2) -> st.SearchStrategy[ast.Formula]:
    """``either(b1, ..., bk)`` with 2..3 branches."""
    return st.lists(branch(depth), min_size=2, max_size=3).map(lambda b: ast.Either(tuple(b)))


@functools.cache
def sequencing(depth: int = 2) -> st.SearchStrategy[ast.Formula]:
    """Sequencing forms, alone or under LTLf operators."""
    core = st.one_of(then(depth), either(depth))
    mixed_leaf = st.one_of(core, leaves())
    mixed = st.one_of(
        _unary(mixed_leaf),
        _binary(st.one_of(mixed_leaf, ltl_any(1)), _BINARY),
    )
    return st.one_of(core, core, mixed)


# ------------------------------------------------------ syntax round trips
tricky_props = st.sampled_from(ALPHABET + TRICKY_NAMES)


@functools.cache
def any_formula(depth: int = 4) -> st.SearchStrategy[ast.Formula]:
    """Any AST the parser can produce: LTLf plus then/either/forever anywhere.

    ``Then`` gets at least two steps, none of them a ``Then`` (the parser
    flattens nested sequences).
    """
    base = leaves(tricky_props)
    if depth <= 0:
        return base
    sub = any_formula(depth - 1)
    non_then = sub.filter(lambda f: not isinstance(f, ast.Then))
    return st.one_of(
        base,
        _unary(sub),
        _binary(sub, _BINARY),
        _binary(sub, _BINARY),
        st.lists(non_then, min_size=2, max_size=4).map(lambda s: ast.Then(tuple(s))),
        st.lists(sub, min_size=2, max_size=3).map(lambda b: ast.Either(tuple(b))),
        sub.map(ast.Forever),
    )


# -------------------------------------------------------- richer formulas
def _p(name: str) -> ast.Formula:
    return ast.Prop(name)


_PATTERNS = (
    lambda p, q: ast.Eventually(_p(p)),
    lambda p, q: ast.Always(_p(p)),
    lambda p, q: ast.Next(_p(p)),
    lambda p, q: ast.WeakNext(_p(p)),
    lambda p, q: ast.Next(ast.Next(_p(p))),
    lambda p, q: ast.Until(_p(p), _p(q)),
    lambda p, q: ast.Release(_p(p), _p(q)),
    lambda p, q: ast.Until(ast.Not(_p(p)), _p(q)),
    lambda p, q: ast.Eventually(ast.And(_p(p), ast.Next(ast.Eventually(_p(q))))),
    lambda p, q: ast.Always(ast.Implies(_p(p), ast.Next(_p(q)))),
    lambda p, q: ast.Always(ast.Implies(_p(p), ast.WeakNext(_p(q)))),
    lambda p, q: ast.Always(ast.Implies(_p(p), ast.Eventually(_p(q)))),
    lambda p, q: ast.Eventually(ast.Always(_p(p))),
    lambda p, q: ast.Always(ast.Eventually(_p(p))),
    lambda p, q: ast.Always(ast.Not(_p(p))),
    lambda p, q: ast.Eventually(ast.And(_p(p), ast.Next(_p(q)))),
)

pattern = st.tuples(st.sampled_from(_PATTERNS), props, props).map(lambda t: t[0](t[1], t[2]))


def rich():
    """Boolean combinations of 2-3 common temporal patterns (bigger automata)."""
    pair = _binary(pattern, (ast.And, ast.Or, ast.Implies, ast.And))
    triple = st.tuples(st.sampled_from((ast.And, ast.Or)), pair, pattern).map(lambda t: t[0](t[1], t[2]))
    return st.one_of(pair, triple, _binary(st.one_of(pattern, ltl_any(1)), (ast.Until, ast.Release)))


# ------------------------------------------------- random reward machines
MACHINE_PROPS = ("a", "b")


@st.composite
def reward_machines(draw, max_states: int = 5, props=MACHINE_PROPS):
    """Random deterministic, complete reward machines: one edge per valuation."""
    from rmdsl.automaton.guards import Guard
    from rmdsl.automaton.machine import Edge, Reward, RewardMachine

    n = draw(st.integers(1, max_states))
    terminal = draw(st.sets(st.integers(0, n - 1), max_size=max(0, n - 1)))
    vals = all_valuations(props)
    edges = []
    for u in range(n):
        if u in terminal:
            continue
        for v in vals:
            target = draw(st.integers(0, n - 1))
            reward = draw(st.sampled_from((0.0, 0.0, 1.0)))
            edges.append(Edge(u, target, Guard.valuation(v, props), Reward.of(reward)))
    accepting = draw(st.sets(st.integers(0, n - 1)))
    return RewardMachine(
        propositions=props,
        num_states=n,
        initial=0,
        edges=tuple(edges),
        terminal=frozenset(terminal),
        accepting=frozenset(accepting),
    )


@st.composite
def perturbed_machine(draw, m):
    """``m`` with one edge's target or reward changed (maybe a no-op)."""
    from rmdsl.automaton.machine import Edge, Reward

    if not m.edges:
        return m
    edges = list(m.edges)
    i = draw(st.integers(0, len(edges) - 1))
    e = edges[i]
    if draw(st.booleans()):
        edges[i] = Edge(e.source, draw(st.integers(0, m.num_states - 1)), e.guard, e.reward)
    else:
        edges[i] = Edge(e.source, e.target, e.guard, Reward.of(1.0 - e.reward.constant))
    return m.with_changes(edges=tuple(edges))
