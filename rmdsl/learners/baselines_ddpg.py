"""DDPG as OpenAI baselines ran it for the original reward-machine code.

SB3's :class:`~stable_baselines3.DDPG` lacks four things the original
recipe (``reward_machines/rl_agents/ddpg/ddpg.py`` on baselines' DDPG) relies
on; :class:`BaselinesDDPG` adds them as an SB3 subclass, so replay buffers
(the CRM buffer included), callbacks, saving and loading work unchanged:

* **adaptive parameter-space noise** (:mod:`rmdsl.learners.param_noise`): a
  perturbed copy of the actor explores, redrawn at every episode start; its
  ``σ`` is adapted every ``param_noise_interval`` updates on a batch of replay
  observations (counterfactual ones under CRM, as in the original, where the
  counterfactual experiences sit in the same memory);
* **separate learning rates** for actor and critic (``actor_lr``, ``critic_lr``);
* **L2 regularisation of the critic**: ``critic_l2 · Σ‖W‖²/2`` over the
  hidden layers' weight matrices (not biases, not the output layer), which is
  what ``tf.contrib.layers.l2_regularizer`` applied there;
* the target networks move after **every** update (baselines' ``tau`` step per
  train step, SB3's DDPG does the same with ``policy_delay=1``).

Updates follow DDPG's definition: critic on ``r + γ(1 − done)Q'(s', μ'(s'))``
(no target-policy smoothing), actor on ``−Q(s, μ(s))``. Everything else —
``train_freq``, ``gradient_steps``, ``batch_size``, ``tau`` — is the ordinary
SB3 setting (the original: 50 updates after every 100 steps, tau 0.01).

Deliberate deviations, also listed in the presets: network initialisation is
PyTorch's (baselines used orthogonal hidden layers and ±3e-3 uniform output
layers); the warm-up before the first update follows SB3's ``learning_starts``
with the perturbed actor acting from the first step (baselines had no random
warm-up either).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3 import DDPG
from stable_baselines3.common.utils import polyak_update

from rmdsl.runs.config import BASELINES_DDPG_KEYS, TrainConfig
from rmdsl.learners.param_noise import AdaptiveParamNoise, action_distance, perturb_into, perturbed_copy


def uses_baselines_ddpg(config: TrainConfig) -> bool:
    """Whether ``config`` asks for :class:`BaselinesDDPG` (ddpg with any of its own settings)."""
    return config.algo == "ddpg" and any(getattr(config, k) not in (None, 0.0) for k in BASELINES_DDPG_KEYS)


def baselines_ddpg_kwargs(config: TrainConfig) -> dict[str, Any]:
    """The constructor arguments of :class:`BaselinesDDPG` that ``config`` sets."""
    return {
        "actor_lr": config.actor_lr,
        "critic_lr": config.critic_lr,
        "critic_l2": config.critic_l2,
        "param_noise": config.param_noise,
        "param_noise_interval": config.param_noise_interval,
    }


class BaselinesDDPG(DDPG):
    """DDPG with adaptive parameter noise, separate learning rates and critic L2.

    Args:
        policy: As for SB3's DDPG (``"MlpPolicy"``).
        env: The environment.
        actor_lr: Adam learning rate of the actor (``None``: ``learning_rate``).
        critic_lr: Adam learning rate of the critic (``None``: ``learning_rate``).
        critic_l2: Weight of the L2 penalty on the critic's hidden weights.
        param_noise: Initial and desired action stddev of the parameter
            noise; ``0`` disables it (then ``action_noise``, if any, explores).
        param_noise_interval: Adapt ``σ`` before every this many updates.
        **kwargs: Everything else SB3's DDPG takes.
    """

    def __init__(
        self,
        policy: Any,
        env: Any,
        *,
        actor_lr: float | None = None,
        critic_lr: float | None = None,
        critic_l2: float = 0.0,
        param_noise: float = 0.0,
        param_noise_interval: int = 50,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        self.actor_lr = actor_lr
        self.critic_lr = critic_lr
        self.critic_l2 = float(critic_l2)
        self.param_noise_interval = int(param_noise_interval)
        self.param_noise = AdaptiveParamNoise(param_noise, param_noise) if param_noise > 0 else None
        self._perturb_pending = True
        super().__init__(policy, env, _init_setup_model=False, **kwargs)
        if _init_setup_model:
            self._setup_model()

    # -- model ------------------------------------------------------------------------------

    def _setup_model(self) -> None:
        super()._setup_model()
        self._set_learning_rates()
        self._make_perturbed_actors()

    def _make_perturbed_actors(self) -> None:
        if self.param_noise is None:
            self.perturbed_actor = self.adaptive_actor = None
            return
        self.perturbed_actor = perturbed_copy(self.actor)  # acts in the environment
        self.adaptive_actor = perturbed_copy(self.actor)  # measures the distance when adapting
        self._perturb_pending = True

    def _set_learning_rates(self) -> None:
        base = self.lr_schedule(1.0)
        for optimizer, lr in ((self.actor.optimizer, self.actor_lr), (self.critic.optimizer, self.critic_lr)):
            for group in optimizer.param_groups:
                group["lr"] = base if lr is None else lr

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "perturbed_actor", "adaptive_actor"]

    def set_parameters(self, *args: Any, **kwargs: Any) -> None:  # after load: rebuild the copies
        super().set_parameters(*args, **kwargs)
        self._make_perturbed_actors()

    # -- exploration ------------------------------------------------------------------------

    def exploration_action(self, observation: np.ndarray) -> np.ndarray:
        """The perturbed actor's action for ``observation`` (a batch), in [-1, 1].

        Redraws the perturbation first when an episode has started since the
        last call.
        """
        assert self.param_noise is not None and self.perturbed_actor is not None
        if self._perturb_pending:
            perturb_into(self.perturbed_actor, self.actor, self.param_noise.current_stddev)
            self._perturb_pending = False
        obs_tensor, _ = self.policy.obs_to_tensor(observation)
        with th.no_grad():
            return self.perturbed_actor(obs_tensor).cpu().numpy()

    def episode_started(self) -> None:
        """Marks an episode start: the next exploration action uses a fresh perturbation."""
        self._perturb_pending = True

    def _sample_action(self, learning_starts: int, action_noise: Any = None, n_envs: int = 1):
        if self.param_noise is None or not isinstance(self.action_space, spaces.Box):
            return super()._sample_action(learning_starts, action_noise, n_envs)
        if self.num_timesteps < learning_starts:
            return super()._sample_action(learning_starts, action_noise, n_envs)  # SB3's uniform warm-up
        scaled = self.exploration_action(self._last_obs)
        if action_noise is not None:
            scaled = np.clip(scaled + action_noise(), -1, 1)
        return self.policy.unscale_action(scaled), scaled

    def _store_transition(self, replay_buffer, buffer_action, new_obs, reward, dones, infos) -> None:
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
        if np.any(dones):
            self.episode_started()

    def adapt_param_noise(self, observations: th.Tensor) -> float:
        """One adaptation of ``σ`` on a batch of observations; returns the measured distance."""
        assert self.param_noise is not None and self.adaptive_actor is not None
        perturb_into(self.adaptive_actor, self.actor, self.param_noise.current_stddev)
        distance = action_distance(self.actor, self.adaptive_actor, observations)
        self.param_noise.adapt(distance)
        return distance

    # -- updates ----------------------------------------------------------------------------

    def critic_penalty(self) -> th.Tensor:
        """``critic_l2`` times half the sum of the squared hidden-layer weights of the critic (baselines' ``critic_l2_reg``)."""
        linears = [m for m in self.critic.qf0.modules() if isinstance(m, th.nn.Linear)]
        hidden = linears[:-1]  # the output layer is not regularised
        return self.critic_l2 * sum(0.5 * th.sum(m.weight**2) for m in hidden)

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        actor_losses, critic_losses, distances = [], [], []
        for step in range(gradient_steps):
            self._n_updates += 1
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            if self.param_noise is not None and step % self.param_noise_interval == 0:
                distances.append(self.adapt_param_noise(data.observations))
            with th.no_grad():
                next_q = self.critic_target.q1_forward(data.next_observations, self.actor_target(data.next_observations))
                target = data.rewards + (1 - data.dones) * self.gamma * next_q
            q = self.critic.q1_forward(data.observations, data.actions)
            critic_loss = F.mse_loss(q, target)
            if self.critic_l2 > 0:
                critic_loss = critic_loss + self.critic_penalty()
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()

            actor_loss = -self.critic.q1_forward(data.observations, self.actor(data.observations)).mean()
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()

            polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
            polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)
            critic_losses.append(critic_loss.item())
            actor_losses.append(actor_loss.item())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if critic_losses:
            self.logger.record("train/critic_loss", float(np.mean(critic_losses)))
            self.logger.record("train/actor_loss", float(np.mean(actor_losses)))
        if self.param_noise is not None:
            self.logger.record("train/param_noise_stddev", self.param_noise.current_stddev)
            if distances:
                self.logger.record("train/param_noise_distance", float(np.mean(distances)))
