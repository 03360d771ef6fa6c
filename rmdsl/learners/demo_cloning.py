"""Behaviour cloning on a seeded run's demonstrations: at seeding, and kept up while it fine-tunes.

A run seeded from skills (:mod:`rmdsl.learners.skill_init`) starts with an
actor cloned on the composed policy's actions. The learner's own actor
updates can then unlearn the clone before the critics have caught up
(measured on the 1D point mass's task 3: solved at seeding, lost for
thousands of steps; ``README.md``). ``init_bc_keep_steps`` keeps the
clone's pull for a while:

- After seeding, each of the learner's gradient steps is followed by one
  Adam step of the same cloning loss (mean squared error between the
  actor's deterministic action and the demonstrated one, on a batch of
  :data:`BC_BATCH` demonstrated observations), for the first
  ``init_bc_keep_steps`` environment steps of training. Its step size
  falls linearly from :data:`BC_LEARNING_RATE` at the seeded step to 0 at
  the end of that window, so the learner's own objective has the actor to
  itself afterwards. This is an alternating form of TD3+BC's loss
  (Fujimoto & Gu, 2021), with a weight that fades instead of a fixed one,
  chosen so that the learner's update is not touched and every learner
  that can be seeded gets it alike.
- The demonstrations are kept in the run directory (:data:`DEMONSTRATIONS`,
  written atomically at seeding), so a resumed run keeps cloning. Its
  batches are drawn from a generator seeded by the demonstrations' size
  and the step, so a resumed run draws what an uninterrupted one would.
  Deliberate simplification: the cloning's Adam moments are not
  checkpointed; a resumed run starts them afresh, so its first cloning
  steps can be larger than an uninterrupted run's (fresh moments make every
  coordinate's step about the step size).
- The window counts from the seeded step, not from the first update: with
  ``learning_starts`` beyond the demonstrations, the part of the window
  before learning starts passes with no cloning (no update to follow).
"""

from __future__ import annotations

import io
import zipfile
import zlib
from pathlib import Path

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from rmdsl.errors import RmdslError
from rmdsl.fileio import write_bytes

__all__ = ["BC_BATCH", "BC_LEARNING_RATE", "DEMONSTRATIONS", "ActorCloner", "KeepCloning", "read_demonstrations",
           "write_demonstrations"]

#: Samples per behaviour-cloning step.
BC_BATCH = 256
#: Adam's step size for behaviour cloning: a regression onto fixed targets, not an RL update, so a
#: larger step than the learners' 3e-4 (on the point mass, 1000 steps bring the MSE to ~1e-5).
BC_LEARNING_RATE = 1e-3
#: The file of a seeded run's demonstrations (observations and scaled actions), read to keep cloning.
DEMONSTRATIONS = "demonstrations.npz"


def deterministic_actions(model, algo: str, obs: th.Tensor) -> th.Tensor:
    """The actor's deterministic action in the learner's scaled space ``[-1, 1]``, with gradients.

    SAC and TQC give the mean of their squashed Gaussian.
    """
    if algo in ("sac", "tqc"):
        return model.actor(obs, deterministic=True)
    return model.actor(obs)


class ActorCloner:
    """Adam steps that fit ``model``'s actor to demonstrated actions by mean squared error.

    Args:
        model: An SB3 learner with a torch actor (SAC, TQC, TD3, DDPG).
        algo: Its algorithm's name.
        observations: The demonstrated observations, shape ``(n, obs_dim)``.
        actions: The demonstrated actions in the learner's scaled space, shape ``(n, act_dim)``.
    """

    def __init__(self, model, algo: str, observations: np.ndarray, actions: np.ndarray) -> None:
        self.model, self.algo = model, algo
        self.obs = th.as_tensor(observations, dtype=th.float32, device=model.device)
        self.target = th.as_tensor(actions, dtype=th.float32, device=model.device)
        self.optimizer = th.optim.Adam(model.actor.parameters(), lr=BC_LEARNING_RATE)

    def step(self, draws: np.random.Generator, lr: float = BC_LEARNING_RATE) -> float:
        """One Adam step at step size ``lr`` on a batch drawn with ``draws``; the batch's loss before it."""
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        n = len(self.obs)
        idx = th.as_tensor(draws.integers(0, n, size=min(BC_BATCH, n)), device=self.model.device)
        loss = th.nn.functional.mse_loss(deterministic_actions(self.model, self.algo, self.obs[idx]), self.target[idx])
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
        return float(loss.item())


def write_demonstrations(run_path: str | Path, observations: np.ndarray, actions: np.ndarray) -> Path:
    """Writes :data:`DEMONSTRATIONS` in the run directory atomically."""
    buffer = io.BytesIO()
    np.savez(buffer, observations=np.asarray(observations, dtype=np.float32),
             actions=np.asarray(actions, dtype=np.float32))
    return write_bytes(Path(run_path) / DEMONSTRATIONS, buffer.getvalue())


def read_demonstrations(run_path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """The observations and actions of :data:`DEMONSTRATIONS`.

    Raises:
        RmdslError: The file is missing or damaged.
    """
    path = Path(run_path) / DEMONSTRATIONS
    try:
        with np.load(path) as data:
            observations, actions = data["observations"], data["actions"]
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise RmdslError(f"{path}: cannot read the run's demonstrations, which init_bc_keep_steps clones on "
                         f"({exc})") from None
    if observations.ndim != 2 or actions.ndim != 2 or len(observations) != len(actions) or not len(actions):
        raise RmdslError(f"{path}: damaged demonstrations (observations {observations.shape}, actions {actions.shape})")
    return observations, actions


class KeepCloning(BaseCallback):
    """After each of the learner's updates, its gradient steps' worth of cloning steps (module docstring).

    SB3's off-policy loop calls ``_on_rollout_end`` after each rollout, right
    before the update that follows it once learning has started; steps
    before ``learning_starts`` are skipped here, so a cloning step follows
    the previous update and precedes the next: they alternate.

    Args:
        cloner: The cloning steps' owner.
        start: The seeded step (the window's first step).
        window: ``init_bc_keep_steps``.
        gradient_steps: The learner's gradient steps per update.
    """

    def __init__(self, cloner: ActorCloner, start: int, window: int, gradient_steps: int) -> None:
        super().__init__()
        self.cloner, self.start, self.window, self.gradient_steps = cloner, start, window, gradient_steps
        self.steps_taken = 0
        self.last_loss: float | None = None

    def step_size(self, step: int) -> float:
        """The cloning's Adam step size at environment step ``step``: linear from ``BC_LEARNING_RATE`` to 0."""
        return BC_LEARNING_RATE * max(0.0, 1.0 - (step - self.start) / self.window)

    def _on_rollout_end(self) -> None:
        step = self.model.num_timesteps
        lr = self.step_size(step)
        if lr <= 0.0 or step <= self.model.learning_starts:
            return
        draws = np.random.default_rng([len(self.cloner.obs), step])
        for _ in range(self.gradient_steps):
            self.last_loss = self.cloner.step(draws, lr)
            self.steps_taken += 1

    def _on_step(self) -> bool:
        return True
