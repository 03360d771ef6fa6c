"""accepts() and compile_formula() take only well-formed inputs and say what to pass."""

from __future__ import annotations

import pytest

from rmdsl import compile_formula

M = compile_formula("F(a & X F b)")


def test_any_iterable_of_label_sets_is_a_trace():
    steps = [{"a"}, {"b"}]
    assert M.accepts(steps)
    assert M.accepts(tuple(steps))
    assert M.accepts(iter(steps))
    assert M.accepts(s for s in steps)
    assert M.accepts([frozenset({"a"}), ["b"]])
    assert M.accepts([("a",), ("b",)])
    assert not M.accepts(iter([{"a"}]))


@pytest.mark.parametrize(
    "trace,needle",
    [
        ([{"a": True}, {"b": False}], "not a dict"),
        ([{"a": True}, {"b": True}], "not a dict"),
        (None, "not NoneType"),
        (5, "not int"),
        ("ab", "not the string"),
        ({"a"}, "not set"),
        ({"a": {"b"}}, "not dict"),
        ([None], "not NoneType"),
        (["ab"], "not the string"),
        ([{1}], "strings"),
    ],
)
def test_malformed_trace_is_a_type_error(trace, needle):
    with pytest.raises(TypeError, match=needle):
        M.accepts(trace)


def test_empty_iterator_is_an_empty_trace():
    with pytest.raises(ValueError, match="non-empty"):
        M.accepts(iter([]))


def test_transition_refuses_a_dict_of_labels():
    with pytest.raises(TypeError, match="not a dict"):
        M.transition(M.initial, {"a": True})


@pytest.mark.parametrize("text", [5, None, b"F a", ["F a"]])
def test_compile_formula_needs_a_string(text):
    with pytest.raises(TypeError, match="as a string"):
        compile_formula(text)
