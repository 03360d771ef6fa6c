"""Counterfactual experiences for reward machines (CRM) as an SB3 replay buffer.

Every real step ``(s, a, s', labels)`` stands for one experience per machine
state ``ū``: ``(s⊕ū, a, r̄, s'⊕ū', done̅)`` with ``ū' = δ(ū, labels)``, ``r̄`` the
machine's reward for that transition and ``done̅`` true when ``ū'`` is terminal
or the environment itself terminated. Following SB3's ``HerReplayBuffer``
pattern, each real transition is stored once (environment observations, the
valuation id and the env reward terms) and the expansion to ``(transition, ū)``
pairs happens when sampling, with the machine's numpy tables. Memory therefore
stays at one transition per real step instead of ``|U|``, and SAC/TD3/DDPG/DQN
use it without a forked training loop.

Sampling is uniform over the explicit expansion: a batch is the same
distribution as drawing from a buffer that holds every counterfactual
experience, as the original CRM code does. With ``prune=True`` (the original
code's option) ``ū`` is only used when it is reachable given the previous step
of the same episode, i.e. ``ū ∈ δ(U, labels_{t-1})``.

Time-limit truncation never counts as done: only machine termination and the
environment's own termination (``info["rm_env_terminated"]``) do.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

from rmdsl.automaton.tables import MachineTables


class CounterfactualMachine:
    """The parts of a machine CRM needs, as picklable numpy arrays.

    Args:
        tables: The machine's tables.
        potentials: Optional shaping potentials ``Φ[u]`` (``Φ`` of terminal
            states must be 0); adds ``γΦ(ū') − Φ(ū)`` to rewards.
        gamma: Discount used by the shaping term.
    """

    def __init__(self, tables: MachineTables, potentials: np.ndarray | None = None, gamma: float = 0.99) -> None:
        self.next_state = tables.next_state
        self.reward_constant = tables.reward_constant
        self.reward_coef = tables.reward_coef
        self.terminal = tables.terminal
        self.num_states = tables.num_states
        self.num_terms = len(tables.reward_terms)
        self.states = np.flatnonzero(~tables.terminal)  # the ū of the expansion
        self.potentials = None if potentials is None else np.asarray(potentials, dtype=np.float64)
        self.gamma = float(gamma)
        # reachable_after[v, k]: non-terminal state k can follow some state on valuation v.
        reach = np.zeros((self.next_state.shape[1], self.num_states), dtype=bool)
        nxt = self.next_state[self.states]  # [K, V]
        for v in range(nxt.shape[1]):
            targets = nxt[:, v]
            reach[v, targets[targets >= 0]] = True
        self.reachable_after = reach[:, self.states]

    def step(self, u: np.ndarray, vid: np.ndarray, terms: np.ndarray, env_terminated: np.ndarray):
        """Counterfactual next states, rewards and dones for a batch."""
        u2 = self.next_state[u, vid]
        if (u2 < 0).any():
            raise ValueError("a stored valuation is impossible under the machine's domain constraints")
        r = self.reward_constant[u, vid].copy()
        for k in range(self.num_terms):
            r += self.reward_coef[k, u, vid] * terms[:, k]
        done = self.terminal[u2] | env_terminated
        if self.potentials is not None:
            # The terminal potential (0) applies when the env itself ended, as in the original code.
            after = np.where(env_terminated, 0.0, self.potentials[u2])
            r = r + self.gamma * after - self.potentials[u]
        return u2, r, done


class CRMReplayBuffer(ReplayBuffer):
    """Replay buffer that expands each real transition to every machine state.

    Observations must be flat ``Box`` observations whose last ``num_states``
    entries are the one-hot machine state (as :class:`RewardMachineEnv`
    produces); infos must carry ``rm_valuation``, ``rm_terms`` and
    ``rm_env_terminated``.

    Args:
        buffer_size: Number of real transitions kept.
        observation_space: The wrapped observation space.
        action_space: The action space.
        device: Torch device.
        n_envs: Number of parallel envs.
        machine: The :class:`CounterfactualMachine`.
        prune: Skip ``ū`` that are unreachable given the previous step.
        optimize_memory_usage: Not supported (must be ``False``).
        handle_timeout_termination: Accepted for SB3 compatibility; truncation
            is never termination here in any case.
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        machine: CounterfactualMachine | None = None,
        prune: bool = False,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
    ) -> None:
        if machine is None:
            raise ValueError("CRMReplayBuffer needs replay_buffer_kwargs={'machine': CounterfactualMachine(...)}")
        if optimize_memory_usage:
            raise ValueError("CRMReplayBuffer does not support optimize_memory_usage")
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
            raise ValueError("CRMReplayBuffer needs flat Box observations (obs_mode='flat')")
        # Skip ReplayBuffer.__init__: it would allocate full observation arrays.
        super(ReplayBuffer, self).__init__(buffer_size, observation_space, action_space, device, n_envs=n_envs)
        self.buffer_size = max(buffer_size // n_envs, 1)
        self.optimize_memory_usage = False
        self.handle_timeout_termination = handle_timeout_termination
        self.machine = machine
        self.prune = prune
        n = machine.num_states
        self.env_dim = observation_space.shape[0] - n
        if self.env_dim <= 0:
            raise ValueError("observation has no room for the one-hot machine state")
        dtype = observation_space.dtype
        shape = (self.buffer_size, self.n_envs)
        self.env_obs = np.zeros((*shape, self.env_dim), dtype=dtype)
        self.next_env_obs = np.zeros((*shape, self.env_dim), dtype=dtype)
        self.actions = np.zeros((*shape, self.action_dim), dtype=self._maybe_cast_dtype(action_space.dtype))
        self.valuations = np.zeros(shape, dtype=np.int32)
        self.prev_valuations = np.full(shape, -1, dtype=np.int32)
        self.terms = np.zeros((*shape, machine.num_terms), dtype=np.float32)
        self.env_terminated = np.zeros(shape, dtype=bool)
        self._prev_vid = np.full(self.n_envs, -1, dtype=np.int32)
        self._eye = np.eye(n, dtype=dtype)

    # -- storage ------------------------------------------------------------
    @property
    def nbytes(self) -> int:
        """Bytes held by the stored transitions."""
        arrays = (self.env_obs, self.next_env_obs, self.actions, self.valuations, self.prev_valuations, self.terms, self.env_terminated)
        return sum(a.nbytes for a in arrays)

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        d = self.env_dim
        self.env_obs[self.pos] = np.asarray(obs)[:, :d]
        self.next_env_obs[self.pos] = np.asarray(next_obs)[:, :d]
        self.actions[self.pos] = np.asarray(action).reshape((self.n_envs, self.action_dim))
        vids = np.fromiter((info["rm_valuation"] for info in infos), dtype=np.int32, count=self.n_envs)
        self.valuations[self.pos] = vids
        self.prev_valuations[self.pos] = self._prev_vid
        if self.machine.num_terms:
            self.terms[self.pos] = np.asarray([info["rm_terms"] for info in infos], dtype=np.float32)
        self.env_terminated[self.pos] = [bool(info.get("rm_env_terminated", False)) for info in infos]
        # The next step of an env continues its episode unless this one ended it.
        self._prev_vid = np.where(np.asarray(done, dtype=bool), -1, vids).astype(np.int32)
        self.pos += 1
        if self.pos == self.buffer_size:
            self.full = True
            self.pos = 0

    def reset(self) -> None:
        super().reset()
        self.reset_episode_links()

    def reset_episode_links(self) -> None:
        """Marks the next stored step of every env as an episode start (after a resume)."""
        self._prev_vid = np.full(self.n_envs, -1, dtype=np.int32)

    # -- sampling -----------------------------------------------------------
    def _pairs(self, batch_size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Draws ``batch_size`` (time, env, ū-index) triples uniformly from the expansion."""
        upper = self.buffer_size if self.full else self.pos
        k = len(self.machine.states)
        if not self.prune:
            t = np.random.randint(0, upper, size=batch_size)
            e = np.random.randint(0, self.n_envs, size=batch_size)
            j = np.random.randint(0, k, size=batch_size)
            return t, e, j
        # Rejection sampling keeps the draw uniform over the valid pairs.
        ts, es, js = [], [], []
        need = batch_size
        while need > 0:
            m = max(2 * need, 64)
            t = np.random.randint(0, upper, size=m)
            e = np.random.randint(0, self.n_envs, size=m)
            j = np.random.randint(0, k, size=m)
            prev = self.prev_valuations[t, e]
            ok = (prev < 0) | self.machine.reachable_after[np.maximum(prev, 0), j]
            ts.append(t[ok][:need])
            es.append(e[ok][:need])
            js.append(j[ok][:need])
            need -= len(ts[-1])
        return np.concatenate(ts), np.concatenate(es), np.concatenate(js)

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> ReplayBufferSamples:
        t, e, j = self._pairs(batch_size)
        return self._expand(t, e, self.machine.states[j], env)

    def _expand(self, t: np.ndarray, e: np.ndarray, u: np.ndarray, env: VecNormalize | None = None) -> ReplayBufferSamples:
        """The counterfactual experiences of stored transitions ``(t, e)`` for machine states ``u``."""
        vid = self.valuations[t, e]
        u2, r, done = self.machine.step(u, vid, self.terms[t, e].astype(np.float64), self.env_terminated[t, e])
        obs = np.concatenate((self.env_obs[t, e], self._eye[u]), axis=1)
        next_obs = np.concatenate((self.next_env_obs[t, e], self._eye[u2]), axis=1)
        data = (
            self._normalize_obs(obs, env),
            self.actions[t, e],
            self._normalize_obs(next_obs, env),
            done.astype(np.float32).reshape(-1, 1),
            self._normalize_reward(r.astype(np.float32).reshape(-1, 1), env),
        )
        return ReplayBufferSamples(*tuple(map(self.to_torch, data)))

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> ReplayBufferSamples:
        # SB3's base sample() calls this with time indices; expand them uniformly.
        e = np.random.randint(0, self.n_envs, size=len(batch_inds))
        j = np.random.randint(0, len(self.machine.states), size=len(batch_inds))
        return self._expand(batch_inds, e, self.machine.states[j], env)
