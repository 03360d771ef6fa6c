"""The config rule table against the dataclass's real types, and a property test of its coercion.

:data:`RULES` is the one table that coerces and checks every key. These tests
tie it to the annotations of :class:`TrainConfig` (so a key's rule cannot
drift from its type) and check, for values generated from each rule, that
every layer means the same: the value itself, its YAML text through
``--set key=value``, and a whole configuration written with ``to_yaml`` and
read back.
"""

from __future__ import annotations

import re
import types
import typing

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from rmdsl.errors import RmdslError
from rmdsl.runs.algorithms import ALGORITHMS
from rmdsl.runs.config import (
    BASELINES_DDPG_KEYS,
    KEYS,
    METHOD_KEYS,
    RULES,
    TrainConfig,
    coerce,
    make_config,
    parse_set,
)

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
            samples = {"device": ["cpu", "cuda", "cuda:1", "auto", "mps", "gpu", "gpu:1"], "env_id": ["rmdsl/PointMass1D-v0", "Ant-v5"]}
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


def refusals(c: TrainConfig) -> list[str]:
    """What the rules *between* keys say of ``c``, a config whose every value met its own rule: parts of messages.

    The rules as the README and the keys' comments state them, written out
    again here so that a rule that stops refusing (or starts refusing more)
    fails the test.
    """
    algo = ALGORITHMS[c.algo]
    defaults = TrainConfig().to_dict()
    baselines = any(getattr(c, k) not in (None, 0.0) for k in BASELINES_DDPG_KEYS)
    rules = [
        (c.method == "hrm" and not algo.hrm_option, "HRM's option policies are learned with"),
        (c.normalize_obs and c.method != "hrm" and not algo.off_policy, "normalize_obs applies to the off-policy learners"),
        (c.crm_batch == "fixed" and (c.method == "hrm" or not algo.off_policy), "crm_batch=fixed applies to"),
        (baselines and c.algo != "ddpg", "only to --algo ddpg"),
        (c.method != "crm" and any(getattr(c, k) != defaults[k] for k in METHOD_KEYS["crm_"]), "to --method crm, not"),
        (c.method != "hrm" and any(getattr(c, k) != defaults[k] for k in METHOD_KEYS["hrm_"]), "to --method hrm, not"),
        (c.shaping_potential == "geometry" and not c.shaping, "shaping_potential geometry needs shaping on"),
        (c.shaping_potential == "geometry" and (c.method == "hrm" or (c.method == "crm" and c.algo == "ppo")),
         "geometry shaping applies to"),
        (c.algo == "ppo" and c.n_steps < 2, "n_steps must be at least 2 for ppo"),
        (c.algo == "ppo" and c.batch_size is not None and c.batch_size < 2, "batch_size must be at least 2 for ppo"),
        (c.algo == "crossq" and c.batch_size == 1, "batch_size must be at least 2 for crossq"),
        (c.backend != "sbx" and c.device.startswith("gpu"), "names a JAX device"),
    ]
    # The learners that read each learner-specific key, as README's settings table lists them.
    readers = {"tau": "sac td3 ddpg tqc", "action_noise": "td3 ddpg", "n_steps": "ppo", "n_epochs": "ppo",
               "ent_coef": "ppo", "exploration_fraction": "dqn", "target_update_interval": "dqn",
               **dict.fromkeys(("buffer_size", "learning_starts", "train_freq", "gradient_steps"),
                               "sac td3 ddpg dqn tqc crossq")}
    rules += [(c.algo not in who.split() and getattr(c, k) != defaults[k], f"{k} is read by")
              for k, who in readers.items()]
    rules.append((c.param_noise_interval != defaults["param_noise_interval"] and not c.param_noise,
                  "param_noise_interval applies with param_noise > 0"))
    seeds = c.init_from_skills is not None
    rules += [
        (seeds and not c.init_from_skills.strip(), "init_from_skills names no skill run"),
        (seeds and (c.method != "crm" or c.algo not in ("sac", "td3", "ddpg", "tqc") or c.backend != "sb3"
                    or baselines or c.normalize_obs), "init_from_skills seeds method crm with"),
        (not seeds and any(getattr(c, k) != defaults[k] for k in ("init_episodes", "init_bc_steps", "init_critic_steps",
                                                                     "init_bc_keep_steps")),
         "only with init_from_skills"),
    ]
    if c.backend == "sbx":
        rules += [
            (c.method == "hrm", "backend sbx runs crm and cross"),
            (not algo.sbx, "(use backend sb3)"),
            (baselines, "DDPG as baselines ran it is torch-only"),
            (c.normalize_obs, "normalize_obs: the observation normaliser lives in torch networks"),
            (c.device.startswith("cuda") or c.device == "mps", "is a torch device"),
        ]
    return [why for broken, why in rules if broken]


#: The keys the rules between keys read first; drawn often, so that the rules meet.
PIVOTS = ("method", "algo", "backend", "device", "normalize_obs", "crm_batch", "shaping", "shaping_potential",
          "n_steps", "batch_size")


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_a_whole_config_is_accepted_unless_a_rule_between_keys_refuses_it_and_survives_its_yaml(data):
    others = [k for k in KEYS if k != "task" and k not in PIVOTS]
    keys = [k for k in PIVOTS if data.draw(st.booleans(), label=f"with {k}")]
    keys += data.draw(st.lists(st.sampled_from(others), max_size=4, unique=True))
    settings_ = {"task": "t.rm"}
    for key in keys:
        settings_[key] = data.draw(valid_values(key), label=key)
    coerced = {k: coerce(k, v) for k, v in settings_.items()}
    if coerced.get("algo") is None:  # make_config's derivation
        coerced["algo"] = "ddpg" if coerced.get("method") == "hrm" else "sac"
    expected = refusals(TrainConfig(**coerced))
    if expected:
        with pytest.raises(RmdslError) as refused:
            make_config(settings_)
        assert any(part in str(refused.value) for part in expected), (str(refused.value), expected)
        return
    config = make_config(settings_)
    assert {k: getattr(config, k) for k in coerced} == coerced
    again = make_config(yaml.safe_load(config.to_yaml()))
    assert again.to_dict() == config.to_dict()


def test_the_rules_between_keys_accept_and_refuse_known_configs():
    accepted = [{}, {"method": "hrm"}, {"algo": "ppo", "method": "cross"}, {"backend": "sbx", "device": "gpu"},
                {"shaping": True, "shaping_potential": "geometry"}, {"algo": "ddpg", "param_noise": 0.2},
                {"init_from_skills": "skills", "algo": "td3", "init_critic_steps": 100}]
    for extra in accepted:
        assert refusals(make_config({"task": "t.rm", **extra})) == [], extra
    refused = {
        "HRM's option policies": {"method": "hrm", "algo": "ppo"},
        "to --method hrm, not crm": {"hrm_r_max": 5.0},
        "names a JAX device": {"device": "gpu"},
        "shaping_potential geometry needs shaping on": {"shaping_potential": "geometry"},
        "is a torch device": {"backend": "sbx", "device": "cuda"},
        "init_from_skills seeds method crm with": {"init_from_skills": "skills", "algo": "crossq"},
        "init_episodes applies only with init_from_skills": {"init_episodes": 3},
    }
    for part, extra in refused.items():
        with pytest.raises(RmdslError, match=re.escape(part)):
            make_config({"task": "t.rm", **extra})
