"""Building environments and models for a training configuration.

``method`` picks how the reward machine is exploited:

* ``cross``: the plain SB3 algorithm on the machine-augmented observation;
* ``crm``: counterfactual experiences (a :class:`CRMReplayBuffer` for the
  off-policy algorithms, :class:`CRMPPO` for PPO);
* ``hrm``: options per machine edge with a DQN controller (:class:`HRM`).

Every algorithm uses SB3's own policies with 2×256 ReLU networks by default.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import DDPG, DQN, PPO, SAC, TD3
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.noise import NormalActionNoise

from rmdsl.compiler.task import Task
from rmdsl.envs.factory import make_env, registered_env_override, resolve_task
from rmdsl.errors import RmdslError
from rmdsl.learners.config import OFF_POLICY, TrainConfig
from rmdsl.learners.crm_buffer import CounterfactualMachine, CRMReplayBuffer
from rmdsl.learners.shaping import ShapedRewardEnv, potentials

ALGO_CLASSES = {"sac": SAC, "td3": TD3, "ddpg": DDPG, "ppo": PPO, "dqn": DQN}
ACTIVATIONS = {"relu": th.nn.ReLU, "tanh": th.nn.Tanh}


@dataclass
class Setup:
    """What :func:`build` produced."""

    task: Task
    env: gym.Env
    model: object
    batch_size: int


def env_override(config: TrainConfig) -> str | None:
    """The environment the run uses instead of its task file's binding, if any."""
    return config.env_id or registered_env_override(config.task)


def build_env(config: TrainConfig, task: Task, shaped: bool) -> gym.Env:
    """The training (``shaped=True`` applies shaping) or evaluation environment."""
    env = make_env(task, env_id=env_override(config), max_episode_steps=config.max_episode_steps)
    if config.algo == "dqn" and not isinstance(env.action_space, gym.spaces.Discrete):
        raise RmdslError(f"dqn needs a discrete action space; {env.adapter.env_id} has {env.action_space}")
    env = Monitor(env)  # records the unshaped machine return
    if shaped and config.shaping and config.method != "crm":
        env = ShapedRewardEnv(env, potentials(task.machine.tables, config.rs_gamma, config.rs_sign), config.gamma)
    return env


def default_batch_size(config: TrainConfig, task: Task) -> int:
    """The study's batch sizes: 100·n for CRM and HRM, 100 otherwise (64 for PPO)."""
    if config.batch_size is not None:
        return config.batch_size
    n = task.machine.non_terminal_count
    if config.method == "crm":
        if config.algo == "ppo":
            # 64 per column of the augmented rollout (the real one plus one copy
            # per machine state), so minibatches divide it evenly.
            copies = n if config.crm_max_counterfactuals is None else min(n, config.crm_max_counterfactuals)
            return 64 * (1 + copies)
        return 100 * n
    if config.method == "hrm":
        from rmdsl.learners.hrm import option_edges

        return 100 * len(option_edges(task.machine, config.hrm_self_loops))
    return 64 if config.algo == "ppo" else 100


def build(config: TrainConfig, *, tensorboard_log: str | None = None) -> Setup:
    """Creates the task, the training environment and the model."""
    task = resolve_task(config.task)
    if config.torch_threads:
        th.set_num_threads(config.torch_threads)
    env = build_env(config, task, shaped=True)
    batch = default_batch_size(config, task)
    policy_kwargs = {"net_arch": list(config.net_arch), "activation_fn": ACTIVATIONS[config.activation]}
    common = dict(
        learning_rate=config.learning_rate,
        gamma=config.gamma,
        seed=config.seed,
        device=config.device,
        verbose=0,
        tensorboard_log=tensorboard_log,
        policy_kwargs=policy_kwargs,
    )
    if config.method == "hrm":
        from rmdsl.learners.hrm import HRM

        model = HRM(env, task, config, batch_size=batch, tensorboard_log=tensorboard_log)
        return Setup(task, env, model, batch)
    cls = ALGO_CLASSES[config.algo]
    if config.algo in OFF_POLICY:
        kwargs = dict(common, batch_size=batch, buffer_size=config.buffer_size, train_freq=config.train_freq, gradient_steps=config.gradient_steps)
        if config.learning_starts is not None:
            kwargs["learning_starts"] = config.learning_starts
        if config.algo != "dqn":
            kwargs["tau"] = config.tau
        if config.algo in ("td3", "ddpg") and config.action_noise > 0:
            dim = env.action_space.shape[0]
            kwargs["action_noise"] = NormalActionNoise(np.zeros(dim), config.action_noise * np.ones(dim))
        if config.algo == "dqn":
            kwargs["exploration_fraction"] = config.exploration_fraction
            kwargs["target_update_interval"] = config.target_update_interval
        if config.method == "crm":
            phi = potentials(task.machine.tables, config.rs_gamma, config.rs_sign) if config.shaping else None
            kwargs["replay_buffer_class"] = CRMReplayBuffer
            kwargs["replay_buffer_kwargs"] = {
                "machine": CounterfactualMachine(task.machine.tables, phi, config.gamma),
                "prune": config.crm_prune,
            }
        model = cls("MlpPolicy", env, **kwargs)
    else:
        kwargs = dict(common, batch_size=batch, n_steps=config.n_steps, n_epochs=config.n_epochs, ent_coef=config.ent_coef)
        if config.method == "crm":
            from rmdsl.learners.crm_ppo import CRMPPO

            phi = potentials(task.machine.tables, config.rs_gamma, config.rs_sign) if config.shaping else None
            model = CRMPPO(
                "MlpPolicy",
                env,
                machine=CounterfactualMachine(task.machine.tables, phi, config.gamma),
                max_counterfactuals=config.crm_max_counterfactuals,
                **kwargs,
            )
        else:
            model = cls("MlpPolicy", env, **kwargs)
    return Setup(task, env, model, batch)


def load_model(config: TrainConfig, path, env: gym.Env, task: Task):
    """Loads a saved model of this configuration onto ``env``."""
    if config.method == "hrm":
        from rmdsl.learners.hrm import HRM

        return HRM.load(path, env=env, task=task, config=config)
    if config.method == "crm" and config.algo == "ppo":
        from rmdsl.learners.crm_ppo import CRMPPO

        return CRMPPO.load(path, env=env, device=config.device)
    return ALGO_CLASSES[config.algo].load(path, env=env, device=config.device)
