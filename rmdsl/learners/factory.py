"""Building environments and models for a training configuration.

``method`` picks how the reward machine is exploited:

* ``cross``: the plain SB3 algorithm on the machine-augmented observation;
* ``crm``: counterfactual experiences (a :class:`CRMReplayBuffer` for the
  off-policy algorithms, :class:`CRMPPO` for PPO);
* ``hrm``: options per machine edge with a DQN controller (:class:`HRM`).

``backend`` picks who implements the algorithm: ``sb3`` (stable-baselines3,
and sb3-contrib for TQC and CrossQ, on torch) or ``sbx`` (SBX on JAX, see
:mod:`rmdsl.learners.sbx_backend`, imported only then). Both get the same
replay buffer, shaping and settings; :func:`algo_class` is the one place
that chooses between them.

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
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from sb3_contrib import TQC, CrossQ
from stable_baselines3 import DDPG, DQN, PPO, SAC, TD3
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.noise import NormalActionNoise

from rmdsl.compiler.task_data import Task
from rmdsl.errors import RmdslError
from rmdsl.learners.baselines_ddpg import BaselinesDDPG, baselines_ddpg_kwargs, uses_baselines_ddpg
from rmdsl.runs.config import FIXED_CRM_BATCH, OFF_POLICY, TrainConfig
from rmdsl.learners.crm_buffer import CounterfactualMachine, CRMReplayBuffer
from rmdsl.learners.obs_normalization import normalizing_policy_kwargs
from rmdsl.learners.resolved_run import ResolvedRun
from rmdsl.learners.shaping import ShapedRewardEnv

#: The torch learner of each ``algo`` (backend sb3); the JAX ones are in
#: :data:`rmdsl.learners.sbx_backend.ALGO_CLASSES`.
ALGO_CLASSES = {"sac": SAC, "td3": TD3, "ddpg": DDPG, "ppo": PPO, "dqn": DQN, "tqc": TQC, "crossq": CrossQ}
ACTIVATIONS = {"relu": th.nn.ReLU, "tanh": th.nn.Tanh}
#: Algorithms whose policies act in continuous (Box) action spaces only.
CONTINUOUS = ("sac", "td3", "ddpg", "tqc", "crossq")
#: Algorithms without target networks (``tau`` does not apply).
NO_TARGET_NETWORKS = ("crossq",)


@dataclass
class Setup:
    """What :func:`build` produced."""

    task: Task
    env: gym.Env
    model: object | None  # None when built with ``with_model=False`` (a resume loads its own)
    batch_size: int


@dataclass(frozen=True)
class Backend:
    """What differs between the torch (``sb3``) and the JAX (``sbx``) learners.

    Attributes:
        classes: The learner class of each ``algo``.
        activations: ``activation`` -> what the policies take as ``activation_fn``.
        device: The torch device of the learner (SBX keeps torch on the CPU;
            its JAX device is chosen by :func:`backend`).
        extra_kwargs: Constructor settings every learner of the backend gets.
    """

    classes: Mapping[str, type]
    activations: Mapping[str, Any]
    device: str
    extra_kwargs: Mapping[str, Any] = field(default_factory=dict)


def backend(config: TrainConfig, strict: bool = True) -> Backend:
    """The learners of ``config.backend``: the one place that picks by backend.

    For ``sbx`` this imports JAX (a missing ``jax`` extra fails here with a
    ``ModuleNotFoundError``, before any environment or run file exists) and
    makes the device ``config.device`` names JAX's default.

    Args:
        config: The configuration.
        strict: Fail when the device does not exist here (training). Loading
            a model to evaluate it (``strict=False``) takes what there is, as
            SB3's loader does for a missing CUDA device: a run trained on a
            GPU can be evaluated on a laptop.

    Raises:
        RmdslError: ``strict`` and the device does not exist here.
    """
    if config.backend == "sbx":
        from rmdsl.learners import sbx_backend

        try:
            sbx_backend.select_device(config.device)
        except RmdslError:
            if strict:
                raise
            sbx_backend.select_device("auto")
        return Backend(sbx_backend.ALGO_CLASSES, sbx_backend.ACTIVATIONS, "cpu", sbx_backend.MATCH_SB3)
    if strict:
        check_device(config.device)
    return Backend(ALGO_CLASSES, ACTIVATIONS, config.device)


def algo_class(config: TrainConfig, parts: Backend) -> type:
    """The class that learns ``config`` (off-policy and plain PPO; CRM-PPO and HRM have their own)."""
    if uses_baselines_ddpg(config):  # torch only (TrainConfig refuses it with sbx)
        return BaselinesDDPG
    return parts.classes[config.algo]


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
    if shaped and (run.potentials is not None or run.geometry is not None) and config.method != "crm":
        env = ShapedRewardEnv(env, run.potentials, config.gamma, geometry=run.geometry)
    return env


def check_action_space(config: TrainConfig, env: gym.Env) -> None:
    """Fails when the algorithm cannot act in the environment's action space.

    Raises:
        RmdslError: dqn on continuous actions, sac/td3/ddpg (or HRM's options)
            on discrete ones, or an action space no algorithm here handles.
    """
    space = env.action_space
    name = getattr(getattr(env, "adapter", None), "env_id", None) or "the environment"
    if config.algo == "dqn":
        if not isinstance(space, gym.spaces.Discrete):
            raise RmdslError(f"dqn needs a discrete action space; {name} has {space}")
    elif config.algo in CONTINUOUS:
        if not isinstance(space, gym.spaces.Box):
            raise RmdslError(f"{config.algo} needs a continuous (Box) action space; {name} has {space} (use --algo dqn or ppo)")
    elif not isinstance(space, (gym.spaces.Box, gym.spaces.Discrete)):
        raise RmdslError(f"{config.algo} supports Box and Discrete action spaces; {name} has {space}")


def check_device(device: str) -> None:
    """Fails when ``device`` names hardware this machine lacks.

    SB3 would quietly fall back to the CPU for ``cuda`` without a GPU, and
    fail deep inside torch for ``cuda:9``; an explicit device is taken at its
    word (``auto`` still picks a GPU when there is one, else the CPU).

    Raises:
        RmdslError: Naming the device and what is available.
    """
    if device in ("cpu", "auto"):
        return
    if device.startswith("cuda"):
        if not th.cuda.is_available():
            raise RmdslError(f"device {device!r}: no CUDA device is available here; use device=cpu or device=auto")
        count = th.cuda.device_count()
        index = int(device.partition(":")[2] or 0)
        if index >= count:
            raise RmdslError(
                f"device {device!r}: this machine has {count} CUDA device(s), "
                f"cuda:0{f' to cuda:{count - 1}' if count > 1 else ''}"
            )
        return
    if device == "mps":
        mps = getattr(th.backends, "mps", None)
        if mps is None or not mps.is_available():
            raise RmdslError("device 'mps': Apple's Metal backend is not available here; use device=cpu or device=auto")


def expansion(config: TrainConfig, task: Task) -> int:
    """Experiences per stored step: machine states for CRM, options for HRM, else 1."""
    if config.method == "crm":
        n = task.machine.non_terminal_count
        if config.algo == "ppo":
            copies = n if config.crm_max_counterfactuals is None else min(n, config.crm_max_counterfactuals)
            return 1 + copies  # the real rollout and one copy per machine state
        return n
    if config.method == "hrm":
        from rmdsl.learners.hrm import option_edges

        return max(1, len(option_edges(task.machine, config.hrm_self_loops)))
    return 1


def check_batch_size(config: TrainConfig, task: Task) -> None:
    """Fails when an explicit ``batch_size`` exceeds the experiences a batch is drawn from.

    Off-policy batches come from the replay buffer (``buffer_size`` steps,
    each standing for one experience per machine state under CRM, per option
    under HRM); PPO minibatches divide the (augmented) rollout.

    Raises:
        RmdslError: Naming the limit and how it is computed.
    """
    if config.method == "hrm" and config.hrm_controller_batch_size > config.hrm_controller_buffer_size:
        raise RmdslError(
            f"hrm_controller_batch_size must be at most hrm_controller_buffer_size "
            f"({config.hrm_controller_buffer_size}) SMDP transitions, got {config.hrm_controller_batch_size}"
        )
    if config.batch_size is None:
        return
    k = expansion(config, task)
    if config.method == "hrm" or config.algo in OFF_POLICY:
        base, name = config.buffer_size, "buffer_size"
        unit = "options" if config.method == "hrm" else "machine states"
    else:
        base, name = config.n_steps, "n_steps"
        unit = "(1 + counterfactual copies)"
    limit = base * k
    if config.batch_size > limit:
        shown = f"{name} ({base})" + (f" × {k} {unit}" if k > 1 else "")
        raise RmdslError(f"batch_size must be at most {shown} = {limit} experiences, got {config.batch_size}")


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
    parts: dict[str, int] = {}
    if config.method == "hrm" or config.algo in OFF_POLICY:
        # One real step: observation and next observation, action, reward, flags.
        parts["replay buffer"] = config.buffer_size * (2 * max(env_dim, 1) * obs_bytes + 4 * act_dim + 8)
    else:
        rollout = config.n_steps * expansion(config, task)
        parts["rollout"] = rollout * (obs_dim * 4 + 4 * act_dim + 32)
    widths = [obs_dim, *config.net_arch]
    layer_params = sum(a * b + b for a, b in zip(widths, widths[1:]))
    # Actor and critics (SAC keeps two critics and their targets), each with
    # gradients and two Adam moments: at least 4 copies of float32 parameters.
    parts["networks"] = 4 * 4 * 3 * layer_params
    # A batch: observations (twice), and each hidden layer's activations and
    # their gradients in the actor and a critic.
    parts["training batch"] = batch * 4 * (2 * obs_dim + 4 * sum(config.net_arch))
    if config.method == "hrm":
        # HRM's controller (rmdsl.learners.hrm.Controller): its SMDP replay
        # allocates every slot up front (observation and next observation as
        # float32, option and next machine state as int64, reward, done and
        # discount as float32), and a Q network with its target, gradients and
        # two Adam moments (5 copies) over the options.
        options = expansion(config, task)
        parts["controller replay"] = config.hrm_controller_buffer_size * (2 * obs_dim * 4 + 28)
        arch = list(config.hrm_controller_net_arch or config.net_arch)
        widths = [obs_dim, *arch, options]
        parts["controller networks"] = 5 * 4 * sum(a * b + b for a, b in zip(widths, widths[1:]))
        parts["controller batch"] = config.hrm_controller_batch_size * 4 * (2 * obs_dim + 4 * sum(arch))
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
        hrm_keys = (
            " (or hrm_controller_buffer_size, hrm_controller_batch_size, hrm_controller_net_arch)"
            if config.method == "hrm"
            else ""
        )
        detail = ", ".join(f"{name} {v / gib:.1f} GiB" for name, v in sorted(parts.items(), key=lambda kv: -kv[1]) if v >= gib / 10)
        raise RmdslError(
            f"this configuration needs at least {need / gib:.1f} GiB of memory ({detail}), more than this "
            f"machine's {total / gib:.1f} GiB; lower buffer_size, batch_size, n_steps or net_arch{hrm_keys}"
        )


def default_batch_size(config: TrainConfig, task: Task) -> int:
    """The study's batch sizes: 100·n for CRM and HRM, 100 otherwise (64 for PPO).

    With ``crm_batch: fixed``, off-policy CRM uses 100 too, whatever the
    number of machine states (the trade-off is in :class:`TrainConfig`).
    """
    if config.batch_size is not None:
        return config.batch_size
    n = task.machine.non_terminal_count
    if config.method == "crm":
        if config.algo == "ppo":
            # 64 per column of the augmented rollout (the real one plus one copy
            # per machine state), so minibatches divide it evenly.
            copies = n if config.crm_max_counterfactuals is None else min(n, config.crm_max_counterfactuals)
            return 64 * (1 + copies)
        return FIXED_CRM_BATCH if config.crm_batch == "fixed" else 100 * n
    if config.method == "hrm":
        from rmdsl.learners.hrm import option_edges

        return 100 * len(option_edges(task.machine, config.hrm_self_loops))
    return 64 if config.algo == "ppo" else 100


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
    policy_kwargs = {"net_arch": list(config.net_arch), "activation_fn": parts.activations[config.activation]}
    if config.normalize_obs and config.method != "hrm":  # HRM builds its option model's own
        env_dim = env.observation_space.shape[0] - task.machine.num_states
        policy_kwargs.update(normalizing_policy_kwargs(env_dim, config.normalize_obs_clip))
    common = dict(
        learning_rate=config.learning_rate,
        gamma=config.gamma,
        seed=config.seed,
        device=parts.device,
        verbose=0,
        tensorboard_log=tensorboard_log,
        policy_kwargs=policy_kwargs,
    )
    if config.method == "hrm":
        from rmdsl.learners.hrm import HRM

        model = HRM(env, task, config, batch_size=batch, tensorboard_log=tensorboard_log, potentials=run.potentials)
        return Setup(task, env, model, batch)
    cls = algo_class(config, parts)
    if config.algo in OFF_POLICY:
        kwargs = dict(common, batch_size=batch, buffer_size=config.buffer_size, train_freq=config.train_freq, gradient_steps=config.gradient_steps)
        kwargs.update(parts.extra_kwargs)
        if config.learning_starts is not None:
            kwargs["learning_starts"] = config.learning_starts
        if config.algo != "dqn" and config.algo not in NO_TARGET_NETWORKS:
            kwargs["tau"] = config.tau
        if config.algo in ("td3", "ddpg") and config.action_noise > 0:
            dim = env.action_space.shape[0]
            kwargs["action_noise"] = NormalActionNoise(np.zeros(dim), config.action_noise * np.ones(dim))
        if config.algo == "dqn":
            kwargs["exploration_fraction"] = config.exploration_fraction
            kwargs["target_update_interval"] = config.target_update_interval
        if config.method == "crm":
            kwargs["replay_buffer_class"] = CRMReplayBuffer
            kwargs["replay_buffer_kwargs"] = {
                "machine": CounterfactualMachine(task.machine.tables, run.potentials, config.gamma, task.env_end, run.geometry),
                "prune": config.crm_prune,
            }
        if uses_baselines_ddpg(config):
            kwargs.update(baselines_ddpg_kwargs(config))
        model = cls("MlpPolicy", env, **kwargs)
    else:
        kwargs = dict(common, batch_size=batch, n_steps=config.n_steps, n_epochs=config.n_epochs, ent_coef=config.ent_coef)
        if config.method == "crm":
            from rmdsl.learners.crm_ppo import CRMPPO

            model = CRMPPO(
                "MlpPolicy",
                env,
                machine=CounterfactualMachine(task.machine.tables, run.potentials, config.gamma, task.env_end, run.geometry),
                max_counterfactuals=config.crm_max_counterfactuals,
                **kwargs,
            )
        else:
            model = cls("MlpPolicy", env, **kwargs)
    return Setup(task, env, model, batch)


def load_model(run: ResolvedRun, path, env: gym.Env):
    """Loads a saved model of this run onto ``env`` (with the learners of its backend)."""
    config = run.config
    parts = backend(config, strict=False)
    if config.method == "hrm":
        from rmdsl.learners.hrm import HRM

        return HRM.load(path, env=env, task=run.task, config=config, potentials=run.potentials)
    if config.method == "crm" and config.algo == "ppo":
        from rmdsl.learners.crm_ppo import CRMPPO

        return CRMPPO.load(path, env=env, device=parts.device)
    return algo_class(config, parts).load(path, env=env, device=parts.device)
