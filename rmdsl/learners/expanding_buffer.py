"""Replay storage of real transitions that expand into several experiences at sample time.

Both CRM (one experience per machine state) and HRM (one per option) learn
from every real step many times over. Following SB3's ``HerReplayBuffer``
pattern, :class:`ExpandingReplayBuffer` stores each real step once (the
environment observations without the one-hot part, the action, the
valuation id of the labels, the env reward terms, the environment's own
termination and the previous step's valuation id) and draws ``(step, choice)``
pairs uniformly from the explicit expansion when sampling; subclasses say
what a pair turns into.

With pruning, a choice is used for a step only when it is possible given the
previous step of the same episode (the original code's rule); rejection
sampling keeps the draw uniform over the valid pairs.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize


#: The arrays of SB3's ``ReplayBuffer`` that this storage replaces (tests pin the list).
DROPPED_ARRAYS = ("observations", "next_observations", "rewards", "dones", "timeouts")


def reachable_after(next_state: np.ndarray, sources: np.ndarray) -> np.ndarray:
    """Which states can follow a step, given its labels: the pruning rule of CRM and HRM.

    Args:
        next_state: ``int [num_states, num_valuations]``, the machine's
            transition table (``-1`` where a valuation is impossible).
        sources: The states the step may have started from.

    Returns:
        ``bool [num_valuations, num_states]``: ``[v, k]`` is true when ``k =
        δ(u, v)`` for some ``u`` in ``sources``.
    """
    nxt = np.asarray(next_state)[np.asarray(sources, dtype=np.int64)]  # [S, V]
    reach = np.zeros((nxt.shape[1], next_state.shape[0]), dtype=bool)
    ok = nxt >= 0
    valuations = np.broadcast_to(np.arange(nxt.shape[1]), nxt.shape)
    reach[valuations[ok], nxt[ok]] = True
    return reach


class ExpandingReplayBuffer(ReplayBuffer):
    """Stores real transitions once; subclasses expand them when sampling.

    The constructor is SB3's replay-buffer interface plus ``machine`` and
    ``prune`` (what ``replay_buffer_kwargs`` passes). The machine says how
    steps expand, through four attributes: ``onehot_width`` (width of the
    one-hot tail of the observations), ``num_choices`` (experiences per step
    before pruning), ``num_terms`` (env reward terms stored per step) and
    ``valid_after`` (``bool [num_valuations, num_choices]``: choice ``j`` is
    possible after a step whose labels had valuation id ``v``).

    Args:
        buffer_size: Number of real transitions kept.
        observation_space: Flat ``Box`` observations ``env obs ⊕ one-hot``.
        action_space: The action space.
        device: Torch device.
        n_envs: Number of parallel envs.
        machine: The expansion (the subclass's :attr:`MACHINE`).
        prune: Use ``valid_after`` when sampling (default: the subclass's
            :attr:`PRUNE`, the original code's choice).
        optimize_memory_usage: Not supported (must be ``False``).
        handle_timeout_termination: Accepted for SB3 compatibility;
            truncation is never termination here in any case.
    """

    #: The name of the machine class a subclass expands with (for error messages).
    MACHINE = "a machine"
    #: Whether a subclass prunes by default.
    PRUNE = False

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        machine: Any = None,
        prune: bool | None = None,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
    ) -> None:
        if machine is None:
            raise ValueError(f"{type(self).__name__} needs replay_buffer_kwargs={{'machine': {self.MACHINE}(...)}}")
        onehot_width = machine.onehot_width
        name = type(self).__name__
        if optimize_memory_usage:
            raise ValueError(f"{name} does not support optimize_memory_usage")
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
            raise ValueError(f"{name} needs flat Box observations (obs_mode='flat')")
        # ReplayBuffer's own constructor runs (so every attribute a later SB3
        # adds is set), but for one row: its full-size arrays are what this
        # class replaces. The arrays it made are then dropped (DROPPED_ARRAYS),
        # so that code reading them fails loudly instead of reading a stale row.
        super().__init__(
            n_envs, observation_space, action_space, device, n_envs=n_envs,
            optimize_memory_usage=False, handle_timeout_termination=handle_timeout_termination,
        )
        for name in DROPPED_ARRAYS:
            delattr(self, name)
        self.buffer_size = max(buffer_size // n_envs, 1)
        self.machine = machine
        self.prune = self.PRUNE if prune is None else bool(prune)
        self.num_choices = int(machine.num_choices)
        self.num_terms = int(machine.num_terms)
        self.valid_after = np.asarray(machine.valid_after, dtype=bool)
        self.env_dim = observation_space.shape[0] - onehot_width
        if self.env_dim <= 0:
            raise ValueError("observation has no room for its one-hot part")
        dtype = observation_space.dtype
        shape = (self.buffer_size, self.n_envs)
        self.env_obs = np.zeros((*shape, self.env_dim), dtype=dtype)
        self.next_env_obs = np.zeros((*shape, self.env_dim), dtype=dtype)
        self.actions = np.zeros((*shape, self.action_dim), dtype=self._maybe_cast_dtype(action_space.dtype))
        self.valuations = np.zeros(shape, dtype=np.int32)
        self.prev_valuations = np.full(shape, -1, dtype=np.int32)
        self.terms = np.zeros((*shape, self.num_terms), dtype=np.float32)
        self.env_terminated = np.zeros(shape, dtype=bool)
        self._prev_vid = np.full(self.n_envs, -1, dtype=np.int32)
        self._eye = np.eye(onehot_width, dtype=dtype)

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
        self.env_obs[self.pos] = np.asarray(obs).reshape(self.n_envs, -1)[:, :d]
        self.next_env_obs[self.pos] = np.asarray(next_obs).reshape(self.n_envs, -1)[:, :d]
        self.actions[self.pos] = np.asarray(action).reshape((self.n_envs, self.action_dim))
        vids = np.fromiter((info["rm_valuation"] for info in infos), dtype=np.int32, count=self.n_envs)
        self.valuations[self.pos] = vids
        self.prev_valuations[self.pos] = self._prev_vid
        if self.num_terms:
            self.terms[self.pos] = np.asarray([info["rm_terms"] for info in infos], dtype=np.float32)
        self.env_terminated[self.pos] = [bool(info.get("rm_env_terminated", False)) for info in infos]
        # The next step of an env continues its episode unless this one ended it.
        self._prev_vid = np.where(np.asarray(done, dtype=bool).reshape(self.n_envs), -1, vids).astype(np.int32)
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
    def valid_pairs_mask(self, t: np.ndarray, e: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Whether choice ``j`` is possible for stored step ``(t, e)``."""
        if not self.prune:
            return np.ones(len(t), dtype=bool)
        prev = self.prev_valuations[t, e]
        return (prev < 0) | self.valid_after[np.maximum(prev, 0), j]

    def _pairs(self, batch_size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Draws ``batch_size`` (time, env, choice) triples uniformly from the valid expansion."""
        upper = self.buffer_size if self.full else self.pos
        if upper == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        k = self.num_choices
        if not self.prune:
            return (
                np.random.randint(0, upper, size=batch_size),
                np.random.randint(0, self.n_envs, size=batch_size),
                np.random.randint(0, k, size=batch_size),
            )
        ts, es, js = [], [], []
        need = batch_size
        for _ in range(10_000):
            if need <= 0:
                break
            m = max(2 * need, 64)
            t = np.random.randint(0, upper, size=m)
            e = np.random.randint(0, self.n_envs, size=m)
            j = np.random.randint(0, k, size=m)
            ok = self.valid_pairs_mask(t, e, j)
            ts.append(t[ok][:need])
            es.append(e[ok][:need])
            js.append(j[ok][:need])
            need -= len(ts[-1])
        if need > 0:
            raise RuntimeError("no stored transition is valid for any choice")
        return np.concatenate(ts), np.concatenate(es), np.concatenate(js)

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> ReplayBufferSamples:
        t, e, j = self._pairs(batch_size)
        return self.expand(t, e, j, env)

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> ReplayBufferSamples:
        # SB3's base sample() calls this with time indices; give each a valid choice.
        e = np.random.randint(0, self.n_envs, size=len(batch_inds))
        j = np.random.randint(0, self.num_choices, size=len(batch_inds))
        for _ in range(1000):
            bad = ~self.valid_pairs_mask(batch_inds, e, j)
            if not bad.any():
                break
            j[bad] = np.random.randint(0, self.num_choices, size=int(bad.sum()))
        return self.expand(batch_inds, e, j, env)

    def _gather(self, t: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The env observations, next env observations and actions of stored steps ``(t, e)``, each gathered once.

        ``np.take`` on the flattened (time, env) axis costs about half of
        two-index fancy indexing, and the arrays are fresh copies, which
        :meth:`_samples` relies on.
        """
        flat = t * self.n_envs + e
        return (
            np.take(self.env_obs.reshape(-1, self.env_dim), flat, axis=0),
            np.take(self.next_env_obs.reshape(-1, self.env_dim), flat, axis=0),
            np.take(self.actions.reshape(-1, self.action_dim), flat, axis=0),
        )

    def _samples(self, obs, actions, next_obs, dones, rewards, env: VecNormalize | None) -> ReplayBufferSamples:
        # Every array here is fresh (gathered, concatenated or computed for this batch), so the
        # tensors may share its memory: SB3's to_torch would copy each once more.
        data = (
            self._normalize_obs(obs, env),
            actions,
            self._normalize_obs(next_obs, env),
            dones.astype(np.float32).reshape(-1, 1),
            self._normalize_reward(rewards.astype(np.float32).reshape(-1, 1), env),
        )
        return ReplayBufferSamples(*(self.to_torch(x, copy=False) for x in data))

    def expand(self, t: np.ndarray, e: np.ndarray, j: np.ndarray, env: VecNormalize | None = None) -> ReplayBufferSamples:
        """The experiences of stored steps ``(t, e)`` for choice indices ``j`` (subclasses)."""
        raise NotImplementedError
