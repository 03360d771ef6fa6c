"""The registry of algorithms against the libraries themselves: every fact it states is read off the classes.

The registry (:mod:`rmdsl.runs.algorithms`) is the one table config
validation, the factory, SBX and HRM read; these tests check each of its
facts from the definition (the class hierarchy, constructor signatures, and
what SB3 accepts when a model is built), so a fact that goes stale fails here.
"""

from __future__ import annotations

import inspect
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.td3.policies import TD3Policy

from rmdsl.runs.algorithms import ACTIVATIONS, ALGORITHMS, import_path, listing, names
from rmdsl.runs.config import KEYS, make_config

SPACES = {
    "box": gym.spaces.Box(-1.0, 1.0, (2,), np.float32),
    "discrete": gym.spaces.Discrete(3),
}


class _Env(gym.Env):
    """A never-stepped env with the given action space (SB3 checks spaces when a model is built)."""

    def __init__(self, action_space):
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.action_space = action_space

    def reset(self, *, seed=None, options=None):
        return np.zeros(3, np.float32), {}

    def step(self, action):
        return np.zeros(3, np.float32), 0.0, False, False, {}


def _parameters(cls) -> dict[str, inspect.Parameter]:
    return dict(inspect.signature(cls.__init__).parameters)


@pytest.mark.parametrize("name", list(ALGORITHMS))
def test_the_facts_of_each_algorithm_are_its_classes(name):
    algorithm = ALGORITHMS[name]
    cls = algorithm.learner_class("sb3")
    assert cls.__name__.lower() == name
    assert algorithm.off_policy == issubclass(cls, OffPolicyAlgorithm)
    params = _parameters(cls)
    tau = params.get("tau")
    # Soft updates: a tau below 1 by default (DQN's tau=1 is a hard copy; CrossQ has no target networks).
    assert algorithm.soft_updates == (tau is not None and tau.default < 1.0)
    # Gaussian action noise is the exploration of the deterministic (TD3-style) policies.
    assert algorithm.action_noise == issubclass(cls.policy_aliases["MlpPolicy"], TD3Policy)
    for key in algorithm.own_settings:
        assert key in KEYS and key in params, key
    # HRM's option learners: off-policy with target networks, soft-updated or (DQN) copied every
    # target_update_interval steps; CrossQ has none.
    assert algorithm.hrm_option == (
        algorithm.off_policy and (algorithm.soft_updates or "target_update_interval" in params)
    )


@pytest.mark.parametrize("name", list(ALGORITHMS))
@pytest.mark.parametrize("space", list(SPACES))
def test_action_spaces_are_the_ones_sb3_accepts(name, space):
    cls = ALGORITHMS[name].learner_class("sb3")
    small = {"buffer_size": 10} if ALGORITHMS[name].off_policy else {"n_steps": 8, "batch_size": 8}
    env = _Env(SPACES[space])
    if space in ALGORITHMS[name].action_spaces:
        cls("MlpPolicy", env, policy_kwargs={"net_arch": [4]}, device="cpu", **small)
    else:
        with pytest.raises(AssertionError, match="action space"):
            cls("MlpPolicy", env, policy_kwargs={"net_arch": [4]}, device="cpu", **small)


def test_ppo_default_batch_is_sb3s():
    ppo = ALGORITHMS["ppo"]
    assert ppo.default_batch == _parameters(ppo.learner_class("sb3"))["batch_size"].default == 64
    assert {a.default_batch for a in ALGORITHMS.values() if a.name != "ppo"} == {100}  # the study's


def test_sbx_classes_are_sbxs_off_policy_learners():
    pytest.importorskip("sbx")  # the jax extra
    offered = [a for a in ALGORITHMS.values() if a.sbx]
    assert [a.name for a in offered] == ["sac", "td3", "ddpg", "tqc", "crossq"]
    for algorithm in offered:
        cls = algorithm.learner_class("sbx")
        assert cls.__module__.startswith("sbx.") and cls.__name__.lower() == algorithm.name
        assert issubclass(cls, OffPolicyAlgorithm)
    with pytest.raises(ValueError, match="backend sbx has no ppo"):
        ALGORITHMS["ppo"].learner_class("sbx")


def test_activations_name_the_same_function_in_both_backends():
    import torch as th

    for activation in ACTIVATIONS.values():
        module = activation.function("sb3")
        assert issubclass(module, th.nn.Module) and module.__name__.lower() == activation.name
    pytest.importorskip("flax")
    x = np.linspace(-2.0, 2.0, 9, dtype=np.float32)
    for activation in ACTIVATIONS.values():
        expected = activation.function("sb3")()(th.from_numpy(x)).numpy()
        assert np.allclose(np.asarray(activation.function("sbx")(x)), expected, atol=1e-6)


def test_config_validation_reads_the_registry():
    assert names(hrm_option=True) == ("sac", "td3", "ddpg", "dqn", "tqc")
    assert listing(hrm_option=True) == "ddpg, sac, td3, tqc (Box actions); dqn (Discrete actions)"
    for name, algorithm in ALGORITHMS.items():
        method = "crm"
        if algorithm.sbx:
            assert make_config({"task": "t.rm", "algo": name, "backend": "sbx"}).backend == "sbx"
        if algorithm.hrm_option:
            assert make_config({"task": "t.rm", "algo": name, "method": "hrm"}).method == "hrm"
        assert make_config({"task": "t.rm", "algo": name, "method": method}).algo == name


def test_import_path_names_an_object():
    assert import_path("stable_baselines3:SAC").__name__ == "SAC"


def test_the_registry_imports_no_learning_library():
    code = (
        "import sys, rmdsl.runs.algorithms\n"
        "heavy = {'torch', 'stable_baselines3', 'sb3_contrib', 'jax', 'sbx', 'flax', 'gymnasium'} & set(sys.modules)\n"
        "assert not heavy, heavy\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
