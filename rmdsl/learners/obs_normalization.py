"""Observation normalisation that counterfactual and option experiences share.

SB3's ``VecNormalize`` cannot be used with CRM or HRM: the buffers rebuild
observations at sample time (one per machine state, one per option), so a
normaliser applied by the environment would see only the real ones, and the
stored observations would mix statistics from different times. Here the
normalisation lives *inside the networks*, as OpenAI baselines' DDPG does it
(``obs_rms`` applied in the actor and critic):

* :class:`ObservationNormalizer` holds running mean and variance of the
  **environment part** of the observation (the first ``env_dim`` entries) and
  maps ``x ↦ clip((x − mean) / sqrt(var + ε), ±clip)`` there; the one-hot
  machine-state (or option) part is passed through untouched. Its statistics
  are ``torch`` buffers, so they are saved in every checkpoint and
  ``final_model.zip`` and used by ``rmc eval`` without further plumbing.
* :class:`NormalizedFlattenExtractor` is the SB3 features extractor that
  applies it; actor, critic and their targets all hold the *same*
  normaliser object, so every network sees the same statistics.
* :class:`ObsNormalizationCallback` updates the statistics from the **real**
  observations the agent sees (``new_obs`` of each step, as SB3's
  ``VecNormalize`` and baselines' ``store_transition`` do). A real and each of
  its counterfactual experiences differ only in the one-hot part, so they are
  normalised identically.

Statistics start at mean 0 and variance 1 (identity until the first update),
with the parallel-variance update of Chan et al. (the one SB3's
``RunningMeanStd`` uses).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor


class ObservationNormalizer(th.nn.Module):
    """Running normalisation of the first ``env_dim`` observation entries.

    Args:
        env_dim: How many leading entries are the environment's (the rest,
            e.g. a one-hot machine state, is left as it is).
        clip: Normalised values are clipped to ``[-clip, clip]`` (baselines: 5).
        epsilon: Added to the variance (and the initial count).
    """

    def __init__(self, env_dim: int, clip: float = 5.0, epsilon: float = 1e-8) -> None:
        super().__init__()
        if env_dim < 1:
            raise ValueError(f"env_dim must be at least 1, got {env_dim}")
        self.env_dim = int(env_dim)
        self.clip = float(clip)
        self.epsilon = float(epsilon)
        self.register_buffer("mean", th.zeros(self.env_dim, dtype=th.float64))
        self.register_buffer("var", th.ones(self.env_dim, dtype=th.float64))
        self.register_buffer("count", th.tensor(epsilon, dtype=th.float64))

    def update(self, observations: np.ndarray) -> None:
        """Adds a batch ``[n, obs_dim]`` (or one observation) of real observations to the statistics."""
        x = np.asarray(observations, dtype=np.float64).reshape(-1, np.shape(observations)[-1])[:, : self.env_dim]
        n = x.shape[0]
        if n == 0:
            return
        batch_mean, batch_var = x.mean(axis=0), x.var(axis=0)
        mean, var, count = self.mean.cpu().numpy(), self.var.cpu().numpy(), float(self.count)
        delta = batch_mean - mean
        total = count + n
        new_mean = mean + delta * n / total
        m2 = var * count + batch_var * n + delta**2 * count * n / total
        with th.no_grad():
            self.mean.copy_(th.as_tensor(new_mean))
            self.var.copy_(th.as_tensor(m2 / total))
            self.count.fill_(total)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        env = obs[..., : self.env_dim]
        scale = th.sqrt(self.var + self.epsilon).to(obs.dtype)
        normed = th.clamp((env - self.mean.to(obs.dtype)) / scale, -self.clip, self.clip)
        return th.cat((normed, obs[..., self.env_dim :]), dim=-1)


class NormalizedFlattenExtractor(BaseFeaturesExtractor):
    """SB3's flatten extractor after an :class:`ObservationNormalizer` (shared, not copied).

    Args:
        observation_space: A flat ``Box``.
        normalizer: The normaliser every network of the model shares.
    """

    def __init__(self, observation_space: gym.spaces.Box, normalizer: ObservationNormalizer) -> None:
        super().__init__(observation_space, int(np.prod(observation_space.shape)))
        self.normalizer = normalizer

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return self.normalizer(th.flatten(observations, start_dim=1))


def find_normalizer(model) -> ObservationNormalizer | None:
    """The normaliser inside an SB3 model or an HRM learner's option model, if any."""
    policy = getattr(getattr(model, "option_model", model), "policy", None)
    if policy is None:
        return None
    return next((m for m in policy.modules() if isinstance(m, ObservationNormalizer)), None)


class ObsNormalizationCallback(BaseCallback):
    """Feeds each step's real observations into the model's :class:`ObservationNormalizer`."""

    def _on_training_start(self) -> None:
        self.normalizer = find_normalizer(self.model)

    def _on_step(self) -> bool:
        if self.normalizer is not None:
            self.normalizer.update(self.locals["new_obs"])
        return True


def normalizing_policy_kwargs(env_dim: int, clip: float) -> dict:
    """The SB3 ``policy_kwargs`` entries that put one shared normaliser in front of every network."""
    return {
        "features_extractor_class": NormalizedFlattenExtractor,
        "features_extractor_kwargs": {"normalizer": ObservationNormalizer(env_dim, clip)},
    }
