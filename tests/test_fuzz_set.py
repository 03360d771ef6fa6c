"""Property test of ``--set`` values and config layers: a clear error or a valid config, never a crash.

Random keys (valid ones, near misses, junk) and random values (YAML scalars of
every kind, huge and non-finite numbers, lists, nesting, unparseable text) go
through the config resolution that ``rmc train`` uses; a few go through
``rmc train --set ...`` itself, stopped right after the run is built (nothing
trains). Each example must end in a :class:`TrainConfig` whose every value
follows its rule, or in an :class:`RmdslError` (exit 2), within a few seconds.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from rmdsl.cli import main
from rmdsl.errors import RmdslError
from rmdsl.runs.config import KEYS, REMOVED_KEYS, RULES, TrainConfig, coerce, make_config, parse_set

FUZZ = settings(max_examples=300, deadline=10_000, suppress_health_check=[HealthCheck.too_slow])

keys = st.one_of(
    st.sampled_from(KEYS),
    st.sampled_from(sorted(REMOVED_KEYS)),
    st.sampled_from(KEYS).map(lambda k: k[:-1]),  # near misses: "did you mean"
    st.text(min_size=1, max_size=12).filter(lambda k: "=" not in k),
)

numbers = st.one_of(
    st.integers(min_value=-(10**20), max_value=10**20),
    st.integers(min_value=-3, max_value=3),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(["1e309", "-1e309", ".nan", ".inf", "-.inf", "nan", "3e6", "2.5", "1e-400", "0x1F", "1_000", "1:30"]),
    st.integers(min_value=400, max_value=5000).map(lambda n: "1" + "0" * n),
).map(str)

scalars = st.one_of(
    numbers,
    st.sampled_from(["true", "false", "yes", "no", "null", "~", "", "''", '""', "cpu", "cuda", "cuda:0", "gpu9", "relu", "sac", "crm"]),
    st.text(max_size=20),
)

values = st.one_of(
    scalars,
    st.lists(numbers, max_size=5).map(lambda xs: "[" + ", ".join(xs) + "]"),
    st.integers(min_value=1, max_value=3000).map(lambda n: "[" * n),  # unbalanced / deep nesting
    st.sampled_from(["[[64]]", "{a: 1}", "[1, [2]]", "!!python/object:os.system ls", "&a [*a]", "- 1", "a: b: c"]),
)


def _follows_its_rules(cfg: TrainConfig) -> None:
    for key in KEYS:
        value = getattr(cfg, key)
        assert coerce(key, value) == value  # idempotent: already in range and of its type
        rule = RULES[key]
        if value is None:
            continue
        if rule.kind == "int":
            assert type(value) is int
        elif rule.kind == "float":
            assert type(value) is float and math.isfinite(value)
        elif rule.kind == "bool":
            assert type(value) is bool


@FUZZ
@given(st.lists(st.tuples(keys, values), min_size=1, max_size=4))
def test_set_values_resolve_or_fail_clearly(pairs):
    items = [f"{k}={v}" for k, v in pairs]
    try:
        cfg = make_config({"task": "t.rm"}, parse_set(items))
    except RmdslError as exc:
        assert str(exc)  # a message, never empty
        return
    _follows_its_rules(cfg)


python_values = st.recursive(
    st.one_of(
        st.none(),
        st.booleans(),
        st.integers(min_value=-(10**30), max_value=10**30),
        st.floats(allow_nan=True, allow_infinity=True),
        st.text(max_size=10),
    ),
    lambda children: st.lists(children, max_size=3),
    max_leaves=6,
)


@FUZZ
@given(st.dictionaries(st.one_of(st.sampled_from(KEYS), st.sampled_from(sorted(REMOVED_KEYS))), python_values, max_size=5))
def test_yaml_layers_resolve_or_fail_clearly(layer):
    # What yaml.safe_load hands over from a config file (or a run directory's config.yaml).
    try:
        cfg = make_config({"task": "t.rm"}, layer)
    except RmdslError as exc:
        assert str(exc)
        return
    _follows_its_rules(cfg)


@pytest.fixture(scope="module")
def stop_after_build():
    """``rmc train`` builds the run (task, env, model: every build-time check), then stops."""
    import importlib

    train_module = importlib.import_module("rmdsl.learners.training")

    real = train_module.build

    class Built(BaseException):  # not an Exception: rmc's internal-error handler must not catch it
        pass

    def build(config, **kwargs):
        setup = real(config, **kwargs)
        setup.env.close()
        raise Built

    mp = pytest.MonkeyPatch()
    mp.setattr(train_module, "build", build)
    yield Built
    mp.undo()


# Keys whose valid values keep building a model cheap (no huge buffers or networks). Not
# ``backend``: sbx builds a JAX model (importing JAX and compiling take 10-25 s on a loaded
# machine, past the deadline); its values are fuzzed through the config resolution above,
# and sbx runs are built in tests/test_sbx_backend.py.
CHEAP = [k for k in KEYS if k not in ("task", "env_id", "net_arch", "buffer_size", "batch_size", "n_steps", "torch_threads", "hrm_controller_net_arch", "hrm_controller_buffer_size", "backend")]


def _valid_value(key: str):
    """Text of a value inside ``key``'s rule (so that some examples build a run)."""
    rule = RULES[key]
    if rule.choices is not None:
        return st.sampled_from(rule.choices).map(str)
    if rule.kind == "bool":
        return st.sampled_from(["true", "false"])
    if rule.kind == "int":
        lo = int(rule.low) if rule.low is not None else -5
        return st.integers(min_value=lo, max_value=lo + 20).map(str)
    if rule.kind == "float":
        lo = rule.low if rule.low is not None else -5.0
        hi = rule.high if rule.high is not None else lo + 10.0
        return st.floats(min_value=lo, max_value=hi, exclude_min=rule.low_open).map(repr)
    return st.just("null")


def _pair(key: str):
    return st.tuples(st.just(key), st.one_of(_valid_value(key), values))


@settings(max_examples=30, deadline=10_000, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(pairs=st.lists(st.sampled_from(CHEAP).flatmap(_pair), min_size=1, max_size=3))
@example(pairs=[("seed", "7"), ("gamma", "0.5")])  # valid: builds
@example(pairs=[("algo", "td3"), ("action_noise", "0")])
@example(pairs=[("algo", "ppo"), ("method", "cross"), ("n_epochs", "1")])
@example(pairs=[("method", "hrm"), ("learning_rate", "nan")])
def test_rmc_train_set_exits_0_or_2(pairs, stop_after_build, tmp_path_factory, capsys):
    out = tmp_path_factory.mktemp("run") / "run"
    argv = ["train", "rmdsl/Point1D-Task1-v0", "--out", str(out), "--no-progress", "--set", "net_arch=[8]", "--set", "buffer_size=1000"]
    for k, v in pairs:
        argv += ["--set", f"{k}={v}"]
    try:
        code = main(argv)
    except stop_after_build:
        code = 0  # valid: the run was built and would train
    err = capsys.readouterr().err
    assert code in (0, 2), err
    assert "internal error" not in err and "Traceback" not in err
