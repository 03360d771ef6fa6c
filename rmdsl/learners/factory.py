"""Building environments and models for a training configuration.

How the machine is exploited (``method``) is the business of the method's
strategy (:mod:`rmdsl.learners.methods`); who implements the algorithm
(``backend``: stable-baselines3 on torch, or SBX on JAX) of
:mod:`rmdsl.learners.backends`; the facts about each algorithm of the
registry (:mod:`rmdsl.runs.algorithms`). This module puts them together.

Every algorithm uses its library's own policies with 2×256 ReLU networks by
default (for CrossQ too: sb3-contrib's own default critic is 1024 wide).

:func:`build` checks what :mod:`rmdsl.runs.config` cannot check alone,
before any model exists: that the algorithm fits the environment's action
space, that the device exists, that an explicit ``batch_size`` does not exceed
what the buffer or rollout can hold, and that the run fits in this machine's
memory (:func:`memory_estimate`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.monitor import Monitor

from rmdsl.compiler.task_data import Task
from rmdsl.errors import RmdslError
from rmdsl.learners.backends import backend
from rmdsl.learners.methods import learner_settings, method_of
from rmdsl.learners.resolved_run import ResolvedRun
from rmdsl.learners.shaping import ShapedRewardEnv
from rmdsl.runs.algorithms import ALGORITHMS
from rmdsl.runs.config import TrainConfig

#: The Gymnasium space class of each of the registry's action-space names.
_SPACES = {"box": gym.spaces.Box, "discrete": gym.spaces.Discrete}


@dataclass
class Setup:
    """What :func:`build` produced."""

    task: Task
    env: gym.Env
    model: object | None  # None when built with ``with_model=False`` (a resume loads its own)
    batch_size: int


def build_env(run: ResolvedRun, shaped: bool) -> gym.Env:
    """The training (``shaped=True`` applies shaping) or evaluation environment of a run."""
    config = run.config
    env = run.make_env()
    try:
        check_action_space(config, env)
    except RmdslError:
        env.close()
        raise
    env = Monitor(env)  # records the unshaped machine return
    if shaped and (run.potentials is not None or run.geometry is not None) and not method_of(config).shapes_experience:
        env = ShapedRewardEnv(env, run.potentials, config.gamma, geometry=run.geometry)
    return env


def fitting_algos(config: TrainConfig, space: gym.Space) -> list[str]:
    """The algorithms that act in ``space`` with the run's method (for HRM, its option learners) and backend.

    In registry order; backend ``sbx`` offers only the learners with an SBX import path.
    """
    kinds = {k for k, cls in _SPACES.items() if isinstance(space, cls)}
    method = method_of(config)
    return [a.name for a in ALGORITHMS.values()
            if kinds & set(a.action_spaces) and method.accepts(a) and (config.backend != "sbx" or a.sbx)]


def check_action_space(config: TrainConfig, env: gym.Env) -> None:
    """Fails when the algorithm cannot act in the environment's action space.

    The message names the algorithms that can, with the run's method (for
    HRM only its option learners, :meth:`~rmdsl.learners.methods.Method.accepts`).

    Raises:
        RmdslError: dqn on continuous actions, sac/td3/ddpg (or HRM's Box
            option learners) on discrete ones, or an action space no
            algorithm here handles.
    """
    space = env.action_space
    name = getattr(getattr(env, "adapter", None), "env_id", None) or "the environment"
    accepted = ALGORITHMS[config.algo].action_spaces
    if isinstance(space, tuple(_SPACES[k] for k in accepted)):
        return
    fits = fitting_algos(config, space)
    use = f" (use --algo {' or '.join(fits)})" if fits else ""
    if not fits and config.backend != "sb3":
        torch_fits = fitting_algos(replace(config, backend="sb3"), space)
        if torch_fits:
            use = f" (backend {config.backend} has no learner for it; with backend sb3: --algo {' or '.join(torch_fits)})"
    if accepted == ("discrete",):
        raise RmdslError(f"{config.algo} needs a discrete action space; {name} has {space}{use}")
    if accepted == ("box",):
        raise RmdslError(f"{config.algo} needs a continuous (Box) action space; {name} has {space}{use}")
    raise RmdslError(f"{config.algo} supports Box and Discrete action spaces; {name} has {space}")


def expansion(config: TrainConfig, task: Task) -> int:
    """Experiences per stored step: machine states for CRM, options for HRM, else 1 (the method's)."""
    return method_of(config).expansion(config, task)


def check_batch_size(config: TrainConfig, task: Task) -> None:
    """Fails when an explicit batch size exceeds the experiences a batch is drawn from (the method's rule).

    Raises:
        RmdslError: Naming the limit and how it is computed.
    """
    method_of(config).check(config, task)


def physical_memory() -> int | None:
    """Bytes of physical memory, or ``None`` where the system does not say."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):  # pragma: no cover - not POSIX
        return None


def memory_estimate(config: TrainConfig, task: Task, env: gym.Env, batch: int) -> dict[str, int]:
    """A lower bound of the bytes a run allocates, by part.

    Counts the replay buffer (or PPO's augmented rollout), one training batch
    with the activations of its forward and backward passes, and the networks
    with their gradients and optimiser state. Deliberately a lower bound: it
    exists to refuse settings that cannot fit (``batch_size=1e9``,
    ``buffer_size=1e12``) before the process is killed for memory, not to
    second-guess ones that might.
    """
    space = env.observation_space
    obs_dim = int(np.prod(space.shape)) if space.shape else 1
    obs_bytes = np.dtype(space.dtype).itemsize if space.dtype is not None else 4
    act = env.action_space
    act_dim = int(np.prod(act.shape)) if act.shape else 1
    env_dim = obs_dim - task.machine.num_states
    method = method_of(config)
    parts: dict[str, int] = {}
    if method.replays(config):
        # One real step: observation and next observation, action, reward, flags.
        parts["replay buffer"] = config.buffer_size * (2 * max(env_dim, 1) * obs_bytes + 4 * act_dim + 8)
    else:
        rollout = config.n_steps * method.expansion(config, task)
        parts["rollout"] = rollout * (obs_dim * 4 + 4 * act_dim + 32)
    widths = [obs_dim, *config.net_arch]
    layer_params = sum(a * b + b for a, b in zip(widths, widths[1:]))
    # Actor and critics (SAC keeps two critics and their targets), each with
    # gradients and two Adam moments: at least 4 copies of float32 parameters.
    parts["networks"] = 4 * 4 * 3 * layer_params
    # A batch: observations (twice), and each hidden layer's activations and
    # their gradients in the actor and a critic.
    parts["training batch"] = batch * 4 * (2 * obs_dim + 4 * sum(config.net_arch))
    parts.update(method.memory(config, task, obs_dim))
    return parts


def check_memory(config: TrainConfig, task: Task, env: gym.Env, batch: int) -> None:
    """Fails when :func:`memory_estimate` exceeds this machine's physical memory.

    Raises:
        RmdslError: Naming the estimate by part and the memory available.
    """
    total = physical_memory()
    if total is None:
        return
    parts = memory_estimate(config, task, env, batch)
    need = sum(parts.values())
    if need > total:
        gib = 1024**3
        keys = method_of(config).memory_keys
        detail = ", ".join(f"{name} {v / gib:.1f} GiB" for name, v in sorted(parts.items(), key=lambda kv: -kv[1]) if v >= gib / 10)
        raise RmdslError(
            f"this configuration needs at least {need / gib:.1f} GiB of memory ({detail}), more than this "
            f"machine's {total / gib:.1f} GiB; lower buffer_size, batch_size, n_steps or net_arch{f' (or {keys})' if keys else ''}"
        )


def default_batch_size(config: TrainConfig, task: Task) -> int:
    """The batch of a run: an explicit ``batch_size``, else its method's default (the study's).

    The study's: 100·n for CRM (n non-terminal machine states; 100 with
    ``crm_batch: fixed``, the trade-off is in :class:`TrainConfig`) and for
    HRM (n options), 64 per column of the augmented rollout for PPO-CRM,
    100 otherwise (64 for PPO).
    """
    if config.batch_size is not None:
        return config.batch_size
    return method_of(config).default_batch(config, task)


def build(run: ResolvedRun | TrainConfig, *, tensorboard_log: str | None = None, with_model: bool = True) -> Setup:
    """Creates the training environment and the model of a run (a configuration is resolved first).

    Args:
        run: The resolved run, or a configuration to resolve.
        tensorboard_log: The model's TensorBoard folder.
        with_model: ``False`` runs every check and makes the environment but
            no model (``Setup.model`` is ``None``): a resume loads its model
            from a checkpoint instead of building one to throw away.
    """
    if isinstance(run, TrainConfig):
        run = ResolvedRun.resolve(run)
    config, task = run.config, run.task
    parts = backend(config)
    check_batch_size(config, task)
    if config.torch_threads:
        th.set_num_threads(config.torch_threads)
    env = build_env(run, shaped=True)
    batch = default_batch_size(config, task)
    try:
        check_memory(config, task, env, batch)
    except RmdslError:
        env.close()
        raise
    if not with_model:
        return Setup(task, env, None, batch)
    settings = learner_settings(config, parts, env, task, tensorboard_log=tensorboard_log)
    return Setup(task, env, method_of(config).build(run, env, parts, settings, batch), batch)


def load_model(run: ResolvedRun, path, env: gym.Env):
    """Loads a saved model of this run onto ``env`` (with the learners of its backend)."""
    return method_of(run.config).load(run, path, env, backend(run.config, strict=False))
