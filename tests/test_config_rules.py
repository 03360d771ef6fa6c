"""The config rule table against the dataclass's real types, and a property test of its coercion.

:data:`RULES` is the one table that coerces and checks every key. These tests
tie it to the annotations of :class:`TrainConfig` (so a key's rule cannot
drift from its type) and check, for values generated from each rule, that
every layer means the same: the value itself, its YAML text through
``--set key=value``, and a whole configuration written with ``to_yaml`` and
read back.
"""

from __future__ import annotations

import types
import typing

import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from rmdsl.runs.config import KEYS, RULES, TrainConfig, coerce, make_config, parse_set

_KIND_OF_TYPE = {int: "int", float: "float", bool: "bool", str: "str"}


def _kind_and_optional(annotation) -> tuple[str, bool]:
    args = typing.get_args(annotation)
    optional = isinstance(annotation, types.UnionType) and type(None) in args
    if optional:
        (annotation,) = [a for a in args if a is not type(None)]
    if typing.get_origin(annotation) is list and typing.get_args(annotation) == (int,):
        return "int_list", optional
    return _KIND_OF_TYPE[annotation], optional


def test_each_rule_matches_its_fields_real_type():
    hints = typing.get_type_hints(TrainConfig)
    assert set(hints) == set(KEYS) == set(RULES)
    for key in KEYS:
        kind, optional = _kind_and_optional(hints[key])
        assert (RULES[key].kind, RULES[key].optional) == (kind, optional), key


def _bounded(rule, kind):
    lo = rule.low if rule.low is not None else -(10**9 if kind == "int" else 1e9)
    hi = rule.high if rule.high is not None else (10**9 if kind == "int" else 1e9)
    if kind == "int":
        lo = int(lo) + (1 if rule.low_open else 0)
        return st.integers(min_value=int(lo), max_value=int(hi))
    return st.floats(min_value=lo, max_value=hi, exclude_min=rule.low_open, allow_nan=False, allow_infinity=False)


def valid_values(key: str) -> st.SearchStrategy:
    """Values the rule of ``key`` accepts, as a YAML file would hold them."""
    rule = RULES[key]
    if rule.choices is not None:
        base = st.sampled_from(rule.choices)
    elif rule.kind == "bool":
        base = st.booleans()
    elif rule.kind == "str":
        if rule.pattern is not None:
            samples = {"device": ["cpu", "cuda", "cuda:1", "auto", "mps"], "env_id": ["rmdsl/PointMass1D-v0", "Ant-v5"]}
            base = st.sampled_from(samples[key])
        else:
            base = st.text(alphabet="abcdefghijklmnopqrstuvwxyz_./-0123456789", min_size=1, max_size=12)
    elif rule.kind == "int_list":
        base = st.lists(_bounded(rule, "int"), min_size=1, max_size=min(rule.max_len or 4, 4))
    else:
        base = _bounded(rule, rule.kind)
    return st.one_of(st.none(), base) if rule.optional else base


@settings(max_examples=25, deadline=None)
@given(st.data())
def test_valid_values_mean_the_same_in_every_layer(data):
    for key in KEYS:
        value = data.draw(valid_values(key), label=key)
        assert coerce(key, value) == value
        # --set key=<the value as YAML text>; text keys take the text as typed.
        text = value if isinstance(value, str) else yaml.safe_dump(value, default_flow_style=True).strip()
        text = text.removesuffix("\n...").strip()
        (got,) = parse_set([f"{key}={text}"]).values()
        got = coerce(key, got)
        assert got == value and type(got) is type(value), (key, value, text, got)


@settings(max_examples=25, deadline=None)
@given(st.data())
def test_a_whole_config_survives_its_yaml(data):
    keys = data.draw(st.lists(st.sampled_from([k for k in KEYS if k != "task"]), max_size=8, unique=True))
    settings_ = {"task": "t.rm"}
    for key in keys:
        settings_[key] = data.draw(valid_values(key), label=key)
    try:
        config = make_config(settings_)
    except Exception as exc:  # noqa: BLE001 - only the rules *between* keys may refuse a valid value
        from rmdsl.errors import RmdslError

        assert isinstance(exc, RmdslError)
        return
    again = make_config(yaml.safe_load(config.to_yaml()))
    assert again.to_dict() == config.to_dict()
