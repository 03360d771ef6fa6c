"""PPO with counterfactual experiences for reward machines (PPO-CRM).

CRM's idea, that one real step ``(s, a, s', labels)`` is also an experience
for every other machine state, carries over to on-policy learning by
relabelling whole trajectories instead of single transitions.

Construction. After each real rollout of ``n_steps × n_envs`` steps,
:class:`CRMPPO` builds one counterfactual copy of it per chosen non-terminal
machine state ``ū`` (all of them, or ``max_counterfactuals`` drawn uniformly
without replacement for each rollout):

* the environment part of every observation, the actions and the episode
  boundaries of the real rollout are kept;
* the machine states are recomputed with the machine's tables, starting from
  ``ū`` at the first step of the rollout and at every real episode start:
  ``u_0 = ū``, ``u_{t+1} = δ(u_t, labels_t)``;
* rewards and terminations come from
  :meth:`CounterfactualMachine.step` (shaping included when the machine has
  potentials). When the copy's machine reaches a terminal state (or the
  environment itself terminates), the copy's episode ends there and the copy
  restarts in ``ū`` at the next step, which is marked as an episode start, so
  every copy stays aligned step by step with the real rollout;
* when the *real* episode ends but the copy's does not (time-limit
  truncation, or the real machine reaching a terminal state the copy has not
  reached), the copy is cut off like SB3 cuts a truncated episode: its reward
  gets ``γ·V(s_final ⊕ onehot(u_{t+1}))`` added, with ``s_final`` the
  environment's last observation (``terminal_observation``), and the step
  counts as an episode boundary, never as a termination;
* observations are ``env obs ⊕ onehot(u_t)``, the wrapper's layout; values and
  log-probabilities are recomputed for them with
  ``policy.evaluate_actions`` (one batch per copy, without gradients).

The real rollout is kept as well, as the first ``n_envs`` columns of the
buffer; its rewards are recomputed with the same machine so that all columns
agree on shaping (without potentials they equal the environment's rewards).
The real trajectory is not deduplicated against the copies: the copy of the
state the real machine was in covers the same steps only until the first
episode start of the rollout and in general differs from it afterwards, so
keeping both is the simple, always-correct choice (the real data just weighs
a little more). The buffer has ``n_envs × (1 + K)`` columns, column
``k·n_envs + e`` holding copy ``k`` (0: the real rollout) of env ``e``; GAE is
computed over it with each column's own last values and dones, and PPO's
``train()`` runs on it unchanged, ``batch_size`` being the minibatch size over
the augmented buffer.

Cost. The machine states of all copies come from one pass over the rollout
(vectorised over copies and envs), rewards from one batched table lookup,
and the policy is evaluated once per copy: linear in the number of copies.

Caveat. The actions were drawn from ``π(·|s, u_real)``, not from
``π(·|s, ū)``. The stored "old" log-probabilities are those of the copy's own
observations, so PPO's ratio ``π_θ(a|s,ū) / π_old(a|s,ū)`` starts at 1 and is
clipped as usual, but the data are not on-policy for ``ū``: the correct
importance weight would be ``π(a|s,ū) / π_old(a|s,u_real)``, and the copies'
advantages are estimated along trajectories the ``ū``-policy would not have
produced. The surrogate objective is therefore only an approximation for the
counterfactual columns, which is why the study found PPO-CRM weak compared
with the off-policy CRM learners (:class:`~rmdsl.learners.crm_buffer.CRMReplayBuffer`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import DictRolloutBuffer, RolloutBuffer
from stable_baselines3.common.utils import obs_as_tensor
from stable_baselines3.common.vec_env import VecEnv

from rmdsl.errors import RmdslError
from rmdsl.learners.crm_buffer import CounterfactualMachine

__all__ = ["CRMPPO", "CounterfactualRollout", "counterfactual_copies", "relabel"]


@dataclass
class CounterfactualRollout:
    """The relabelled copies of one rollout (arrays ``[n_steps, K, n_envs]``).

    Attributes:
        states: The ``ū`` of each copy, ``[K]``.
        u: Machine state at each step.
        next_u: ``δ(u, labels)``: the machine state after each step.
        rewards: Machine rewards (shaping included), without any bootstrap.
        dones: The copy's episode terminates: its machine reached a terminal
            state or the environment itself terminated (never truncation).
        episode_starts: The copy starts an episode here (in ``ū``).
        bootstrap: The real episode ended here but the copy's did not: the
            copy is cut off and its reward bootstrapped.
    """

    states: np.ndarray
    u: np.ndarray
    next_u: np.ndarray
    rewards: np.ndarray
    dones: np.ndarray
    episode_starts: np.ndarray
    bootstrap: np.ndarray


def relabel(
    machine: CounterfactualMachine,
    states: np.ndarray,
    vid: np.ndarray,
    terms: np.ndarray,
    env_terminated: np.ndarray,
    real_dones: np.ndarray,
) -> CounterfactualRollout:
    """Machine states, rewards and dones of copies of a recorded rollout.

    Args:
        machine: The machine's tables.
        states: The start state ``ū`` of each copy, ``[K]``.
        vid: Valuation ids of the steps, ``[T, E]``.
        terms: Env reward terms, ``[T, E, machine.num_terms]``.
        env_terminated: The environment itself terminated, ``[T, E]``.
        real_dones: The real episode ended (any reason), ``[T, E]``.

    Returns:
        The copies; each starts in its ``ū`` at step 0, at every real episode
        start and after each of its own terminations.
    """
    states = np.asarray(states, dtype=np.int64)
    n_steps, n_envs = vid.shape
    k = len(states)
    shape = (n_steps, k, n_envs)
    start = np.broadcast_to(states[:, None], (k, n_envs))
    u_all = np.empty(shape, dtype=np.int64)
    starts = np.empty(shape, dtype=bool)
    next_state, terminal = machine.next_state, machine.terminal
    u = start.copy()
    restart = np.ones((k, n_envs), dtype=bool)
    # The only sequential part: the state recurrence, vectorised over copies and envs.
    for t in range(n_steps):
        u = np.where(restart, start, u)
        u_all[t] = u
        starts[t] = restart
        u = next_state[u, vid[t]]
        restart = terminal[u] | env_terminated[t] | real_dones[t]
    flat_vid = np.broadcast_to(vid[:, None, :], shape).reshape(-1)
    n_terms = terms.shape[-1]
    flat_terms = np.broadcast_to(terms[:, None, :, :], (*shape, n_terms)).reshape(int(np.prod(shape)), n_terms)
    flat_env_term = np.broadcast_to(env_terminated[:, None, :], shape).reshape(-1)
    u2, r, done = machine.step(u_all.reshape(-1), flat_vid, flat_terms.astype(np.float64), flat_env_term)
    u2, r, done = u2.reshape(shape), r.reshape(shape), done.reshape(shape)
    bootstrap = real_dones[:, None, :] & ~done
    return CounterfactualRollout(states, u_all, u2, r, done, starts, bootstrap)


class _StepRecord:
    """What CRM needs from the infos of each step of a rollout (``[T, E]`` arrays)."""

    def __init__(self, n_steps: int, n_envs: int, num_terms: int, env_dim: int) -> None:
        self.vid = np.zeros((n_steps, n_envs), dtype=np.int64)
        self.terms = np.zeros((n_steps, n_envs, num_terms), dtype=np.float64)
        self.env_terminated = np.zeros((n_steps, n_envs), dtype=bool)
        self.dones = np.zeros((n_steps, n_envs), dtype=bool)
        self.final_env_obs = np.zeros((n_steps, n_envs, env_dim), dtype=np.float64)
        self.env_dim = env_dim
        self.size = 0

    def add(self, t: int, infos: list[dict[str, Any]], dones: np.ndarray) -> None:
        d = self.env_dim
        self.dones[t] = np.asarray(dones, dtype=bool)
        try:
            for e, info in enumerate(infos):
                self.vid[t, e] = info["rm_valuation"]
                if self.terms.shape[2]:
                    self.terms[t, e] = info["rm_terms"]
                self.env_terminated[t, e] = bool(info["rm_env_terminated"])
                if self.dones[t, e]:
                    final = info.get("terminal_observation")
                    self.final_env_obs[t, e] = final[:d] if final is not None else info["rm_env_next_obs"]
        except KeyError as exc:
            raise RmdslError(
                f"CRMPPO needs the step infos of a RewardMachineEnv (flat observations); {exc.args[0]!r} is missing"
            ) from None
        self.size = t + 1


class _RecordingCallback:
    """Stands in for SB3's callback in ``collect_rollouts``: records each step's infos, then forwards."""

    def __init__(self, inner, record: _StepRecord) -> None:
        self._inner = inner
        self._record = record
        self._locals: dict[str, Any] = {}
        self._t = 0

    def on_rollout_start(self) -> None:
        self._t = 0
        self._record.size = 0
        self._inner.on_rollout_start()

    def update_locals(self, locals_: dict[str, Any]) -> None:
        self._locals = locals_
        self._inner.update_locals(locals_)

    def on_step(self) -> bool:
        # Called once per vectorised step, right after env.step and update_locals.
        self._record.add(self._t, self._locals["infos"], self._locals["dones"])
        self._t += 1
        return self._inner.on_step()

    def on_rollout_end(self) -> None:
        self._inner.on_rollout_end()

    def __getattr__(self, name: str):
        return getattr(self._inner, name)


def counterfactual_copies(states: int, max_counterfactuals: int | None) -> int:
    """Counterfactual copies of each rollout: one per non-terminal machine state, at most ``max_counterfactuals``."""
    return states if max_counterfactuals is None else min(max_counterfactuals, states)


class CRMPPO(PPO):
    """PPO trained on each rollout plus its counterfactual copies (see the module docs).

    Args:
        policy: As for :class:`~stable_baselines3.PPO` (``"MlpPolicy"``).
        env: A (vectorised) :class:`~rmdsl.envs.wrapper.RewardMachineEnv` with
            flat observations, or a :class:`~rmdsl.envs.vec.RewardMachineVecEnv`.
        machine: The task's :class:`CounterfactualMachine` (its potentials, if
            any, shape every column's rewards).
        max_counterfactuals: Copies per rollout: ``None`` for one per
            non-terminal state, otherwise at most this many, drawn uniformly
            without replacement for each rollout (0: plain PPO on machine
            rewards).
        **kwargs: :class:`~stable_baselines3.PPO`'s arguments; ``batch_size``
            is the minibatch size over the augmented buffer.

    Attributes:
        rollout_buffer: The augmented buffer PPO trains on, ``n_envs × (1 + K)``
            columns (column ``k·n_envs + e``: copy ``k`` of env ``e``; copy 0
            is the real rollout).
        real_rollout_buffer: The real rollout as SB3 collected it.
        last_counterfactuals: The :class:`CounterfactualRollout` of the last
            rollout (for inspection).
    """

    rollout_buffer: RolloutBuffer

    def __init__(
        self,
        policy,
        env,
        *,
        machine: CounterfactualMachine | None = None,
        max_counterfactuals: int | None = None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        if machine is None and _init_setup_model:
            raise RmdslError("CRMPPO needs machine=CounterfactualMachine(task.machine.tables, ...)")
        valid = isinstance(max_counterfactuals, (int, np.integer)) and not isinstance(max_counterfactuals, bool)
        if max_counterfactuals is not None and not (valid and max_counterfactuals >= 0):
            raise RmdslError(f"max_counterfactuals must be None or an integer >= 0, got {max_counterfactuals!r}")
        self.machine = machine
        self.max_counterfactuals = None if max_counterfactuals is None else int(max_counterfactuals)
        self.real_rollout_buffer: RolloutBuffer | None = None
        self.last_counterfactuals: CounterfactualRollout | None = None
        self._record: _StepRecord | None = None
        with warnings.catch_warnings():
            # SB3 checks batch_size against n_steps·n_envs; here it divides the augmented buffer.
            warnings.filterwarnings("ignore", message="You have specified a mini-batch size")
            super().__init__(policy, env, _init_setup_model=_init_setup_model, **kwargs)
        if _init_setup_model and self.env is not None:
            size = self.rollout_buffer.buffer_size * self.rollout_buffer.n_envs
            if size % self.batch_size:
                warnings.warn(
                    f"batch_size {self.batch_size} does not divide the augmented buffer "
                    f"(n_steps={self.n_steps} × n_envs={self.n_envs} × (1 + {self.num_copies}) = {size}); "
                    f"every epoch ends with a truncated minibatch of {size % self.batch_size}",
                    stacklevel=2,
                )

    # -- setup --------------------------------------------------------------
    @property
    def num_copies(self) -> int:
        """Counterfactual copies per rollout (``K``)."""
        return counterfactual_copies(len(self.machine.states), self.max_counterfactuals)

    @property
    def env_dim(self) -> int:
        """Size of the environment part of an observation."""
        return self.observation_space.shape[0] - self.machine.num_states

    def _setup_model(self) -> None:
        self._check_spaces()
        super()._setup_model()
        cls = self.rollout_buffer_class
        if not issubclass(cls, RolloutBuffer) or issubclass(cls, DictRolloutBuffer):
            raise RmdslError("CRMPPO needs a flat RolloutBuffer (rollout_buffer_class)")
        self.real_rollout_buffer = self.rollout_buffer
        self.rollout_buffer = self.rollout_buffer_class(
            self.n_steps,
            self.observation_space,
            self.action_space,
            device=self.device,
            gamma=self.gamma,
            gae_lambda=self.gae_lambda,
            n_envs=self.n_envs * (1 + self.num_copies),
            **self.rollout_buffer_kwargs,
        )
        self._record = _StepRecord(self.n_steps, self.n_envs, self.machine.num_terms, self.env_dim)
        self._eye = np.eye(self.machine.num_states, dtype=self.observation_space.dtype)

    def _check_spaces(self) -> None:
        if self.machine is None:
            raise RmdslError("CRMPPO needs machine=CounterfactualMachine(task.machine.tables, ...)")
        space = self.observation_space
        if not isinstance(space, spaces.Box) or len(space.shape) != 1:
            raise RmdslError(f"CRMPPO needs flat Box observations (obs_mode='flat'), got {space}")
        if self.env_dim <= 0:
            raise RmdslError(
                f"the observation ({space.shape[0]} entries) has no room for the one-hot "
                f"of {self.machine.num_states} machine states"
            )
        if self._vec_normalize_env is not None:
            raise RmdslError("CRMPPO cannot relabel VecNormalize-d observations or rewards; drop VecNormalize")

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "real_rollout_buffer", "last_counterfactuals", "_record", "_eye"]

    # -- rollouts -----------------------------------------------------------
    def collect_rollouts(self, env: VecEnv, callback, rollout_buffer: RolloutBuffer, n_rollout_steps: int) -> bool:
        """Collects a real rollout, then fills ``rollout_buffer`` with it and its copies."""
        if n_rollout_steps != self.real_rollout_buffer.buffer_size:
            raise RmdslError(f"CRMPPO collects rollouts of n_steps={self.real_rollout_buffer.buffer_size} steps")
        recorder = _RecordingCallback(callback, self._record)
        if not super().collect_rollouts(env, recorder, self.real_rollout_buffer, n_rollout_steps):
            return False
        self._fill_augmented(rollout_buffer)
        return True

    def _choose_states(self) -> np.ndarray:
        states = self.machine.states
        k = self.num_copies
        if k >= len(states):
            return states.copy()
        return np.sort(np.random.choice(states, size=k, replace=False))

    def _obs(self, env_obs: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``env_obs ⊕ onehot(u)`` for arrays ``[..., d]`` and ``[...]``."""
        return np.concatenate((env_obs.astype(self._eye.dtype, copy=False), self._eye[u]), axis=-1)

    def _values(self, obs: np.ndarray) -> np.ndarray:
        if len(obs) == 0:
            return np.zeros(0, dtype=np.float64)
        with th.no_grad():
            values = self.policy.predict_values(obs_as_tensor(obs, self.device))
        return values.cpu().numpy().reshape(-1).astype(np.float64)

    def _fill_augmented(self, buffer: RolloutBuffer) -> None:
        """Builds the copies of the recorded rollout and writes real + copies into ``buffer``."""
        real, rec, m = self.real_rollout_buffer, self._record, self.machine
        n_steps, n_envs, d = real.buffer_size, real.n_envs, self.env_dim
        if rec.size != n_steps:
            raise RmdslError("no complete rollout recorded")
        states = self._choose_states()
        k = len(states)
        env_obs = real.observations[..., :d]  # [T, E, d]
        u_real = real.observations[..., d:].argmax(axis=-1)  # [T, E]
        cf = relabel(m, states, rec.vid, rec.terms, rec.env_terminated, rec.dones)
        self.last_counterfactuals = cf

        # Real column: rewards from the same machine; bootstrap at truncations (as SB3 does).
        u2_real, r_real, done_real = m.step(
            u_real.reshape(-1),
            rec.vid.reshape(-1),
            rec.terms.reshape(n_steps * n_envs, m.num_terms),
            rec.env_terminated.reshape(-1),
        )
        u2_real, r_real, done_real = (a.reshape(n_steps, n_envs) for a in (u2_real, r_real, done_real))
        boot_real = rec.dones & ~done_real

        # All columns [T, 1 + K, E].
        u_all = np.concatenate((u_real[:, None], cf.u), axis=1)
        next_u = np.concatenate((u2_real[:, None], cf.next_u), axis=1)
        rewards = np.concatenate((r_real[:, None], cf.rewards), axis=1)
        boot = np.concatenate((boot_real[:, None], cf.bootstrap), axis=1)
        t_idx, c_idx, e_idx = np.nonzero(boot)
        final_obs = self._obs(rec.final_env_obs[t_idx, e_idx], next_u[t_idx, c_idx, e_idx])
        rewards[t_idx, c_idx, e_idx] += self.gamma * self._values(final_obs)

        obs = self._obs(np.broadcast_to(env_obs[:, None], (n_steps, 1 + k, n_envs, d)), u_all)
        actions = np.broadcast_to(real.actions[:, None], (n_steps, 1 + k, n_envs, real.action_dim))
        values = np.empty((n_steps, 1 + k, n_envs), dtype=np.float32)
        log_probs = np.empty((n_steps, 1 + k, n_envs), dtype=np.float32)
        values[:, 0], log_probs[:, 0] = real.values, real.log_probs
        a = th.as_tensor(real.actions.reshape(n_steps * n_envs, -1), device=self.device)
        if isinstance(self.action_space, spaces.Discrete):
            a = a.long().flatten()
        for j in range(1, k + 1):
            o = obs[:, j].reshape(n_steps * n_envs, -1)
            with th.no_grad():
                v, lp, _ = self.policy.evaluate_actions(obs_as_tensor(o, self.device), a)
            values[:, j] = v.cpu().numpy().reshape(n_steps, n_envs)
            log_probs[:, j] = lp.cpu().numpy().reshape(n_steps, n_envs)
        starts = np.concatenate((real.episode_starts[:, None].astype(bool), cf.episode_starts), axis=1)

        # Last values and dones of each column for GAE.
        last_real_done = rec.dones[-1]
        last_env_obs = np.asarray(self._last_obs)[:, :d]
        last_u = np.where(cf.dones[-1] | last_real_done[None], states[:, None], cf.next_u[-1])  # [K, E]
        last_cf_obs = self._obs(np.broadcast_to(last_env_obs, (k, n_envs, d)), last_u)
        last_obs = np.concatenate((np.asarray(self._last_obs)[None], last_cf_obs), axis=0)
        last_values = self._values(last_obs.reshape((1 + k) * n_envs, -1))
        last_dones = np.concatenate((last_real_done[None], cf.dones[-1] | last_real_done[None]), axis=0)

        columns = (1 + k) * n_envs
        if buffer.n_envs != columns or buffer.buffer_size != n_steps:
            raise RmdslError(
                f"the augmented buffer must be {n_steps} × {columns}, got {buffer.buffer_size} × {buffer.n_envs}"
            )
        buffer.reset()
        buffer.observations[:] = obs.reshape(n_steps, columns, -1)
        buffer.actions[:] = actions.reshape(n_steps, columns, -1)
        buffer.rewards[:] = rewards.reshape(n_steps, columns)
        buffer.episode_starts[:] = starts.reshape(n_steps, columns)
        buffer.values[:] = values.reshape(n_steps, columns)
        buffer.log_probs[:] = log_probs.reshape(n_steps, columns)
        buffer.pos = n_steps
        buffer.full = True
        buffer.compute_returns_and_advantage(th.as_tensor(last_values), last_dones.reshape(columns))
