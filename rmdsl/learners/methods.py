"""One strategy per method: how a run exploits its reward machine, and what follows from that.

``method`` picks how the machine is exploited:

* ``cross`` (:data:`CROSS`): the plain algorithm on the machine-augmented
  observation;
* ``crm``: counterfactual experiences, one per machine state: for the
  off-policy learners in the replay buffer (:data:`CRM`,
  :class:`~rmdsl.learners.crm_buffer.CRMReplayBuffer`), for PPO in the
  rollout (:data:`PPO_CRM`, :class:`~rmdsl.learners.crm_ppo.CRMPPO`, CRM's
  on-policy form);
* ``hrm`` (:data:`HRM_METHOD`): one option per machine edge and a DQN
  controller (:class:`~rmdsl.learners.hrm.HRM`).

Each strategy owns what differs between methods: the experiences one real
step stands for (:meth:`Method.expansion`), the study's default batch, the
limit of an explicit batch, where shaping is applied, and how the model is
built and loaded. :func:`method_of` is the one place that picks a strategy
from a configuration; the factory (:mod:`rmdsl.learners.factory`) only
asks it. The constructor settings of the off-policy learners are assembled
in one place (:func:`off_policy_kwargs`), for CRM, the cross-product
baseline and HRM's option learner alike.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.noise import NormalActionNoise

from rmdsl.compiler.task_data import Task
from rmdsl.errors import RmdslError
from rmdsl.learners.backends import Backend, backend
from rmdsl.learners.baselines_ddpg import baselines_ddpg_kwargs, uses_baselines_ddpg
from rmdsl.learners.crm_buffer import CounterfactualMachine, CRMReplayBuffer
from rmdsl.learners.crm_ppo import CRMPPO, counterfactual_copies
from rmdsl.learners.hrm import HRM, default_option_batch, option_edges
from rmdsl.learners.resolved_run import ResolvedRun
from rmdsl.runs.algorithms import ALGORITHMS, Algorithm
from rmdsl.runs.config import FIXED_CRM_BATCH, TrainConfig

__all__ = ["CRM", "CROSS", "HRM_METHOD", "PPO_CRM", "Method", "hrm_arguments", "method_of", "off_policy_kwargs"]


def off_policy_kwargs(config: TrainConfig, parts: Backend, common: dict[str, Any], batch: int, action_dim: int) -> dict[str, Any]:
    """The constructor settings of an off-policy learner (SB3's names), from ``config``.

    Args:
        config: The configuration.
        parts: The backend (its own constructor settings are added).
        common: The settings every learner takes (learning rate, gamma,
            seed, device, policy settings, ...).
        batch: The batch size.
        action_dim: The size of a (Box) action, for the action noise.
    """
    algorithm = ALGORITHMS[config.algo]
    kwargs = dict(common, batch_size=batch, buffer_size=config.buffer_size, train_freq=config.train_freq,
                  gradient_steps=config.gradient_steps)
    kwargs.update(parts.extra_kwargs)
    if config.learning_starts is not None:
        kwargs["learning_starts"] = config.learning_starts
    if algorithm.soft_updates:
        kwargs["tau"] = config.tau
    if algorithm.action_noise and config.action_noise > 0:
        kwargs["action_noise"] = NormalActionNoise(np.zeros(action_dim), config.action_noise * np.ones(action_dim))
    kwargs.update({k: getattr(config, k) for k in algorithm.own_settings})
    if uses_baselines_ddpg(config):
        kwargs.update(baselines_ddpg_kwargs(config))
    return kwargs


def _counterfactual_machine(run: ResolvedRun) -> CounterfactualMachine:
    task, config = run.task, run.config
    return CounterfactualMachine(task.machine.tables, run.potentials, config.gamma, task.env_end, run.geometry)


class Method:
    """A way of exploiting the machine (this base class is the cross-product baseline's).

    Attributes:
        name: The ``method`` of a config.
        shapes_experience: Shaping is computed in the method's own
            experiences (CRM's counterfactuals), so the environment stays
            unshaped; otherwise the training env is wrapped in
            :class:`~rmdsl.learners.shaping.ShapedRewardEnv`.
        unit: What one of :meth:`expansion`'s experiences per step is, in
            messages.
        memory_keys: The method's own settings that lower the memory a run
            needs (named when a run does not fit).
    """

    name = "cross"
    shapes_experience = False
    unit = ""
    memory_keys = ""

    def expansion(self, config: TrainConfig, task: Task) -> int:
        """Experiences per stored step: 1 for the cross-product baseline."""
        return 1

    def accepts(self, algorithm: Algorithm) -> bool:
        """Whether the method runs with ``algorithm`` (every one of the registry; HRM only its option learners)."""
        return True

    def replays(self, config: TrainConfig) -> bool:
        """Whether the learner draws its batches from a replay buffer (else from a rollout)."""
        return ALGORITHMS[config.algo].off_policy

    def default_batch(self, config: TrainConfig, task: Task) -> int:
        """The study's batch: the algorithm's own (100; 64 for PPO)."""
        return ALGORITHMS[config.algo].default_batch

    def check(self, config: TrainConfig, task: Task) -> None:
        """Fails when an explicit ``batch_size`` exceeds the experiences a batch is drawn from.

        Off-policy batches come from the replay buffer (``buffer_size``
        steps, each standing for :meth:`expansion` experiences); PPO
        minibatches divide the (augmented) rollout.

        Raises:
            RmdslError: Naming the limit and how it is computed.
        """
        if config.batch_size is None:
            return
        k = self.expansion(config, task)
        name = "buffer_size" if self.replays(config) else "n_steps"
        base = getattr(config, name)
        limit = base * k
        if config.batch_size > limit:
            shown = f"{name} ({base})" + (f" × {k} {self.unit}" if k > 1 else "")
            raise RmdslError(f"batch_size must be at most {shown} = {limit} experiences, got {config.batch_size}")

    def memory(self, config: TrainConfig, task: Task, obs_dim: int) -> dict[str, int]:
        """Bytes the method allocates besides the learner's buffer, networks and batch (by part)."""
        return {}

    def build(self, run: ResolvedRun, env: gym.Env, parts: Backend, common: dict[str, Any], batch: int) -> Any:
        """The model of ``run`` on the training env ``env``."""
        config = run.config
        cls = parts.learner_class(config)
        if self.replays(config):
            return cls("MlpPolicy", env, **off_policy_kwargs(config, parts, common, batch, _action_dim(env)))
        return cls("MlpPolicy", env, **common, batch_size=batch,
                   **{k: getattr(config, k) for k in ALGORITHMS[config.algo].own_settings})

    def load(self, run: ResolvedRun, path: Any, env: gym.Env, parts: Backend) -> Any:
        """A saved model of ``run``, onto ``env``."""
        return parts.learner_class(run.config).load(path, env=env, device=parts.device)


def _action_dim(env: gym.Env) -> int:
    shape = env.action_space.shape
    return int(np.prod(shape)) if shape else 1


class _OffPolicyCRM(Method):
    """CRM with an off-policy learner: every stored step is replayed in every machine state."""

    name = "crm"
    shapes_experience = True
    unit = "machine states"

    def expansion(self, config: TrainConfig, task: Task) -> int:
        """One experience per non-terminal machine state."""
        return task.machine.non_terminal_count

    def replays(self, config: TrainConfig) -> bool:
        return True

    def default_batch(self, config: TrainConfig, task: Task) -> int:
        """100 per non-terminal machine state (the study's), or 100 with ``crm_batch: fixed``."""
        return FIXED_CRM_BATCH if config.crm_batch == "fixed" else 100 * task.machine.non_terminal_count

    def build(self, run: ResolvedRun, env: gym.Env, parts: Backend, common: dict[str, Any], batch: int) -> Any:
        config = run.config
        kwargs = off_policy_kwargs(config, parts, common, batch, _action_dim(env))
        kwargs["replay_buffer_class"] = CRMReplayBuffer
        kwargs["replay_buffer_kwargs"] = {"machine": _counterfactual_machine(run), "prune": config.crm_prune}
        return parts.learner_class(config)("MlpPolicy", env, **kwargs)


class _OnPolicyCRM(Method):
    """CRM's on-policy form: each PPO rollout plus its counterfactual copies (:class:`CRMPPO`)."""

    name = "crm"
    shapes_experience = True
    unit = "(1 + counterfactual copies)"

    def expansion(self, config: TrainConfig, task: Task) -> int:
        """The real rollout and one copy per machine state (at most ``crm_max_counterfactuals``)."""
        return 1 + counterfactual_copies(task.machine.non_terminal_count, config.crm_max_counterfactuals)

    def replays(self, config: TrainConfig) -> bool:
        return False

    def default_batch(self, config: TrainConfig, task: Task) -> int:
        """64 per column of the augmented rollout, so that minibatches divide it evenly."""
        return ALGORITHMS[config.algo].default_batch * self.expansion(config, task)

    def build(self, run: ResolvedRun, env: gym.Env, parts: Backend, common: dict[str, Any], batch: int) -> Any:
        config = run.config
        own = {k: getattr(config, k) for k in ALGORITHMS[config.algo].own_settings}
        return CRMPPO("MlpPolicy", env, machine=_counterfactual_machine(run),
                      max_counterfactuals=config.crm_max_counterfactuals, batch_size=batch, **common, **own)

    def load(self, run: ResolvedRun, path: Any, env: gym.Env, parts: Backend) -> Any:
        return CRMPPO.load(path, env=env, device=parts.device)


#: The settings of :func:`off_policy_kwargs` that HRM's own loop uses (and passes on to its option learner).
_HRM_LOOP = ("gamma", "seed", "device", "batch_size", "train_freq", "gradient_steps")


def hrm_arguments(config: TrainConfig, parts: Backend, common: dict[str, Any], batch: int, env: gym.Env,
                  potentials: np.ndarray | None) -> dict[str, Any]:
    """The constructor arguments of :class:`~rmdsl.learners.hrm.HRM` for ``config`` (besides env and task)."""
    kwargs = off_policy_kwargs(config, parts, common, batch, _action_dim(env))
    loop = {k: kwargs.pop(k) for k in _HRM_LOOP}
    tensorboard_log = kwargs.pop("tensorboard_log", None)
    kwargs.pop("verbose", None)
    return dict(
        loop,
        option_algo=config.algo,
        option_class=parts.learner_class(config),
        option_kwargs=kwargs,
        action_noise=kwargs.pop("action_noise", None),
        tensorboard_log=tensorboard_log,
        self_loops=config.hrm_self_loops,
        r_min=config.hrm_r_min,
        r_max=config.hrm_r_max,
        controller_lr=config.hrm_controller_lr,
        controller_batch_size=config.hrm_controller_batch_size,
        controller_exploration=config.hrm_controller_exploration,
        controller_net_arch=list(config.hrm_controller_net_arch or config.net_arch),
        controller_buffer_size=config.hrm_controller_buffer_size,
        controller_learning_starts=config.hrm_controller_learning_starts,
        controller_target_update_interval=config.hrm_controller_target_update_interval,
        activation_fn=parts.activation(config.activation),
        potentials=potentials,
    )


class _HRM(Method):
    """HRM: one option per machine edge, learned off-policy from every stored step, and a controller."""

    name = "hrm"
    unit = "options"
    memory_keys = "hrm_controller_buffer_size, hrm_controller_batch_size, hrm_controller_net_arch"

    def expansion(self, config: TrainConfig, task: Task) -> int:
        """One experience per option (machine edge)."""
        return max(1, len(option_edges(task.machine, config.hrm_self_loops)))

    def accepts(self, algorithm: Algorithm) -> bool:
        """The registry's ``hrm_option`` learners (DQN on Discrete actions, the rest on Box)."""
        return algorithm.hrm_option

    def replays(self, config: TrainConfig) -> bool:
        return True

    def default_batch(self, config: TrainConfig, task: Task) -> int:
        """100 per option, the study's."""
        return default_option_batch(task.machine, config.hrm_self_loops)

    def check(self, config: TrainConfig, task: Task) -> None:
        if config.hrm_controller_batch_size > config.hrm_controller_buffer_size:
            raise RmdslError(
                f"hrm_controller_batch_size must be at most hrm_controller_buffer_size "
                f"({config.hrm_controller_buffer_size}) SMDP transitions, got {config.hrm_controller_batch_size}"
            )
        super().check(config, task)

    def memory(self, config: TrainConfig, task: Task, obs_dim: int) -> dict[str, int]:
        """The controller: its SMDP replay and its Q network.

        The replay allocates every slot up front (observation and next
        observation as float32, option and next machine state as int64,
        reward, done and discount as float32); the Q network has a target,
        gradients and two Adam moments (5 copies) over the options.
        """
        options = self.expansion(config, task)
        arch = list(config.hrm_controller_net_arch or config.net_arch)
        widths = [obs_dim, *arch, options]
        return {
            "controller replay": config.hrm_controller_buffer_size * (2 * obs_dim * 4 + 28),
            "controller networks": 5 * 4 * sum(a * b + b for a, b in zip(widths, widths[1:])),
            "controller batch": config.hrm_controller_batch_size * 4 * (2 * obs_dim + 4 * sum(arch)),
        }

    def build(self, run: ResolvedRun, env: gym.Env, parts: Backend, common: dict[str, Any], batch: int) -> Any:
        return HRM(env, run.task, **hrm_arguments(run.config, parts, common, batch, env, run.potentials))

    def from_config(self, config: TrainConfig, task: Task, env: gym.Env, *, batch_size: int | None = None,
                    potentials: np.ndarray | None = None, **overrides: Any) -> HRM:
        """An :class:`~rmdsl.learners.hrm.HRM` learner of ``config`` on ``env``, with constructor ``overrides``.

        For Python users (and tests) who hold a configuration rather than a
        resolved run; :func:`rmdsl.learners.factory.build` is the way for runs.
        """
        parts = backend(config)
        common = learner_settings(config, parts, env, task, tensorboard_log=None)
        batch = self.default_batch(config, task) if batch_size is None else batch_size
        return HRM(env, task, **dict(hrm_arguments(config, parts, common, batch, env, potentials), **overrides))

    def load(self, run: ResolvedRun, path: Any, env: gym.Env, parts: Backend) -> Any:
        # The constructor arguments are rebuilt from the config; the batch size is the save's.
        common = learner_settings(run.config, parts, env, run.task, tensorboard_log=None)
        arguments = hrm_arguments(run.config, parts, common, self.default_batch(run.config, run.task), env, run.potentials)
        arguments.pop("batch_size")
        return HRM.load(path, env=env, task=run.task, **arguments)


def learner_settings(config: TrainConfig, parts: Backend, env: gym.Env, task: Task, *, tensorboard_log: str | None) -> dict[str, Any]:
    """The settings every learner takes: learning rate, gamma, seed, device, logging and the policy's networks."""
    from rmdsl.learners.obs_normalization import normalizing_policy_kwargs

    policy_kwargs: dict[str, Any] = {"net_arch": list(config.net_arch), "activation_fn": parts.activation(config.activation)}
    if config.normalize_obs:  # the env part of the observation only; the machine's (or option's) one-hot passes through
        env_dim = env.observation_space.shape[0] - task.machine.num_states
        policy_kwargs.update(normalizing_policy_kwargs(env_dim, config.normalize_obs_clip))
    return dict(
        learning_rate=config.learning_rate,
        gamma=config.gamma,
        seed=config.seed,
        device=parts.device,
        verbose=0,
        tensorboard_log=tensorboard_log,
        policy_kwargs=policy_kwargs,
    )


CROSS = Method()
CRM = _OffPolicyCRM()
PPO_CRM = _OnPolicyCRM()
HRM_METHOD = _HRM()


def method_of(config: TrainConfig) -> Method:
    """The strategy of ``config``: the one place that dispatches on ``config.method``."""
    if config.method == "crm":
        return CRM if ALGORITHMS[config.algo].off_policy else PPO_CRM
    return HRM_METHOD if config.method == "hrm" else CROSS
