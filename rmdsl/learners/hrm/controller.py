"""HRM's controller: a small DQN over SMDP transitions that picks the option to run.

A Q-network over the wrapped observation (``env_obs ⊕ one_hot(machine
state)``) with one output per option, a target network, Adam, ε-greedy acting
and a replay of option-level transitions ``(s, o, R, s', done, k)`` with ``R
= Σ_{i<k} γ^i r_i`` and the target ``R + γ^k (1 - done) max_{o' valid in s'}
Q'(s', o')``. Options not leaving the current machine state are masked out
both when acting and in the target's max.

Deliberate difference from the original code: the plain (not double) DQN
target with a hard target-network copy; the TD loss is the Huber loss with
gradient-norm clipping at 10, as in the original.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch as th

__all__ = ["Controller", "SMDPReplay", "mlp"]

def mlp(in_dim: int, out_dim: int, net_arch: Sequence[int], activation: type[th.nn.Module]) -> th.nn.Sequential:
    """A fully connected network: ``net_arch`` hidden layers with ``activation``, linear output."""
    layers: list[th.nn.Module] = []
    last = in_dim
    for width in net_arch:
        layers += [th.nn.Linear(last, int(width)), activation()]
        last = int(width)
    layers.append(th.nn.Linear(last, out_dim))
    return th.nn.Sequential(*layers)


class SMDPReplay:
    """A ring buffer of option-level transitions ``(s, o, R, s', done, γ^k, u')``."""

    def __init__(self, size: int, obs_dim: int) -> None:
        self.size = int(size)
        self.obs = np.zeros((self.size, obs_dim), dtype=np.float32)
        self.next_obs = np.zeros((self.size, obs_dim), dtype=np.float32)
        self.option = np.zeros(self.size, dtype=np.int64)
        self.reward = np.zeros(self.size, dtype=np.float32)
        self.done = np.zeros(self.size, dtype=np.float32)
        self.discount = np.zeros(self.size, dtype=np.float32)
        self.next_state = np.zeros(self.size, dtype=np.int64)
        self.pos = 0
        self.full = False

    def __len__(self) -> int:
        return self.size if self.full else self.pos

    def add(self, obs, option: int, reward: float, next_obs, done: bool, discount: float, next_state: int) -> None:
        """Stores one option-level transition."""
        i = self.pos
        self.obs[i] = obs
        self.option[i] = option
        self.reward[i] = reward
        self.next_obs[i] = next_obs
        self.done[i] = float(done)
        self.discount[i] = discount
        self.next_state[i] = next_state
        self.pos = (i + 1) % self.size
        self.full = self.full or self.pos == 0

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """A uniform batch (with replacement)."""
        idx = rng.integers(0, len(self), size=batch_size)
        return {
            "obs": self.obs[idx],
            "option": self.option[idx],
            "reward": self.reward[idx],
            "next_obs": self.next_obs[idx],
            "done": self.done[idx],
            "discount": self.discount[idx],
            "next_state": self.next_state[idx],
        }


class Controller:
    """The high-level DQN: Q-values of the options over the wrapped observation.

    Args:
        obs_dim: Size of the wrapped observation (``env_obs ⊕ one_hot(u)``).
        in_state: ``bool [num_states, num_options]``: the options valid in each state.
        net_arch: Hidden layer widths.
        activation: Hidden activation.
        lr: Adam learning rate.
        batch_size: Batch size of an update.
        exploration: ε of ε-greedy acting.
        buffer_size: SMDP transitions kept.
        learning_starts: SMDP transitions collected before the first update.
        target_update_interval: SMDP transitions between target-network copies.
        device: Torch device.
        seed: Seed of the ε-greedy and replay-sampling generator.
    """

    def __init__(
        self,
        obs_dim: int,
        in_state: np.ndarray,
        net_arch: Sequence[int],
        activation: type[th.nn.Module],
        lr: float,
        batch_size: int,
        exploration: float,
        buffer_size: int,
        learning_starts: int,
        target_update_interval: int,
        device: th.device,
        seed: int | None = None,
    ) -> None:
        self.in_state = np.asarray(in_state, dtype=bool)
        self.num_options = self.in_state.shape[1]
        self.device = device
        self.q = mlp(obs_dim, self.num_options, net_arch, activation).to(device)
        self.q_target = mlp(obs_dim, self.num_options, net_arch, activation).to(device)
        self.q_target.load_state_dict(self.q.state_dict())
        self.q_target.requires_grad_(False)
        self.optimizer = th.optim.Adam(self.q.parameters(), lr=lr)
        self.batch_size = int(batch_size)
        self.exploration = float(exploration)
        self.learning_starts = int(learning_starts)
        self.target_update_interval = max(int(target_update_interval), 1)
        self.replay = SMDPReplay(buffer_size, obs_dim)
        self.rng = np.random.default_rng(seed)
        self.steps = 0  # SMDP transitions seen
        self.n_updates = 0
        self._mask_t = th.as_tensor(self.in_state, device=device)

    def valid(self, state: int) -> np.ndarray:
        """Ids of the options valid in machine state ``state``.

        Every non-terminal state has one (dead ends get their self-loop, see
        :func:`hrm_options`); for a terminal state, where no action is ever
        taken, all options are returned so that :meth:`act` stays total.
        """
        ids = np.flatnonzero(self.in_state[state])
        return ids if len(ids) else np.arange(self.num_options)

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """Q-values ``[num_options]`` of one wrapped observation."""
        with th.no_grad():
            x = th.as_tensor(np.asarray(obs, dtype=np.float32), device=self.device).reshape(1, -1)
            return self.q(x)[0].cpu().numpy()

    def act(self, obs: np.ndarray, state: int, explore: bool) -> int:
        """An option valid in ``state``: ε-greedy when exploring, else greedy."""
        valid = self.valid(state)
        if explore and self.rng.random() < self.exploration:
            return int(self.rng.choice(valid))
        q = self.q_values(obs)
        return int(valid[np.argmax(q[valid])])

    def add(self, obs, option: int, reward: float, next_obs, done: bool, discount: float, next_state: int) -> None:
        """Stores an SMDP transition and counts it."""
        self.replay.add(obs, option, reward, next_obs, done, discount, next_state)
        self.steps += 1

    def target(self, batch: dict[str, np.ndarray]) -> th.Tensor:
        """``R + γ^k (1 - done) max_{o' valid in s'} Q'(s', o')`` of a batch."""
        next_obs = th.as_tensor(batch["next_obs"], device=self.device)
        with th.no_grad():
            q_next = self.q_target(next_obs)
            mask = self._mask_t[th.as_tensor(batch["next_state"], device=self.device)]
            best = q_next.masked_fill(~mask, -th.inf).max(dim=1).values
            best = th.where(mask.any(dim=1), best, th.zeros_like(best))
            reward = th.as_tensor(batch["reward"], device=self.device)
            discount = th.as_tensor(batch["discount"], device=self.device)
            done = th.as_tensor(batch["done"], device=self.device)
            return reward + discount * (1.0 - done) * best

    def train_step(self) -> float | None:
        """One update after ``learning_starts`` SMDP transitions; returns the loss (or ``None``)."""
        if self.steps <= self.learning_starts or len(self.replay) == 0:
            return None
        batch = self.replay.sample(self.batch_size, self.rng)
        target = self.target(batch)
        obs = th.as_tensor(batch["obs"], device=self.device)
        option = th.as_tensor(batch["option"], device=self.device)
        q = self.q(obs).gather(1, option.reshape(-1, 1)).squeeze(1)
        loss = th.nn.functional.smooth_l1_loss(q, target)
        self.optimizer.zero_grad()
        loss.backward()
        th.nn.utils.clip_grad_norm_(self.q.parameters(), 10.0)
        self.optimizer.step()
        self.n_updates += 1
        if self.steps % self.target_update_interval == 0:
            self.q_target.load_state_dict(self.q.state_dict())
        return float(loss.item())

    def state_dict(self) -> dict[str, Any]:
        """Networks, optimizer and counters."""
        return {
            "q": self.q.state_dict(),
            "q_target": self.q_target.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "steps": self.steps,
            "n_updates": self.n_updates,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Inverse of :meth:`state_dict`."""
        self.q.load_state_dict(state["q"])
        self.q_target.load_state_dict(state["q_target"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.steps = int(state["steps"])
        self.n_updates = int(state["n_updates"])
