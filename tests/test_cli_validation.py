"""Every command-line and config value is checked at the boundary: exit 2 with the valid range, never exit 3.

The bad-input corpus for values: ``CLI_CASES`` (flags and ``--set``) and the
config files in ``tests/bad_inputs/configs/`` (``CONFIG_CASES``), each run
through ``rmc`` and asserted to exit 2 with the expected message fragment.
The envs part covers what only shows at run time: start distributions outside
an environment's bounds, division in predicates, non-finite and non-integer
actions.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from rmdsl.cli import main
from rmdsl.errors import RmdslError
from rmdsl.runs.config import KEYS, MAX_STEPS, REMOVED_KEYS, RULES, TrainConfig, coerce, load_yaml, make_config, parse_set
from tests.conftest import ROOT, TASKS

CONFIGS = ROOT / "tests" / "bad_inputs" / "configs"
POINT = "rmdsl/Point1D-Task1-v0"
TASK = str(TASKS / "ant" / "task3.rm")

# config file -> fragment of the message (every file must exit 2 through `rmc train --config`)
CONFIG_CASES = {
    "bad_device.yaml": "device must be cpu or auto, cuda, cuda:N or mps (torch, backend sb3), gpu or gpu:N (JAX, backend sbx), got 'gpu9'",
    "binary.yaml": "not a UTF-8 text file",
    "deep_nesting.yaml": "nested too deeply",
    "env_id_number.yaml": "bad value for env_id: 5",
    "fractional_layer.yaml": "net_arch[0] must be an integer in [1, 65536], got 1.7",
    "fractional_steps.yaml": "total_steps must be an integer in [1, 1e12], got 1234.5",
    "huge_integer.yaml": "not valid YAML",
    "huge_time_limit.yaml": "max_episode_steps must be an integer in [1, 1e9] or null",
    "infinite_gamma.yaml": "gamma must be a finite number in (0, 1]",
    "invalid_yaml.yaml": "not valid YAML",
    "n_envs.yaml": "n_envs is not a setting any more",
    "nan_learning_rate.yaml": "learning_rate must be a finite number in (0, 1], got nan",
    "negative_learning_starts.yaml": "learning_starts must be an integer in [0, 1e12] or null, got -1",
    "negative_noise.yaml": "action_noise must be a finite number >= 0",
    "negative_seed.yaml": "seed must be an integer in [0, 2147483647], got -1",
    "net_arch_as_text.yaml": "bad value for net_arch: '[64, 64]'",
    "not_a_mapping.yaml": "must be a mapping",
    "null_gamma.yaml": "gamma cannot be null",
    "numeric_key.yaml": "config keys are names",
    "shaping_as_number.yaml": "bad value for shaping: 1 (expected true or false)",
    "unknown_key.yaml": "did you mean 'batch_size'",
    "zero_exploration_fraction.yaml": "exploration_fraction must be a finite number in (0, 1]",
    "zero_rs_sign.yaml": "rs_sign must be one of -1, 1",
    "zero_time_limit.yaml": "max_episode_steps must be an integer in [1, 1e9] or null",
}

_400_DIGITS = "1" + "0" * 400

# argv after `rmc` -> fragment of the message. "{tmp}" is a fresh folder, "{file}" an existing file.
CLI_CASES = [
    # rmc train: flags and --set values
    (["train", POINT, "--seed", "-1"], "--seed must be an integer in [0, 2147483647], got '-1'"),
    (["train", POINT, "--seed", "1.5"], "--seed must be an integer"),
    (["train", POINT, "--seed", "ten"], "bad value for --seed: 'ten'"),
    (["train", POINT, "--steps", "2.5"], "never rounded"),
    (["train", POINT, "--steps", "0"], "--steps must be an integer in [1, 1e12]"),
    (["train", POINT, "--steps", "1e400"], "--steps must be an integer in [1, 1e12]"),
    (["train", POINT, "--steps", _400_DIGITS], "--steps must be an integer in [1, 1e12]"),
    (["train", POINT, "--set", "learning_rate=nan"], "learning_rate must be a finite number in (0, 1]"),
    (["train", POINT, "--set", "learning_rate=.inf"], "learning_rate must be a finite number in (0, 1]"),
    (["train", POINT, "--set", "learning_rate=1e300"], "learning_rate must be a finite number in (0, 1]"),
    (["train", POINT, "--set", "device=gpu9"], "device must be cpu or auto, cuda, cuda:N or mps (torch, backend sb3), gpu or gpu:N (JAX, backend sbx)"),
    (["train", POINT, "--set", "seed=-1"], "seed must be an integer in [0, 2147483647]"),
    (["train", POINT, "--set", "max_episode_steps=0"], "max_episode_steps must be an integer in [1, 1e9] or null"),
    (["train", POINT, "--set", f"max_episode_steps={_400_DIGITS}"], "(401 characters)"),
    (["train", POINT, "--set", "learning_starts=-1"], "learning_starts must be an integer in [0, 1e12]"),
    (["train", POINT, "--set", "action_noise=-0.1"], "action_noise must be a finite number >= 0"),
    (["train", POINT, "--set", "net_arch=[1.7]"], "net_arch[0] must be an integer in [1, 65536], got 1.7"),
    (["train", POINT, "--set", "net_arch=[]"], "net_arch must be a non-empty list"),
    (["train", POINT, "--set", "net_arch=[[64]]"], "bad value for net_arch[0]"),
    (["train", POINT, "--set", "n_envs=4"], "n_envs is not a setting any more"),
    (["train", POINT, "--set", "gamma=0"], "gamma must be a finite number in (0, 1]"),
    (["train", POINT, "--set", "tau=2"], "tau must be a finite number in (0, 1]"),
    (["train", POINT, "--set", "exploration_fraction=0"], "exploration_fraction must be a finite number in (0, 1]"),
    (["train", POINT, "--set", "shaping=1"], "bad value for shaping: 1 (expected true or false)"),
    (["train", POINT, "--set", "rs_sign=0"], "rs_sign must be one of -1, 1"),
    (["train", POINT, "--set", "eval_episodes=0"], "eval_episodes must be an integer in [1, 1e6]"),
    (["train", POINT, "--set", "env_id=''"], "env_id must be a Gymnasium id"),
    (["train", POINT, "--set", "seed=[1"], "cannot parse value '[1'"),
    (["train", POINT, "--set", "seed=" + "[" * 3000], "nested too deeply"),
    (["train", POINT, "--set", "seed=1" + "0" * 5000], "cannot parse value"),
    (["train", POINT, "--set", "n_steps=1", "--algo", "ppo"], "n_steps must be at least 2 for ppo"),
    # checked when the run is built (they need the task or the environment)
    (["train", POINT, "--set", "batch_size=1e9"], "batch_size must be at most buffer_size (1000000) × 2 machine states"),
    (["train", POINT, "--algo", "ppo", "--set", "n_steps=64", "--set", "batch_size=5000"], "batch_size must be at most n_steps (64)"),
    (["train", POINT, "--set", "buffer_size=1e11"], "GiB of memory"),
    (["train", POINT, "--set", "net_arch=[65536, 65536, 65536]"], "GiB of memory"),
    (["train", POINT, "--set", "device=cuda:99"], "device 'cuda:99'"),
    (["train", POINT, "--algo", "dqn"], "dqn needs a discrete action space"),
    (["train", TASK, "--env-id", "rmdsl/PointMass2DDiscrete-v0", "--algo", "sac"], "sac needs a continuous (Box) action space"),
    (["train", POINT, "--out", "{file}"], "is a file, not a run directory"),
    (["train", POINT, "--out", "{file}/run"], "is a file, so no directory can be made below it"),
    # rmc env / eval
    (["env", POINT, "--seed", "-1"], "--seed must be an integer in [0, 2147483647]"),
    (["env", POINT, "--steps", "2.5"], "--steps must be an integer in [0, 1e12]"),
    (["env", POINT, "--steps", _400_DIGITS], "--steps must be an integer in [0, 1e12]"),
    (["env", POINT, "--env-id", ""], "--env-id must name an environment"),
    (["env", TASK, "--env-id", POINT], "already runs a reward machine (a task id?)"),
    (["train", TASK, "--env-id", POINT], "already runs a reward machine (a task id?)"),
    (["train", POINT, "--env-id", ""], "env_id must be a Gymnasium id"),
    (["eval", "{tmp}/nowhere", "--episodes", "0"], "--episodes must be an integer in [1, 1e6]"),
    (["eval", "{tmp}/nowhere", "--seed", "-3"], "--seed must be an integer in [0, 2147483647]"),
    (["eval", "{tmp}/nowhere", "--video", "{tmp}/x.gif"], "--video must name an .mp4 file"),
    (["eval", "{tmp}/nowhere", "--video", "{tmp}/x"], "(no suffix)"),
    (["eval", "{tmp}/nowhere", "--video", "{tmp}/no/such/x.mp4"], "no folder"),
    (["eval", "{tmp}/nowhere", "--video", "{fifo}"], "is not a regular file (a FIFO or device)"),
    # rmc render / compile / check
    (["render", TASK, "-o", "{tmp}/x.jpg"], "cannot tell the diagram format (suffix '.jpg')"),
    (["render", TASK, "-o", "{tmp}/x"], "cannot tell the diagram format (no suffix)"),
    (["compile", TASK, "-o", "{tmp}/x.svg"], "draw diagrams with rmc render"),
    (["compile", TASK, "-o", "{tmp}/x.yaml"], "cannot tell the export format from suffix '.yaml'"),
    (["compile", TASK, "--format", "dot"], "--format applies to -o/--output"),
    (["compile", TASK, "--json", "--summary"], "give one of them"),
    (["check", TASK, "--rename", "a=b"], "--rename renames the propositions of --equiv's second machine"),
]


def _argv(argv, tmp_path):
    file = tmp_path / "a_file"
    file.write_text("x")
    fifo = tmp_path / "pipe.mp4"
    if any("{fifo}" in a for a in argv):
        os.mkfifo(fifo)
    subst = {"{tmp}": str(tmp_path), "{file}": str(file), "{fifo}": str(fifo)}
    out = []
    for a in argv:
        for k, v in subst.items():
            a = a.replace(k, v)
        out.append(a)
    if out[0] == "train" and "--out" not in out:
        out += ["--out", str(tmp_path / "run")]
    if out[0] == "train":
        out += ["--no-progress"]
    return out


def _run(argv, capsys) -> tuple[int, str]:
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.err


@pytest.fixture
def never_train(monkeypatch):
    """Makes a case that validation wrongly accepts fail at once instead of training for hours."""
    import importlib

    train_module = importlib.import_module("rmdsl.learners.training")

    real = train_module.build

    def build(config, **kwargs):
        setup = real(config, **kwargs)
        setup.env.close()
        raise AssertionError(f"accepted: {config}")

    monkeypatch.setattr(train_module, "build", build)


@pytest.mark.parametrize("argv,fragment", CLI_CASES, ids=lambda x: " ".join(x)[:60] if isinstance(x, list) else None)
def test_cli_value_is_a_clear_error(argv, fragment, tmp_path, capsys, never_train):
    code, err = _run(_argv(argv, tmp_path), capsys)
    assert code == 2, err
    assert fragment in err
    assert "internal error" not in err and "Traceback" not in err
    assert not (tmp_path / "run" / "config.yaml").exists()  # refused before the run directory is made


def test_config_corpus_is_complete():
    assert {p.name for p in CONFIGS.glob("*.yaml")} == set(CONFIG_CASES)


@pytest.mark.parametrize("name", sorted(CONFIG_CASES))
def test_config_file_is_a_clear_error(name, tmp_path, capsys, never_train):
    # --steps overrides total_steps: a broken value in the file is reported all the same.
    argv = ["train", POINT, "--config", str(CONFIGS / name), "--steps", "5", "--out", str(tmp_path / "run"), "--no-progress"]
    code, err = _run(argv, capsys)
    assert code == 2, err
    assert CONFIG_CASES[name] in err
    assert "internal error" not in err and "Traceback" not in err


# -- the rule table ------------------------------------------------------------------------


def test_every_key_has_a_rule_and_the_defaults_follow_it():
    assert set(RULES) == set(KEYS)
    assert not set(REMOVED_KEYS) & set(KEYS)
    defaults = TrainConfig(task="t.rm")
    for key in KEYS:
        assert coerce(key, getattr(defaults, key)) == getattr(defaults, key)


def _out_of_range(rule):
    """Values just outside a rule (for integer and real keys)."""
    if rule.choices is not None:
        return [max(rule.choices) + 1]
    out = []
    if rule.low is not None:
        out.append(rule.low if rule.low_open else (rule.low - 1 if rule.kind != "float" else rule.low - 1e-9))
    if rule.high is not None:
        out.append(rule.high + 1 if rule.kind != "float" else rule.high * (1 + 1e-9))
    if rule.kind == "float":
        out += [math.nan, math.inf, -math.inf, "1e309"]
    return out


@pytest.mark.parametrize("key", [k for k in KEYS if RULES[k].kind in ("int", "float")])
def test_every_numeric_key_refuses_values_outside_its_range(key):
    rule = RULES[key]
    for value in _out_of_range(rule):
        with pytest.raises(RmdslError, match=rf"^{key} must be .*, got "):
            make_config({"task": "t.rm", key: value})
    if rule.kind == "int":
        with pytest.raises(RmdslError, match="never rounded"):
            make_config({"task": "t.rm", key: (rule.low if rule.low is not None else 0) + 0.5})
        with pytest.raises(RmdslError, match=f"bad value for {key}"):
            make_config({"task": "t.rm", key: True})


@pytest.mark.parametrize("key", [k for k in KEYS if RULES[k].kind == "bool"])
def test_boolean_keys_take_only_booleans(key):
    method = {"method": "hrm"} if key.startswith("hrm_") else {}  # HRM's keys belong to HRM runs
    assert getattr(make_config({"task": "t.rm", key: True, **method}), key) is True
    for value in (1, 0, "yes", "true", None):
        with pytest.raises(RmdslError):
            make_config({"task": "t.rm", key: value})


def test_integral_reals_are_integers_in_every_layer(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("task: t.rm\ntotal_steps: 3e6\nbatch_size: 256.0\nnet_arch: [64.0, 1e2]\nseed: '7'\n")
    from_file = make_config(load_yaml(cfg))
    from_set = make_config({"task": "t.rm"}, parse_set(["total_steps=3e6", "batch_size=256.0", "net_arch=[64.0, 1e2]", "seed=7"]))
    for c in (from_file, from_set):
        assert c.total_steps == 3_000_000 and type(c.total_steps) is int
        assert c.batch_size == 256 and type(c.batch_size) is int
        assert c.net_arch == [64, 100] and all(type(w) is int for w in c.net_arch)
        assert c.seed == 7
    # And --steps takes the same forms.
    from rmdsl.cli.train_cmd import _parse_steps

    assert _parse_steps("3e6") == 3_000_000 and _parse_steps("3000000.0") == 3_000_000


def test_text_keys_keep_the_text_as_typed():
    values = parse_set(["env_id=123", "device=cpu", "task=1e3", "algo=null"])
    assert values == {"env_id": "123", "device": "cpu", "task": "1e3", "algo": None}


def test_old_run_directories_with_n_envs_1_still_load():
    cfg = make_config({"task": "t.rm", "n_envs": 1})
    assert not hasattr(cfg, "n_envs")
    assert make_config({"task": "t.rm"}, parse_set(["n_envs=1"])).task == "t.rm"


def test_limits_are_generous():
    # The bounds exist to stop absurd values, not real runs.
    cfg = make_config({"task": "t.rm", "total_steps": MAX_STEPS, "max_episode_steps": 10**9, "seed": 2**31 - 1, "net_arch": [4096] * 8})
    assert cfg.total_steps == MAX_STEPS


# -- run-time values in the env layer --------------------------------------------------------


def _task(tmp_path, body: str, env: str = "rmdsl/PointMass1D-v0"):
    path = tmp_path / "t.rm"
    path.write_text(f'task t\nenv "{env}"\n{body}\nreward complete 1\n')
    return path


def test_start_outside_the_point_mass_bounds_is_refused_when_made(tmp_path, capsys):
    from rmdsl.envs import make_env

    path = _task(tmp_path, "start x ~ uniform(-30, 0)\nprop p = x >= 3\nspec F p")
    with pytest.raises(RmdslError, match=r"start x ~ uniform\(-30, 0\) leaves rmdsl/PointMass1D-v0's arena: positions must lie in \[-12, 12\]"):
        make_env(path)
    assert main(["env", str(path), "--steps", "3"]) == 2
    assert "arena" in capsys.readouterr().err
    # At the walls exactly is fine.
    path = _task(tmp_path, "start x ~ uniform(-12, 12)\nprop p = x >= 3\nspec F p")
    env = make_env(path)
    for seed in range(5):
        _, info = env.reset(seed=seed)
        assert -12 <= info["x_position"] <= 12


def test_start_along_an_axis_the_env_lacks_is_refused(tmp_path):
    from rmdsl.envs import make_env

    path = _task(tmp_path, "start y ~ uniform(-1, 1)\nprop p = x >= 3\nspec F p", env="Ant-v5")
    with pytest.raises(RmdslError, match="PointMass1D-v0 does not provide quantity y; available: x, x_velocity"):
        make_env(path, env_id="rmdsl/PointMass1D-v0")
    with pytest.raises(RmdslError, match="HalfCheetah-v5 does not provide quantity y; available: x, x_velocity"):
        make_env(path, env_id="HalfCheetah-v5")  # qpos[1] is the cheetah's height, not y


def test_division_follows_ieee_on_scalar_and_batched_paths(tmp_path):
    from rmdsl.envs import make_env, make_vec_env

    path = _task(tmp_path, "prop p = 1 / x > 2\nprop q = x != 0 & 0 / x == 0\nprop r = x / x != x / x\nspec F p & F q & F r")
    env = make_env(path, apply_start=False)
    lab = env.labeller
    for x, expected in [(0.0, {"p", "r"}), (-0.0, {"r"}), (0.25, {"p", "q"}), (1.0, {"q"}), (-1.0, {"q"})]:
        scalar = set(lab.labels(lab.valuation_id({"x": x})))
        fast = set(lab.labels(lab.info_valuation({"x_position": x})))
        batch = set(lab.labels(int(lab.valuation_ids({"x": np.array([x, 5.0])})[0])))
        assert scalar == fast == batch == expected, x
    env.reset(seed=0)  # the point mass starts at x = 0: 1/0 = inf, no error
    env.step(np.zeros(1, dtype=np.float32))
    venv = make_vec_env(path, 2, seed=0, apply_start=False)
    venv.reset()
    venv.step(np.zeros((2, 1), dtype=np.float32))
    venv.close()


def test_constant_division_by_zero_names_the_proposition(tmp_path, capsys):
    from rmdsl.envs import make_env

    # A compile error at the constant now (it used to compile and fail only at reset, without a location).
    path = _task(tmp_path, "prop p = x > 1 / 0\nspec F p")
    with pytest.raises(RmdslError, match="this constant divides by zero"):
        make_env(path)
    assert main(["env", str(path), "--steps", "3"]) == 2
    assert f"{path}:3:14: error: this constant divides by zero" in capsys.readouterr().err


@pytest.mark.parametrize("env_id", ["rmdsl/Point1D-Task1-v0", "rmdsl/HalfCheetah-Task1-v0"])
def test_non_finite_actions_are_refused_alike(env_id):
    from rmdsl.envs import InvalidActionError, make_env

    env = make_env(env_id)
    env.reset(seed=0)
    dim = env.action_space.shape[0]
    state, obs = env.state, env.unwrapped._get_obs().copy()
    for bad in (np.full(dim, np.nan), np.full(dim, np.inf), [-math.inf] * dim):
        with pytest.raises(InvalidActionError, match="is not finite"):
            env.step(bad)
        with pytest.raises(ValueError):  # still a ValueError, as Gymnasium envs raise
            env.step(bad)
        assert env.state == state
        np.testing.assert_array_equal(env.unwrapped._get_obs(), obs)
    _, reward, _, _, _ = env.step(np.zeros(dim, dtype=np.float32))
    assert np.isfinite(reward)
    env.close()


def test_point_mass_refuses_a_nan_axis_before_moving_any():
    from rmdsl.envs.point_mass import PointMassEnv

    env = PointMassEnv(dim=2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([1.0, np.nan]))
    np.testing.assert_array_equal(env.position, [0.0, 0.0])


def test_discrete_actions_must_be_integers():
    from rmdsl.envs import InvalidActionError, make_env

    env = make_env(str(TASKS / "half_cheetah" / "task1.rm"), env_id="rmdsl/PointMass1DDiscrete-v0")
    env.reset(seed=0)
    for bad, match in [(2.7, "never rounded"), (np.float32(0.5), "never rounded"), (True, "Boolean"), ([1, 2], "one integer"), (3, "outside Discrete")]:
        with pytest.raises(InvalidActionError, match=match):
            env.step(bad)
    _, _, _, _, info = env.step(2.0)  # an integral real is that integer
    _, _, _, _, info2 = env.step(np.int64(2))
    assert info2["x_position"] - info["x_position"] == pytest.approx(0.25)
