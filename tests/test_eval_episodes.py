"""Evaluation episodes are independent: every learner is told where an episode starts.

HRM keeps an evaluation-time option between ``predict`` calls; without
``episode_start`` an episode that begins in the machine state the previous
one ended in would run the previous episode's option.
"""

from __future__ import annotations

import numpy as np
import torch as th
from stable_baselines3.common.monitor import Monitor

import rmdsl
from rmdsl.envs.factory import make_env
from rmdsl.runs.config import make_config
from rmdsl.learners.methods import HRM_METHOD
from rmdsl.learners.training import evaluate
from tests.conftest import TASKS

th.set_num_threads(1)
# Point-mass ant task 3: two options leave the initial state (0 -> 1, 0 -> 2).
TASK_ID = "rmdsl/Point2D-Task3-v0"


class _Spy:
    """A model that records the ``episode_start`` flags ``evaluate`` passes."""

    def __init__(self, model) -> None:
        self.model = model
        self.starts: list[bool] = []

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        self.starts.append(None if episode_start is None else bool(np.asarray(episode_start).item()))
        return self.model.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)


def _hrm():
    cfg = make_config(
        {"task": TASK_ID, "method": "hrm", "algo": "ddpg", "net_arch": [16, 16], "learning_starts": 10,
         "buffer_size": 1000, "batch_size": 16, "hrm_controller_batch_size": 8, "seed": 1}
    )
    task = rmdsl.load_task(TASKS / "ant/task3.rm")
    env = Monitor(make_env(TASK_ID, max_episode_steps=15))
    return HRM_METHOD.from_config(cfg, task, env, batch_size=16), env


def test_evaluate_marks_exactly_the_first_step_of_each_episode():
    model, env = _hrm()
    spy = _Spy(model)
    evaluate(spy, env, episodes=3, seed=0)
    assert len(spy.starts) == 3 * 15  # 15-step episodes, never finished by an untrained model
    assert spy.starts == ([True] + [False] * 14) * 3


def test_hrm_episodes_do_not_inherit_the_previous_option():
    model, env = _hrm()
    assert [o for o in model.options if o[0] == 0] == [(0, 1), (0, 2)]
    obs, _ = make_env(TASK_ID, max_episode_steps=15).reset(seed=7)
    greedy = model.controller.act(obs, 0, explore=False)
    fresh = evaluate(model, env, episodes=1, seed=7)
    # As if the previous episode ended in state 0 running the other option.
    model._eval_option, model._eval_state = 1 - greedy, 0
    after_stale = evaluate(model, env, episodes=1, seed=7)
    assert after_stale == fresh
    # Two episodes in one evaluation equal two fresh one-episode evaluations.
    both = evaluate(model, env, episodes=2, seed=7)
    second = evaluate(model, env, episodes=1, seed=8)
    assert both["mean_return"] == np.mean([fresh["mean_return"], second["mean_return"]])
    assert both["min_return"] == min(fresh["min_return"], second["min_return"])


def test_sb3_models_accept_the_episode_start_flags():
    from stable_baselines3 import SAC

    env = Monitor(make_env("rmdsl/Point1D-Task1-v0", max_episode_steps=5))
    model = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, seed=0)
    spy = _Spy(model)
    stats = evaluate(spy, env, episodes=2, seed=0)
    assert spy.starts == [True, False, False, False, False] * 2 and np.isfinite(stats["mean_return"])
