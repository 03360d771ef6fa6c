"""Every registered id can be rebuilt by Gymnasium from its spec.

``check_env`` on ``gym.make(id)`` itself, ``env.spec.make()``, ``pickle`` of the
spec and ``to_json``/``from_json``, for every id rmdsl registers; and compiled
tasks pickle and compare by value (the spec of a wrapper built from a
:class:`Task` holds the task).
"""

from __future__ import annotations

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import EnvSpec
from gymnasium.utils.env_checker import check_env

import rmdsl
from rmdsl.compiler.shipped import SHIPPED_TASKS, load_shipped
from rmdsl.envs import make_env
from rmdsl.envs.registration import DISCRETE_POINT_MASS_IDS, POINT_MASS_IDS

ALL_IDS = sorted(SHIPPED_TASKS) + sorted(POINT_MASS_IDS) + sorted(DISCRETE_POINT_MASS_IDS)


def _rollout(env, seed: int, n: int = 5):
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [obs]
    for _ in range(n):
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        out += [obs, np.float64(reward)]
        if terminated or truncated:
            break
    return out


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # check_env's advice on unbounded Boxes etc.
        yield


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_check_env_on_gym_make(env_id):
    env = gym.make(env_id)
    try:
        check_env(env, skip_render_check=True)
    finally:
        env.close()


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_spec_rebuilds_the_same_environment(env_id):
    env = gym.make(env_id)
    spec = env.spec
    rebuilt = spec.make()
    assert rebuilt.spec == spec
    assert pickle.loads(pickle.dumps(spec)) == spec
    text = spec.to_json()
    from_json = EnvSpec.from_json(text)
    assert from_json == spec
    again = gym.make(from_json)
    for a, b in zip(_rollout(env, 3), _rollout(again, 3), strict=True):
        np.testing.assert_array_equal(a, b)
    for e in (env, rebuilt, again):
        e.close()


def test_task_kwargs_are_plain_data():
    for env_id in SHIPPED_TASKS:
        assert gym.spec(env_id).kwargs == {"task_id": env_id}
        assert isinstance(gym.spec(env_id).entry_point, str)


@pytest.mark.parametrize("env_id", sorted(SHIPPED_TASKS))
def test_compiled_tasks_pickle_and_compare_by_value(env_id):
    task = load_shipped(env_id)
    copy = pickle.loads(pickle.dumps(task))
    assert copy is not task and copy == task and hash(copy) == hash(task)
    np.testing.assert_array_equal(copy.machine.tables.next_state, task.machine.tables.next_state)
    assert copy.propositions == task.propositions
    # Compiled again from the same text: equal; from another text: not.
    assert rmdsl.parse_and_compile(task.source, "elsewhere.rm") == task
    assert rmdsl.parse_and_compile(task.source + "\n# a comment\n") != task


def test_wrapper_spec_of_a_task_object_pickles(tmp_path):
    task = load_shipped("rmdsl/Point1D-Task1-v0")
    env = make_env(task, env_id="rmdsl/PointMass1D-v0")
    spec = pickle.loads(pickle.dumps(env.spec))
    assert spec == env.spec
    rebuilt = spec.make()
    assert rebuilt.unwrapped.spec.id == "rmdsl/PointMass1D-v0"
    assert rebuilt.get_wrapper_attr("task") == task
