"""HRM's options: one per machine edge, their rewards, and the replay buffer they share.

Option ``(u1, u2)`` is rewarded for making the machine take the edge from
``u1`` to ``u2`` (see :class:`OptionMachine` and the package docstring of
:mod:`rmdsl.learners.hrm` for the reward, the pruning rule and dead ends).
All options learn from every stored real step: :class:`OptionReplayBuffer`
stores each step once and expands it to ``(step, option)`` pairs when
sampling, like the CRM buffer (both are :class:`ExpandingReplayBuffer`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

from rmdsl.automaton.tables import MachineTables
from rmdsl.errors import RmdslError
from rmdsl.learners.crm_buffer import CounterfactualMachine
from rmdsl.learners.expanding_buffer import ExpandingReplayBuffer, reachable_after

__all__ = ["OptionMachine", "OptionReplayBuffer", "default_option_batch", "hrm_options", "option_edges", "reward_scale"]

def option_edges(machine, self_loops: bool = False) -> list[tuple[int, int]]:
    """The options of a reward machine: its edges ``(source, target)``.

    One option per pair of states joined by an edge that can be taken (its
    guard holds for some valuation of the domain), however many edges join
    the pair. Edges that keep the state (self-loops) count only with
    ``self_loops``. Terminal states have no edges, hence no options.

    Args:
        machine: A :class:`~rmdsl.automaton.machine.RewardMachine`.
        self_loops: Also make options of self-loops.

    Returns:
        The ``(source, target)`` pairs, sorted.
    """
    tables = machine.tables
    possible = tables.possible
    pairs: set[tuple[int, int]] = set()
    for u in range(tables.num_states):
        if tables.terminal[u]:
            continue
        for v in np.unique(tables.next_state[u, possible]):
            v = int(v)
            if v != u or self_loops:
                pairs.add((u, v))
    return sorted(pairs)


def reward_scale(tables) -> float:
    """The option reward for reaching an option's target by default: the task's largest reward.

    That is the largest constant reward of a possible transition out of a
    non-terminal state (1000 for the study's tasks, the original code's
    ``r_max``; 1 for the MiniGrid office), or 1 when no constant reward is
    positive. An option reward far above the task's (1000 on a task paying
    1) left the DQN options of a 5x5 MiniGrid office unlearned in 20k steps
    (0 of 5 evaluation episodes), where the task's own scale solved it at 14k.
    """
    live = ~np.asarray(tables.terminal, dtype=bool)
    rewards = np.asarray(tables.reward_constant)[live][:, np.asarray(tables.possible, dtype=bool)]
    largest = float(rewards.max()) if rewards.size else 0.0
    return largest if largest > 0 and np.isfinite(largest) else 1.0


def default_option_batch(machine, self_loops: bool = False) -> int:
    """HRM's default batch of option updates: 100 per option of :func:`option_edges` (the study's)."""
    return 100 * len(option_edges(machine, self_loops))


def hrm_options(machine, self_loops: bool = False) -> list[tuple[int, int]]:
    """The options HRM runs: :func:`option_edges` plus the self-loop of every dead end.

    A dead end is a non-terminal state without an edge to another state; its
    self-loop is added (when ``self_loops`` is off) so that the controller has
    an option to run in every non-terminal state.
    """
    options = option_edges(machine, self_loops)
    sources = {u for u, _ in options}
    extra = [(u, u) for u in machine.states if u not in machine.terminal and u not in sources]
    return sorted(options + extra)


class OptionMachine:
    """The parts of a machine and its options that the option buffer needs (picklable numpy).

    Args:
        tables: The machine's tables.
        options: The options ``(source, target)``, in option-id order.
        r_min: Added to an option's reward when it ends without reaching its target.
        r_max: Added to an option's reward when it reaches its target.
        potentials: Optional shaping potentials ``Φ[u]`` (see :class:`CounterfactualMachine`).
        gamma: Discount used by the shaping term.
        env_end: The task's ``reward env_end`` (see :class:`CounterfactualMachine`).
    """

    def __init__(
        self,
        tables: MachineTables,
        options: Sequence[tuple[int, int]],
        r_min: float = 0.0,
        r_max: float = 1.0,
        potentials: np.ndarray | None = None,
        gamma: float = 0.99,
        env_end: float = 0.0,
    ) -> None:
        if not options:
            raise RmdslError("the machine has no options (no edges leave its non-terminal states)")
        self.machine = CounterfactualMachine(tables, potentials, gamma, env_end)
        self.options = tuple((int(a), int(b)) for a, b in options)
        self.num_options = len(self.options)
        self.num_states = tables.num_states
        self.num_terms = self.machine.num_terms
        self.source = np.array([a for a, _ in self.options], dtype=np.int64)
        self.target = np.array([b for _, b in self.options], dtype=np.int64)
        self.r_min = float(r_min)
        self.r_max = float(r_max)
        self.sources = np.unique(self.source)
        # valid_after[v, o]: the source of option o is δ(u, v) for some option source u.
        reach = reachable_after(tables.next_state, self.sources)
        self.reachable_after = reach
        self.valid_after = reach[:, self.source]
        # in_state[u, o]: option o leaves state u (the controller's mask).
        self.in_state = np.zeros((self.num_states, self.num_options), dtype=bool)
        self.in_state[self.source, np.arange(self.num_options)] = True

    # -- the expansion (see ExpandingReplayBuffer) ------------------------------
    @property
    def onehot_width(self) -> int:
        """The one-hot option's width in option observations."""
        return self.num_options

    @property
    def num_choices(self) -> int:
        """Experiences per real step: one per option."""
        return self.num_options

    def valid_states(self, prev_vid: int) -> frozenset[int] | None:
        """The states an option may start from given the previous step's valuation.

        ``None`` (every state) at an episode's first step (``prev_vid < 0``).
        """
        if prev_vid < 0:
            return None
        return frozenset(int(u) for u in np.flatnonzero(self.reachable_after[prev_vid]))

    def step(
        self, option: np.ndarray, vid: np.ndarray, terms: np.ndarray, env_terminated: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Option rewards and dones of a batch of ``(step, option)`` pairs.

        Args:
            option: ``int [batch]`` option ids.
            vid: ``int [batch]`` valuation ids of the steps.
            terms: ``float [batch, num_terms]`` env reward terms.
            env_terminated: ``bool [batch]`` the environment's own termination.

        Returns:
            ``(rewards, dones)``.
        """
        u1 = self.source[option]
        u2 = self.target[option]
        un, r, _ = self.machine.step(u1, vid, terms, env_terminated)
        done = env_terminated | (un != u1)
        reached = (u1 != u2) & (un == u2)
        r = r + np.where(reached, self.r_max, np.where(done, self.r_min, 0.0))
        return r, done


class OptionReplayBuffer(ExpandingReplayBuffer):
    """Replay buffer of real steps, expanded at sample time to every relevant option.

    Stores per real step the env observation, next env observation, action,
    valuation id, env reward terms, the env's own termination and the previous
    step's valuation (``-1`` at an episode start, for pruning). Samples are
    ``(env_obs ⊕ one_hot(o), a, r_o, next_env_obs ⊕ one_hot(o), done_o)``
    with the option reward of :class:`OptionMachine`.

    ``add`` takes the wrapped observations of :class:`RewardMachineEnv` (or
    option observations): only their first ``env_dim`` entries, the env
    observation, are kept. Infos must carry ``rm_valuation``, ``rm_terms``
    and ``rm_env_terminated``.

    Args:
        buffer_size: Number of real transitions kept.
        observation_space: The option observation space (``env_dim + num_options``).
        action_space: The action space.
        device: Torch device.
        n_envs: Number of parallel envs.
        machine: The :class:`OptionMachine`.
        prune: Use an option only when its source is reachable given the
            previous step (default on: the original code always does).
        optimize_memory_usage: Not supported (must be ``False``).
        handle_timeout_termination: Accepted for SB3 compatibility; truncation
            is never termination here in any case.
    """

    MACHINE = "OptionMachine"
    PRUNE = True

    def expand(self, t: np.ndarray, e: np.ndarray, j: np.ndarray, env: VecNormalize | None = None) -> ReplayBufferSamples:
        return self._expand(t, e, j, env)

    def _expand(
        self, t: np.ndarray, e: np.ndarray, o: np.ndarray, env: VecNormalize | None = None
    ) -> ReplayBufferSamples:
        """The option experiences of stored transitions ``(t, e)`` for options ``o``."""
        vid = self.valuations[t, e]
        r, done = self.machine.step(o, vid, self.terms[t, e].astype(np.float64), self.env_terminated[t, e])
        onehot = self._eye[o]
        env_obs, next_env_obs, actions = self._gather(t, e)
        obs = np.concatenate((env_obs, onehot), axis=1)
        next_obs = np.concatenate((next_env_obs, onehot), axis=1)
        return self._samples(obs, actions, next_obs, done, r, env)
