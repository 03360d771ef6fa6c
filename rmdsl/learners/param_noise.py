"""Adaptive parameter-space noise for deterministic actors (Plappert et al., 2018).

Exploration by perturbing the actor's *weights* instead of its actions: a
copy of the actor with Gaussian noise of standard deviation ``σ`` added to
every parameter acts in the environment; the copy is redrawn at the start of
every episode, so the behaviour is consistent within an episode. ``σ`` is
adapted so that the perturbation moves actions by about
``desired_action_stddev``: on a batch of observations, the distance

    d = sqrt(mean((μ(s) − μ̃(s))²))

between the actor ``μ`` and a freshly perturbed copy ``μ̃`` is measured, and
``σ`` is divided by ``adoption_coefficient`` when ``d`` exceeds the target,
multiplied by it otherwise. This is OpenAI baselines' ``AdaptiveParamNoiseSpec``
as the original reward-machine code used it (initial and desired stddev 0.2,
coefficient 1.01, adapted every 50 updates); the perturbed copies here are
plain ``torch`` modules, so the technique works with any SB3 actor.

Deliberate deviation: baselines skips LayerNorm parameters when perturbing;
SB3's actors have no LayerNorm, so every parameter is perturbed (the
original's log shows the same for its networks: all weights and biases).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import torch as th


@dataclass
class AdaptiveParamNoise:
    """The adaptive standard deviation of the weight perturbation.

    Attributes:
        initial_stddev: ``σ`` before the first adaptation.
        desired_action_stddev: The target action-space distance.
        adoption_coefficient: Factor by which ``σ`` moves per adaptation (> 1).
        current_stddev: ``σ`` now (saved with the model).
    """

    initial_stddev: float = 0.2
    desired_action_stddev: float = 0.2
    adoption_coefficient: float = 1.01
    current_stddev: float | None = None

    def __post_init__(self) -> None:
        for name in ("initial_stddev", "desired_action_stddev"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if not (math.isfinite(self.adoption_coefficient) and self.adoption_coefficient > 1):
            raise ValueError(f"adoption_coefficient must be > 1, got {self.adoption_coefficient!r}")
        if self.current_stddev is None:
            self.current_stddev = self.initial_stddev

    def adapt(self, distance: float) -> None:
        """Moves ``σ`` towards the value whose perturbation gives ``desired_action_stddev``."""
        if distance > self.desired_action_stddev:
            self.current_stddev /= self.adoption_coefficient
        else:
            self.current_stddev *= self.adoption_coefficient


def perturb_into(target: th.nn.Module, source: th.nn.Module, stddev: float, generator: th.Generator | None = None) -> None:
    """Sets ``target``'s parameters to ``source``'s plus N(0, stddev²) noise (same architecture)."""
    with th.no_grad():
        for t, s in zip(target.parameters(), source.parameters(), strict=True):
            noise = th.randn(s.shape, generator=generator, device=s.device, dtype=s.dtype) if generator else th.randn_like(s)
            t.copy_(s + stddev * noise)


def perturbed_copy(module: th.nn.Module) -> th.nn.Module:
    """A detached copy of ``module`` for perturbation (no gradients, eval mode)."""
    clone = copy.deepcopy(module)
    for p in clone.parameters():
        p.requires_grad_(False)
    clone.eval()
    return clone


def action_distance(actor: th.nn.Module, perturbed: th.nn.Module, observations: th.Tensor) -> float:
    """``sqrt(mean((actor(s) − perturbed(s))²))`` over a batch (in the actor's output space)."""
    with th.no_grad():
        return float(th.sqrt(th.mean(th.square(actor(observations) - perturbed(observations)))))
