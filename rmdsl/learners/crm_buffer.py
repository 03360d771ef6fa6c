"""Counterfactual experiences for reward machines (CRM) as an SB3 replay buffer.

Every real step ``(s, a, s', labels)`` stands for one experience per machine
state ``ū``: ``(s⊕ū, a, r̄, s'⊕ū', done̅)`` with ``ū' = δ(ū, labels)``, ``r̄`` the
machine's reward for that transition (plus the task's ``reward env_end`` when
the environment terminated by itself and ``ū'`` is not terminal) and ``done̅``
true when ``ū'`` is terminal or the environment itself terminated. Following SB3's ``HerReplayBuffer``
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

import numpy as np
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

from rmdsl.automaton.tables import MachineTables
from rmdsl.learners.expanding_buffer import ExpandingReplayBuffer, reachable_after


class CounterfactualMachine:
    """The parts of a machine CRM needs, as picklable numpy arrays.

    Args:
        tables: The machine's tables.
        potentials: Optional shaping potentials ``Φ[u]`` (``Φ`` of terminal
            states must be 0); adds ``γΦ(ū') − Φ(ū)`` to rewards.
        gamma: Discount used by the shaping term.
        env_end: The task's ``reward env_end`` (:attr:`rmdsl.Task.env_end`):
            added to the reward of an experience whose environment terminated
            by itself while ``ū'`` is not terminal, as the wrapper pays it.
        geometry: Optional geometry potential ``Φ(ū, s)``
            (:class:`rmdsl.learners.geometry_shaping.GeometryPotential`),
            instead of ``potentials``; :meth:`step` then needs the env
            observations.
    """

    #: Class-level default: machines pickled in replay buffers before ``reward env_end`` existed pay none.
    env_end = 0.0

    #: Class-level default, for machines pickled before geometry shaping existed.
    geometry = None

    def __init__(self, tables: MachineTables, potentials: np.ndarray | None = None, gamma: float = 0.99,
                 env_end: float = 0.0, geometry=None) -> None:
        self.next_state = tables.next_state
        self.reward_constant = tables.reward_constant
        self.reward_coef = tables.reward_coef
        self.terminal = tables.terminal
        self.num_states = tables.num_states
        self.num_terms = len(tables.reward_terms)
        self.states = np.flatnonzero(~tables.terminal)  # the ū of the expansion
        self.potentials = None if potentials is None else np.asarray(potentials, dtype=np.float64)
        self.gamma = float(gamma)
        self.env_end = float(env_end)
        if potentials is not None and geometry is not None:
            raise ValueError("one shaping potential: the machine's or the geometry's")
        self.geometry = geometry
        # reachable_after[v, k]: non-terminal state k can follow some state on valuation v.
        self.reachable_after = reachable_after(self.next_state, self.states)[:, self.states]

    # -- the expansion (see ExpandingReplayBuffer) ------------------------------
    @property
    def onehot_width(self) -> int:
        """The one-hot machine state's width in observations."""
        return self.num_states

    @property
    def num_choices(self) -> int:
        """Experiences per real step: one per non-terminal state."""
        return len(self.states)

    @property
    def valid_after(self) -> np.ndarray:
        """The pruning rule: :attr:`reachable_after`."""
        return self.reachable_after

    def step(self, u: np.ndarray, vid: np.ndarray, terms: np.ndarray, env_terminated: np.ndarray,
             env_obs: np.ndarray | None = None, next_env_obs: np.ndarray | None = None):
        """Counterfactual next states, rewards and dones for a batch (``env_obs``: for geometry shaping)."""
        u2 = self.next_state[u, vid]
        if (u2 < 0).any():
            raise ValueError("a stored valuation is impossible under the machine's domain constraints")
        r = self.reward_constant[u, vid].copy()
        for k in range(self.num_terms):
            r += self.reward_coef[k, u, vid] * terms[:, k]
        done = self.terminal[u2] | env_terminated
        if self.env_end:
            r = r + self.env_end * (env_terminated & ~self.terminal[u2])
        if self.potentials is not None:
            # The terminal potential (0) applies when the env itself ended, as in the original code.
            after = np.where(env_terminated, 0.0, self.potentials[u2])
            r = r + self.gamma * after - self.potentials[u]
        elif self.geometry is not None:
            if env_obs is None or next_env_obs is None:
                raise ValueError("geometry shaping needs the env observations of the batch")
            after = np.where(env_terminated, 0.0, self.geometry(u2, next_env_obs))
            r = r + self.gamma * after - self.geometry(u, env_obs)
        return u2, r, done


class CRMReplayBuffer(ExpandingReplayBuffer):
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
        prune: Skip ``ū`` that are unreachable given the previous step
            (default off).
        optimize_memory_usage: Not supported (must be ``False``).
        handle_timeout_termination: Accepted for SB3 compatibility; truncation
            is never termination here in any case.
    """

    MACHINE = "CounterfactualMachine"
    PRUNE = False

    def expand(self, t: np.ndarray, e: np.ndarray, j: np.ndarray, env: VecNormalize | None = None) -> ReplayBufferSamples:
        return self._expand(t, e, self.machine.states[j], env)

    def _expand(self, t: np.ndarray, e: np.ndarray, u: np.ndarray, env: VecNormalize | None = None) -> ReplayBufferSamples:
        """The counterfactual experiences of stored transitions ``(t, e)`` for machine states ``u``."""
        env_obs, next_env_obs, actions = self._gather(t, e)
        u2, r, done = self.machine.step(u, self.valuations[t, e], self.terms[t, e].astype(np.float64),
                                        self.env_terminated[t, e], env_obs, next_env_obs)
        obs = np.concatenate((env_obs, self._eye[u]), axis=1)
        next_obs = np.concatenate((next_env_obs, self._eye[u2]), axis=1)
        return self._samples(obs, actions, next_obs, done, r, env)
