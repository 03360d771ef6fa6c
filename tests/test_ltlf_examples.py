"""Hand-written examples of the LTLf compiler: state counts, traces, errors."""

from __future__ import annotations

import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(__file__))

import ltlf_reference as ref  # noqa: E402

import rmdsl  # noqa: E402
from rmdsl import Guard, SourceError  # noqa: E402
from rmdsl.syntax import ast, parse_formula, to_text  # noqa: E402


def sequence(n: int, avoid: str | None = "z") -> str:
    """``F(p1 & X F(p2 & ... X F pn))`` (and ``G !avoid``)."""
    text = f"F p{n}"
    for i in range(n - 1, 0, -1):
        text = f"F(p{i} & X {text})"
    return f"{text} & G !{avoid}" if avoid else text


# ------------------------------------------------------------ state counts
@pytest.mark.parametrize(
    "text, states",
    [
        ("F a", 2),
        ("G a", 3),
        ("a U b", 3),
        ("a R b", 4),
        ("X a", 4),
        ("WX a", 4),
        ("X X a", 5),
        ("true", 2),
        ("false", 1),
        ("a", 3),
        ("F a & F b", 4),
        ("F G a", 2),
        ("G F a", 2),
        ("G(a -> X b)", 4),
        ("G(a -> WX b)", 4),
        ("F(a & X F b) & G !c", 4),
        ("a then b", 3),
        ("a then b then c", 4),
        ("either(a then b, c)", 3),
        ("either(a, b)", 2),
        ("F a | !F a", 2),
        ("G a & !G a", 1),
    ],
)
def test_minimal_state_counts(text, states):
    m = rmdsl.compile_formula(text)
    assert m.num_states == states, m.to_json()
    assert rmdsl.minimize(m).num_states == states


@pytest.mark.parametrize("n", range(1, 7))
def test_sequence_with_avoidance_has_n_plus_2_states(n):
    m = rmdsl.compile_formula(sequence(n))
    assert m.num_states == n + 2
    # The `then` form is the same machine.
    steps = " then ".join(f"p{i}" for i in range(1, n + 1))
    m2 = rmdsl.compile_formula(f"({steps}) & G !z") if n > 1 else rmdsl.compile_formula("F p1 & G !z")
    assert rmdsl.equivalent(m, m2)
    assert m2.num_states == n + 2


@pytest.mark.parametrize("n", range(1, 7))
def test_plain_sequence_has_n_plus_1_states(n):
    m = rmdsl.compile_formula(sequence(n, avoid=None))
    assert m.num_states == n + 1
    assert m.terminal == frozenset({n})  # only the accepting sink
    assert m.accepting == frozenset({n})


def test_sequence_family_of_twenty_compiles():
    m = rmdsl.compile_formula(sequence(20))
    assert m.num_states == 22
    goals = [{f"p{i}"} for i in range(1, 21)]
    assert m.accepts(goals)
    assert not m.accepts(goals[:-1])
    assert not m.accepts(goals[:10] + [{"z"}] + goals[10:])
    assert m.accepts([set()] + goals + [set()])
    # All goals at once only achieves the first step.
    assert not m.accepts([{f"p{i}" for i in range(1, 21)}] * 19)
    assert m.accepts([{f"p{i}" for i in range(1, 21)}] * 20)


# --------------------------------------------------------------- accepts()
CASES = [
    ("F a", [[{"a"}], [set(), {"a"}], [{"a"}, set()]], [[set()], [set(), {"b"}]]),
    ("G a", [[{"a"}], [{"a"}, {"a", "b"}]], [[set()], [{"a"}, set()]]),
    ("a U b", [[{"b"}], [{"a"}, {"b"}], [{"a"}, {"a"}, {"b"}, set()]], [[{"a"}], [set(), {"b"}], [{"a"}, {"a"}]]),
    ("a R b", [[{"b"}], [{"b"}, {"b"}], [{"a", "b"}, set()]], [[set()], [{"b"}, set()], [{"a"}]]),
    ("X a", [[set(), {"a"}], [set(), {"a"}, set()]], [[{"a"}], [{"a"}, set()]]),
    ("WX a", [[set()], [set(), {"a"}]], [[{"a"}, set()], [set(), set(), {"a"}]]),
    ("F G a", [[{"a"}], [set(), {"a"}]], [[{"a"}, set()]]),
    ("G F a", [[{"a"}], [set(), {"a"}]], [[{"a"}, set()]]),
    (
        "F(a & X F b) & G !c",
        [[{"a"}, set(), {"b"}], [{"a"}, {"b"}], [{"a"}, {"a", "b"}]],
        [[{"a", "b"}], [{"a"}, {"b"}, {"c"}], [{"b"}, {"a"}], [{"c"}, {"a"}, {"b"}]],
    ),
    ("a then b", [[{"a"}, {"b"}], [{"a"}, set(), {"a", "b"}]], [[{"a", "b"}], [{"b"}, {"a"}]]),
    (
        "either(a then b, c then d)",
        [[{"a"}, {"b"}], [{"c"}, {"d"}], [{"a", "c"}, {"d"}], [{"a", "c"}, {"b"}], [set(), {"c"}, {"a"}, {"d"}]],
        [[{"a"}, {"c"}, {"d"}], [{"c"}, {"a"}, {"b"}], [{"a"}], [{"a", "b"}]],
    ),
    (
        "a then either(b, c then d) then e",
        [[{"a"}, {"b"}, {"e"}], [{"a"}, {"c"}, {"d"}, {"e"}], [{"a"}, {"b", "c"}, {"e"}]],
        [[{"a"}, {"b"}, {"d"}], [{"a"}, {"c"}, {"b"}, {"e"}], [{"a", "b"}, {"e"}], [{"a"}, {"c"}, {"d", "e"}]],
    ),
    ("true", [[set()], [{"a"}]], []),
    ("false", [], [[set()], [{"a"}]]),
]


@pytest.mark.parametrize("text, yes, no", CASES)
def test_accepts(text, yes, no):
    m = rmdsl.compile_formula(text)
    f = parse_formula(text)
    for t in yes:
        assert m.accepts(t), t
        assert ref.satisfies(f, t), t
    for t in no:
        assert not m.accepts(t), t
        assert not ref.satisfies(f, t), t


def test_rewards_and_terminals():
    m = rmdsl.compile_formula("F(a & X F b) & G !c", reward=2.5)
    u, r = m.step(m.initial, {"a"})
    assert r == 0.0 and u not in m.terminal
    u, r = m.step(u, {"b"})
    assert r == 2.5 and u in m.accepting and u not in m.terminal
    u2, r = m.step(u, {"b"})
    assert (u2, r) == (u, 0.0)
    u3, r = m.step(u, {"c"})
    assert r == 0.0 and u3 in m.terminal and u3 not in m.accepting
    assert m.step(u3, {"a", "b"}) == (u3, 0.0)  # terminal states absorb
    assert m.accepts([{"a"}, {"b", "zzz"}])  # unknown propositions are ignored


def test_domain_constraint():
    m = rmdsl.compile_formula("F a & F b", domain="!(a & b)")
    assert m.propositions == ("a", "b")
    assert m.accepts([{"a"}, {"b"}])
    with pytest.raises(ValueError):
        m.accepts([{"a", "b"}])
    # Under the constraint `F a & F b` cannot be met in one step: the state
    # "both at once" is gone, but the count stays that of the plain machine.
    assert m.num_states == rmdsl.compile_formula("F a & F b").num_states
    g = rmdsl.compile_formula("F a & F b", domain=~(Guard.var("a") & Guard.var("b")))
    assert rmdsl.equivalent(m, g)
    # Domain propositions the formula does not mention join the machine.
    m = rmdsl.compile_formula("F a", domain="!(a & d)")
    assert m.propositions == ("a", "d")
    # Under `a` every step has a, so `G a` is satisfied from the start.
    m = rmdsl.compile_formula("G a", domain="a")
    assert m.num_states == 2 and m.accepts([{"a"}])


# ------------------------------------------------------------------ errors
def test_empty_trace_is_refused():
    m = rmdsl.compile_formula("F a")
    with pytest.raises(ValueError):
        m.accepts([])


@pytest.mark.parametrize(
    "text, name",
    [("F A", "A"), ("G Apple", "Apple"), ("F a & B", "B"), ("X1 U a", "X1"), ("F aB", "aB"), ("F then", "then"), ("G Fa", "Fa")],
)
def test_bad_proposition_names(text, name):
    with pytest.raises(SourceError) as info:
        rmdsl.compile_formula(text)
    assert repr(name) in str(info.value)
    assert info.value.span is not None
    assert text[info.value.span.column - 1 :].startswith(name)


@pytest.mark.parametrize("text", ["F a then b", "either(X a, b)", "a then G b", "forever(a then b)", "either(either(a, b) then c, d)"])
def test_misused_sequencing_is_refused(text):
    with pytest.raises(SourceError):
        rmdsl.compile_formula(text)


@pytest.mark.parametrize("text", ["F", "a &", "either(a)", "a U", "(a", "X X"])
def test_syntax_errors(text):
    with pytest.raises(SourceError):
        rmdsl.compile_formula(text)


@pytest.mark.parametrize("text", ["_a", "a_1", "x9", "f", "g", "u", "r", "x", "wx", "then_x", "either1", "true_"])
def test_lowercase_names_are_fine(text):
    m = rmdsl.compile_formula(f"F {text}")
    assert m.propositions == (text,)
    assert m.accepts([{text}])


# ------------------------------------------------------------- printing
a, b, c = ast.Prop("a"), ast.Prop("b"), ast.Prop("c")


@pytest.mark.parametrize(
    "f, text",
    [
        (ast.Implies(ast.Implies(a, b), c), "(a -> b) -> c"),
        (ast.Implies(a, ast.Implies(b, c)), "a -> b -> c"),
        (ast.Iff(ast.Iff(a, b), c), "a <-> b <-> c"),
        (ast.Iff(a, ast.Iff(b, c)), "a <-> (b <-> c)"),
        (ast.Until(ast.Until(a, b), c), "(a U b) U c"),
        (ast.Until(a, ast.Release(b, c)), "a U b R c"),
        (ast.Release(ast.Until(a, b), c), "(a U b) R c"),
        (ast.Not(ast.And(a, b)), "!(a & b)"),
        (ast.And(ast.Or(a, b), c), "(a | b) & c"),
        (ast.Or(ast.And(a, b), c), "a & b | c"),
        (ast.And(ast.Until(a, b), c), "a U b & c"),
        (ast.Until(ast.And(a, b), c), "(a & b) U c"),
        (ast.Until(ast.Next(a), ast.Not(b)), "X a U !b"),
        (ast.Next(ast.Until(a, b)), "X (a U b)"),
        (ast.WeakNext(ast.Not(ast.Eventually(a))), "WX !F a"),
        (ast.Then((ast.Or(a, b), ast.Implies(c, a))), "a | b then c -> a"),
        (ast.Next(ast.Then((a, b))), "X (a then b)"),
        (ast.Iff(ast.Then((a, b)), c), "(a then b) <-> c"),
        (ast.Either((ast.Then((a, b)), c)), "either(a then b, c)"),
        (ast.Forever(ast.Then((a, ast.Either((b, c))))), "forever(a then either(b, c))"),
        (ast.Not(ast.Const(True)), "!true"),
    ],
)
def test_printer_precedence(f, text):
    assert to_text(f) == text
    assert parse_formula(text) == f


def test_parser_flattens_sequences():
    flat = ast.Then((a, b, c))
    assert parse_formula("(a then b) then c") == flat
    assert parse_formula("a then (b then c)") == flat
    assert parse_formula("a then b then c") == flat
    assert rmdsl.equivalent(rmdsl.compile_formula("(a then b) then c"), rmdsl.compile_formula("a then b then c"))
