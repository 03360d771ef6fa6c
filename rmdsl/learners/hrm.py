"""Hierarchical RL for reward machines (HRM): one option per machine edge.

HRM (Toro Icarte et al., "Reward Machines: Exploiting Reward Function
Structure in Reinforcement Learning", 2022) turns every edge ``u1 -> u2`` of
the reward machine that changes the state into an *option*: a low-level policy
whose goal is to make the machine take that edge. A high-level *controller*
picks, in the current machine state ``u``, one of the options leaving ``u``;
the option acts until the machine state changes or the episode ends, and the
controller picks again.

Option policies
    All options share ONE stable-baselines3 off-policy model (DDPG by default,
    SAC or TD3 per ``config.algo``) over the observation ``env_obs ⊕
    one_hot(option)``. Every real step is relevant to every option, so the
    replay buffer (:class:`OptionReplayBuffer`) stores each real transition
    once and expands it at sample time to ``(transition, option)`` pairs, the
    pattern of the CRM buffer. The reward of option ``(u1, u2)`` for a step
    with labels ``L`` is the original code's::

        un = δ(u1, L)
        done = env_terminated or un != u1
        r = machine reward of (u1, L)          # plus shaping, if configured
            + r_max   if u1 != u2 == un        # the option reached its target
            + r_min   elif done                # it ended any other way

    As in the original, option ``(u1, u2)`` is only used for a step when
    ``u1`` is reachable given the previous step of the same episode: ``u1 ∈
    valid_states = {δ(u, L_prev) : u the source of some option}`` (every
    state is valid at an episode's first step). Sampling is uniform over the
    valid pairs, the same distribution as the original's buffer that holds
    each relevant experience explicitly. Time-limit truncation is never done.

Controller
    A small DQN written here in torch: a Q-network over the wrapped
    observation (``env_obs ⊕ one_hot(machine state)``) with one output per
    option, a target network, Adam, ε-greedy acting and a replay of
    option-level (SMDP) transitions ``(s, o, R, s', done, k)`` with ``R =
    Σ_{i<k} γ^i r_i`` (the rewards the env returns, so shaped when shaping is
    on) and the target ``R + γ^k (1 - done) max_{o' valid in s'} Q'(s', o')``.
    Options not leaving the current machine state are masked out both when
    acting and in the target's max.

Dead ends
    Every non-terminal state of a minimal machine has an edge that changes the
    state, unless it is a *dead end* (a non-terminal sink, e.g. after a safety
    violation). Without self-loop options such a state would have no option to
    run, so HRM adds the self-loop ``(u, u)`` of every dead end as an extra
    option (:func:`hrm_options`). Its reward is the machine reward of the step
    (never ``r_max``), i.e. it learns to do the best the machine still allows.
    :func:`option_edges` (the count behind the default batch size) does not
    include these extras; none of the eight benchmark machines has a dead end.

Differences from the original code (deliberate)
    * An option also ends when the episode ends: the original kept the
      running option (and its start state) across a time-limit reset. A
      truncated option's SMDP transition bootstraps (``done = False``).
    * Option policies use Gaussian action noise (``config.action_noise``)
      rather than the original DDPG's adaptive parameter noise, and train
      every ``train_freq`` steps with ``gradient_steps`` updates (SB3's
      scheme) instead of 50 updates every 100 steps.
    * The controller's Q-target is the plain (not double) DQN target with a
      hard target-network copy; its TD loss is the Huber loss with gradient
      norm clipping at 10, as in the original.
"""

from __future__ import annotations

import io
import json
import pathlib
import zipfile
from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import DDPG, SAC, TD3
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.save_util import load_from_pkl, load_from_zip_file, recursive_setattr, save_to_pkl
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.utils import configure_logger, get_device, set_random_seed
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from rmdsl.automaton.tables import MachineTables
from rmdsl.errors import RmdslError
from rmdsl.learners.baselines_ddpg import BaselinesDDPG, baselines_ddpg_kwargs, uses_baselines_ddpg
from rmdsl.learners.crm_buffer import CounterfactualMachine
from rmdsl.learners.expanding_buffer import ExpandingReplayBuffer
from rmdsl.learners.obs_normalization import normalizing_policy_kwargs

OPTION_ALGOS = {"ddpg": DDPG, "sac": SAC, "td3": TD3}
_ACTIVATIONS = {"relu": th.nn.ReLU, "tanh": th.nn.Tanh}
FORMAT_VERSION = 1


# -- options -------------------------------------------------------------------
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
    """

    def __init__(
        self,
        tables: MachineTables,
        options: Sequence[tuple[int, int]],
        r_min: float = 0.0,
        r_max: float = 1.0,
        potentials: np.ndarray | None = None,
        gamma: float = 0.99,
    ) -> None:
        if not options:
            raise RmdslError("the machine has no options (no edges leave its non-terminal states)")
        self.machine = CounterfactualMachine(tables, potentials, gamma)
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
        nxt = tables.next_state[self.sources]  # [S, V]
        reach = np.zeros((nxt.shape[1], self.num_states), dtype=bool)
        for v in range(nxt.shape[1]):
            t = nxt[:, v]
            reach[v, t[t >= 0]] = True
        self.reachable_after = reach
        self.valid_after = reach[:, self.source]
        # in_state[u, o]: option o leaves state u (the controller's mask).
        self.in_state = np.zeros((self.num_states, self.num_options), dtype=bool)
        self.in_state[self.source, np.arange(self.num_options)] = True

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
            previous step (the original code always does).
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
        machine: OptionMachine | None = None,
        prune: bool = True,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
    ) -> None:
        if machine is None:
            raise ValueError("OptionReplayBuffer needs replay_buffer_kwargs={'machine': OptionMachine(...)}")
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            device,
            n_envs,
            onehot_width=machine.num_options,
            num_choices=machine.num_options,
            num_terms=machine.num_terms,
            valid_after=machine.valid_after,
            prune=prune,
            optimize_memory_usage=optimize_memory_usage,
            handle_timeout_termination=handle_timeout_termination,
        )
        self.machine = machine

    def expand(self, t: np.ndarray, e: np.ndarray, j: np.ndarray, env: VecNormalize | None = None) -> ReplayBufferSamples:
        return self._expand(t, e, j, env)

    def _expand(
        self, t: np.ndarray, e: np.ndarray, o: np.ndarray, env: VecNormalize | None = None
    ) -> ReplayBufferSamples:
        """The option experiences of stored transitions ``(t, e)`` for options ``o``."""
        vid = self.valuations[t, e]
        r, done = self.machine.step(o, vid, self.terms[t, e].astype(np.float64), self.env_terminated[t, e])
        onehot = self._eye[o]
        obs = np.concatenate((self.env_obs[t, e], onehot), axis=1)
        next_obs = np.concatenate((self.next_env_obs[t, e], onehot), axis=1)
        return self._samples(obs, self.actions[t, e], next_obs, done, r, env)


# -- controller ------------------------------------------------------------------
def _mlp(in_dim: int, out_dim: int, net_arch: Sequence[int], activation: type[th.nn.Module]) -> th.nn.Sequential:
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
        self.q = _mlp(obs_dim, self.num_options, net_arch, activation).to(device)
        self.q_target = _mlp(obs_dim, self.num_options, net_arch, activation).to(device)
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


# -- the learner -------------------------------------------------------------------
class _OptionSpaceEnv(gym.Env):
    """A never-stepped env that only carries the option observation and action spaces.

    SB3 models take their spaces from an env; this is how the option model
    gets ``env_obs ⊕ one_hot(option)`` through the public constructor (which
    then runs ``_setup_model`` and builds the :class:`OptionReplayBuffer`)
    without touching SB3 internals. HRM steps the real env itself.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, observation_space: spaces.Box, action_space: spaces.Space) -> None:
        self.observation_space = observation_space
        self.action_space = action_space

    def reset(self, *, seed=None, options=None):  # pragma: no cover - never called
        raise RuntimeError("the option-space env is never stepped; HRM drives the real env")

    def step(self, action):  # pragma: no cover - never called
        raise RuntimeError("the option-space env is never stepped; HRM drives the real env")


class HRM:
    """HRM with SB3 option policies and a torch DQN controller, with an SB3-like API.

    Args:
        env: The training env: a flat-observation :class:`RewardMachineEnv`,
            possibly wrapped (``Monitor``, ``ShapedRewardEnv``); single, not
            vectorised.
        task: The compiled task (its machine defines the options).
        config: The training configuration. Used: ``algo`` (the option
            algorithm: ddpg, sac or td3), ``hrm_self_loops``, ``hrm_r_min``,
            ``hrm_r_max``, ``hrm_controller_lr``,
            ``hrm_controller_batch_size``, ``hrm_controller_exploration``,
            ``gamma``, ``learning_rate``, ``buffer_size``,
            ``learning_starts``, ``tau``, ``net_arch``, ``activation``,
            ``action_noise``, ``train_freq``, ``gradient_steps``, ``shaping``,
            ``rs_gamma``, ``seed`` and ``device``.
        batch_size: Batch size of the option updates (default 100·options;
            :func:`rmdsl.learners.factory.default_batch_size` passes the
            study's 100·``len(option_edges(...))``).
        tensorboard_log: TensorBoard folder when no logger is set.
        controller_buffer_size: SMDP transitions kept (default:
            ``config.hrm_controller_buffer_size``; original: 50 000).
        controller_learning_starts: SMDP transitions before the controller's
            first update (default: ``config.hrm_controller_learning_starts``;
            the original's default 1000, its Half-Cheetah setting 100).
        controller_target_update_interval: SMDP transitions between target
            copies (default: ``config.hrm_controller_target_update_interval``;
            the original's default 500, its Half-Cheetah setting 100).
        prune: Skip options whose source is unreachable given the previous
            step (original: always on).
        verbose: SB3 verbosity of the default logger.

    Raises:
        RmdslError: Unsupported observation space or option algorithm.
    """

    def __init__(
        self,
        env: gym.Env,
        task,
        config,
        batch_size: int | None = None,
        tensorboard_log: str | None = None,
        *,
        controller_buffer_size: int | None = None,
        controller_learning_starts: int | None = None,
        controller_target_update_interval: int | None = None,
        prune: bool = True,
        verbose: int = 0,
    ) -> None:
        if config.algo not in OPTION_ALGOS:
            raise RmdslError(f"HRM's option policies are learned with ddpg, sac or td3, not {config.algo!r}")
        space = env.observation_space
        if not isinstance(space, spaces.Box) or len(space.shape) != 1:
            raise RmdslError("HRM needs flat Box observations (obs_mode='flat')")
        self.env_raw = env
        self.task = task
        self.config = config
        self.machine = task.machine
        self.num_states = self.machine.num_states
        self.env_dim = space.shape[0] - self.num_states
        if self.env_dim <= 0:
            raise RmdslError("observation has no room for the one-hot machine state")
        self.options = hrm_options(self.machine, config.hrm_self_loops)
        self.num_options = len(self.options)
        self.batch_size = int(batch_size) if batch_size is not None else 100 * self.num_options
        self.tensorboard_log = tensorboard_log
        self.verbose = verbose
        self.seed = config.seed
        self.gamma = float(config.gamma)
        self.device = get_device(config.device)

        set_random_seed(config.seed)
        phi = None
        if config.shaping:
            from rmdsl.learners.shaping import potentials

            phi = potentials(self.machine.tables, config.rs_gamma, config.rs_sign)
        self.option_machine = OptionMachine(
            self.machine.tables, self.options, config.hrm_r_min, config.hrm_r_max, phi, config.gamma
        )
        self.option_observation_space = spaces.Box(
            low=np.concatenate([space.low[: self.env_dim], np.zeros(self.num_options, dtype=space.dtype)]),
            high=np.concatenate([space.high[: self.env_dim], np.ones(self.num_options, dtype=space.dtype)]),
            dtype=space.dtype,
        )
        self.action_space = env.action_space
        self.observation_space = space
        self._option_eye = np.eye(self.num_options, dtype=space.dtype)

        kwargs: dict[str, Any] = {
            "learning_rate": config.learning_rate,
            "buffer_size": config.buffer_size,
            "batch_size": self.batch_size,
            "tau": config.tau,
            "gamma": config.gamma,
            "train_freq": config.train_freq,
            "gradient_steps": config.gradient_steps,
            "replay_buffer_class": OptionReplayBuffer,
            "replay_buffer_kwargs": {"machine": self.option_machine, "prune": prune},
            "policy_kwargs": {"net_arch": list(config.net_arch), "activation_fn": _ACTIVATIONS[config.activation]},
            "seed": config.seed,
            "device": self.device,
            "verbose": 0,
        }
        if config.learning_starts is not None:
            kwargs["learning_starts"] = config.learning_starts
        if config.normalize_obs:  # the env part only; the option one-hot passes through
            kwargs["policy_kwargs"].update(normalizing_policy_kwargs(self.env_dim, config.normalize_obs_clip))
        self._option_space_env = _OptionSpaceEnv(self.option_observation_space, env.action_space)
        option_cls = OPTION_ALGOS[config.algo]
        if uses_baselines_ddpg(config):  # the original's option learner: baselines' DDPG with parameter noise
            option_cls = BaselinesDDPG
            kwargs.update(baselines_ddpg_kwargs(config))
        self.option_model = option_cls("MlpPolicy", self._option_space_env, **kwargs)
        self.learning_starts = int(self.option_model.learning_starts)

        self.action_noise = None
        if config.algo in ("ddpg", "td3") and config.action_noise > 0:
            dim = int(np.prod(env.action_space.shape))
            self.action_noise = NormalActionNoise(np.zeros(dim), config.action_noise * np.ones(dim))

        self.controller = Controller(
            obs_dim=space.shape[0],
            in_state=self.option_machine.in_state,
            net_arch=config.hrm_controller_net_arch or config.net_arch,
            activation=_ACTIVATIONS[config.activation],
            lr=config.hrm_controller_lr,
            batch_size=config.hrm_controller_batch_size,
            exploration=config.hrm_controller_exploration,
            buffer_size=controller_buffer_size or config.hrm_controller_buffer_size,
            learning_starts=(
                config.hrm_controller_learning_starts if controller_learning_starts is None else controller_learning_starts
            ),
            target_update_interval=controller_target_update_interval or config.hrm_controller_target_update_interval,
            device=self.device,
            seed=config.seed,
        )

        self.vec_env = DummyVecEnv([lambda: env])
        self.num_timesteps = 0
        self._total_timesteps = 0
        self._episode_num = 0
        self._logger: Logger | None = None
        self._custom_logger = False
        # Training-time rollout state.
        self._last_obs: np.ndarray | None = None
        self._option: int | None = None
        self._option_start_obs: np.ndarray | None = None
        self._option_return = 0.0
        self._option_steps = 0
        self._first_reset = True
        # Evaluation-time option state of predict().
        self._eval_option: int | None = None
        self._eval_state: int | None = None

    # -- SB3-like plumbing ------------------------------------------------------
    @property
    def replay_buffer(self) -> OptionReplayBuffer:
        """The option replay buffer (the option model's)."""
        return self.option_model.replay_buffer  # type: ignore[return-value]

    @property
    def logger(self) -> Logger:
        """The logger (a silent one until :meth:`set_logger` or :meth:`learn`)."""
        if self._logger is None:
            self._logger = Logger(folder=None, output_formats=[])
            self.option_model.set_logger(self._logger)
        return self._logger

    def set_logger(self, logger: Logger) -> None:
        """Uses ``logger`` for HRM's and the option model's records (also in later :meth:`learn` calls)."""
        self._logger = logger
        self._custom_logger = True
        self.option_model.set_logger(logger)

    def get_env(self) -> DummyVecEnv:
        """The training env as a one-env VecEnv (for callbacks; HRM steps the env itself)."""
        return self.vec_env

    def machine_state(self, obs: np.ndarray) -> int:
        """The machine state encoded in a wrapped observation's one-hot part."""
        return int(np.argmax(np.asarray(obs)[self.env_dim :]))

    def option_observation(self, obs: np.ndarray, option: int) -> np.ndarray:
        """``env_obs ⊕ one_hot(option)`` for a wrapped observation."""
        return np.concatenate((np.asarray(obs)[: self.env_dim], self._option_eye[option])).astype(
            self.option_observation_space.dtype, copy=False
        )

    # -- acting -------------------------------------------------------------------
    def _explore_action(self, obs: np.ndarray, option: int) -> np.ndarray:
        """The training-time action of ``option``: random before ``learning_starts``, then noisy."""
        opt_obs = self.option_observation(obs, option)
        if self.num_timesteps < self.learning_starts:
            return self.option_model.action_space.sample()
        if getattr(self.option_model, "param_noise", None) is not None:
            # One perturbation of the option policies per episode, as the original's OptionDDPG.
            scaled = self.option_model.exploration_action(opt_obs[None])[0]
            return self.option_model.policy.unscale_action(scaled).astype(self.action_space.dtype)
        if self.action_noise is None:  # SAC: its own stochastic policy
            action, _ = self.option_model.predict(opt_obs, deterministic=False)
            return action
        action, _ = self.option_model.predict(opt_obs, deterministic=True)
        if isinstance(self.action_space, spaces.Box):
            policy = self.option_model.policy
            scaled = np.clip(policy.scale_action(action) + self.action_noise(), -1.0, 1.0)
            action = policy.unscale_action(scaled).astype(self.action_space.dtype)
        return action

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, None]:
        """The action for a wrapped observation (evaluation; never explores the controller).

        For a single observation HRM keeps an evaluation-time option: it is
        re-chosen greedily when the machine state in ``observation`` differs
        from the state the option was chosen in (which covers every option
        termination and most episode starts), or when ``episode_start`` says
        so. An episode that starts in the state the previous one ended in
        (e.g. truncated in the initial state) keeps the running option unless
        ``episode_start`` is passed or :meth:`reset_option` is called. A batch
        of observations is answered statelessly (a greedy option per row).

        Args:
            observation: ``env_obs ⊕ one_hot(u)`` or a batch of them.
            state: Ignored (SB3 compatibility).
            episode_start: Optional flags marking episode starts.
            deterministic: Passed to the option policy (DDPG and TD3 are
                deterministic in any case; no action noise is added here).

        Returns:
            ``(action, None)``.
        """
        obs = np.asarray(observation)
        if obs.ndim == 2:
            actions = []
            for row in obs:
                option = self.controller.act(row, self.machine_state(row), explore=False)
                actions.append(self._predict_with(row, option, deterministic))
            return np.stack(actions), None
        u = self.machine_state(obs)
        if episode_start is not None and bool(np.any(episode_start)):
            self.reset_option()
        if self._eval_option is None or u != self._eval_state:
            self._eval_option = self.controller.act(obs, u, explore=False)
            self._eval_state = u
        return self._predict_with(obs, self._eval_option, deterministic), None

    def _predict_with(self, obs: np.ndarray, option: int, deterministic: bool) -> np.ndarray:
        action, _ = self.option_model.predict(self.option_observation(obs, option), deterministic=deterministic)
        return action

    def reset_option(self) -> None:
        """Forgets the evaluation-time option (the next :meth:`predict` chooses anew)."""
        self._eval_option = None
        self._eval_state = None

    # -- learning -------------------------------------------------------------------
    def _make_callback(self, callback) -> BaseCallback | None:
        if callback is None:
            return None
        if isinstance(callback, list):
            callback = CallbackList(callback)
        if not isinstance(callback, BaseCallback):
            raise TypeError("callback must be an SB3 BaseCallback, a list of them or None")
        callback.init_callback(self)  # type: ignore[arg-type]
        return callback

    def _reset_env(self) -> None:
        seed = self.seed if self._first_reset else None
        self._first_reset = False
        obs, _ = self.env_raw.reset(seed=seed)
        self._last_obs = obs
        self._option = None
        if hasattr(self.option_model, "episode_started"):
            self.option_model.episode_started()

    def learn(
        self,
        total_timesteps: int,
        callback: BaseCallback | list[BaseCallback] | None = None,
        log_interval: int | None = None,
        tb_log_name: str = "HRM",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> HRM:
        """Runs ``total_timesteps`` env steps of HRM.

        Each step: if no option runs, the controller picks one (ε-greedy) among
        those leaving the current machine state; the option policy acts
        (uniformly random before ``learning_starts``, then with exploration
        noise); the step is stored once in the option buffer; the option ends
        when the machine state changes or the episode ends, and its SMDP
        transition trains the controller. The option model trains with SB3's
        own ``train(gradient_steps, batch_size)`` every ``train_freq`` steps
        after ``learning_starts``.

        Args:
            total_timesteps: Env steps to run (more, on top of ``num_timesteps``,
                when ``reset_num_timesteps`` is false).
            callback: SB3 callback(s), given ``locals`` ``infos`` and ``dones``
                (one-env lists) at every step.
            log_interval: Dump the logger every this many episodes (``None``: never).
            tb_log_name: TensorBoard run name of the default logger.
            reset_num_timesteps: Start counting at 0 and reset the env.
            progress_bar: Not supported (use a callback).

        Returns:
            ``self``.

        Raises:
            KeyboardInterrupt: Propagated unchanged (the caller checkpoints).
        """
        if progress_bar:
            raise ValueError("HRM.learn has no built-in progress bar; use a callback")
        if reset_num_timesteps:
            self.num_timesteps = 0
            self._episode_num = 0
        total = int(total_timesteps) + self.num_timesteps
        self._total_timesteps = total
        if not self._custom_logger:
            self._logger = configure_logger(self.verbose, self.tensorboard_log, tb_log_name, reset_num_timesteps)
            self.option_model.set_logger(self._logger)
        if reset_num_timesteps or self._last_obs is None:
            self._reset_env()
        cb = self._make_callback(callback)
        if cb is not None:
            cb.on_training_start(locals(), globals())
        cfg = self.config
        train_freq = max(int(cfg.train_freq), 1)
        gradient_steps = int(cfg.gradient_steps)
        if gradient_steps < 0:
            gradient_steps = train_freq
        continue_training = True
        while continue_training and self.num_timesteps < total:
            if cb is not None and self.num_timesteps % train_freq == 0:
                cb.on_rollout_start()
            obs = self._last_obs
            if self._option is None:
                self._option = self.controller.act(obs, self.machine_state(obs), explore=True)
                self._option_start_obs = obs
                self._option_return = 0.0
                self._option_steps = 0
            action = self._explore_action(obs, self._option)
            new_obs, reward, terminated, truncated, info = self.env_raw.step(action)
            self.num_timesteps += 1
            done = bool(terminated or truncated)
            self.replay_buffer.add(
                obs[None], new_obs[None], np.asarray(action)[None], np.array([reward]), np.array([done]), [info]
            )

            self._option_return += (self.gamma**self._option_steps) * float(reward)
            self._option_steps += 1
            source = self.options[self._option][0]
            next_state = int(info["rm_next_state"])
            if done or next_state != source:
                self._end_option(new_obs, bool(terminated), next_state)

            # As SB3's DummyVecEnv reports them (callbacks read these keys).
            info["TimeLimit.truncated"] = bool(truncated and not terminated)
            if done:
                self._episode_num += 1
                info["terminal_observation"] = new_obs
            # Set before the callback runs: if it interrupts, the next learn() resets a finished episode.
            self._last_obs = None if done else new_obs
            if cb is not None:
                cb.update_locals(
                    {
                        "infos": [info],
                        "dones": np.array([done]),
                        "rewards": np.array([reward], dtype=np.float32),
                        "new_obs": new_obs[None],
                        "actions": np.asarray(action)[None],
                    }
                )
                continue_training = cb.on_step()
            if done:
                self._reset_env()
                if log_interval is not None and self._episode_num % log_interval == 0:
                    self.logger.record("time/episodes", self._episode_num, exclude="tensorboard")
                    self.logger.dump(step=self.num_timesteps)

            if self.num_timesteps % train_freq == 0:
                if cb is not None:
                    cb.on_rollout_end()
                if self.num_timesteps > self.learning_starts and gradient_steps > 0:
                    self.option_model.num_timesteps = self.num_timesteps
                    self.option_model.train(gradient_steps=gradient_steps, batch_size=self.batch_size)
        if cb is not None:
            cb.on_training_end()
        return self

    def _end_option(self, new_obs: np.ndarray, terminated: bool, next_state: int) -> None:
        """Stores the running option's SMDP transition, trains the controller, clears the option."""
        self.controller.add(
            self._option_start_obs,
            self._option,
            self._option_return,
            new_obs,
            terminated,
            self.gamma**self._option_steps,
            next_state,
        )
        loss = self.controller.train_step()
        if loss is not None:
            self.logger.record("hrm/controller_loss", loss)
        self.logger.record("hrm/option_steps", self._option_steps)
        self._option = None

    # -- saving -------------------------------------------------------------------
    @staticmethod
    def _zip_path(path: str | pathlib.Path) -> pathlib.Path:
        p = pathlib.Path(path)
        return p if p.suffix else p.with_suffix(".zip")

    def save(self, path: str | pathlib.Path) -> None:
        """Saves both networks (and optimizers), the options and the config in one zip.

        The zip holds ``hrm.json`` (metadata), ``option_model.zip`` (the SB3
        option model's own save) and ``controller.pt`` (the controller's
        networks, optimizer and counters). Replay buffers are not included
        (see :meth:`save_replay_buffer`).
        """
        path = self._zip_path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {
            "format": FORMAT_VERSION,
            "algo": self.config.algo,
            "options": [list(o) for o in self.options],
            "batch_size": self.batch_size,
            "num_timesteps": self.num_timesteps,
            "episodes": self._episode_num,
            "config": self.config.to_dict(),
        }
        option_bytes = io.BytesIO()
        self.option_model.save(option_bytes)
        controller_bytes = io.BytesIO()
        th.save(self.controller.state_dict(), controller_bytes)
        with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("hrm.json", json.dumps(meta, indent=2))
            zf.writestr("option_model.zip", option_bytes.getvalue())
            zf.writestr("controller.pt", controller_bytes.getvalue())

    @classmethod
    def load(cls, path: str | pathlib.Path, env: gym.Env, task, config, **kwargs: Any) -> HRM:
        """Rebuilds an HRM learner for ``env`` and restores a :meth:`save`.

        Args:
            path: The saved zip.
            env: The env to continue on (or evaluate in).
            task: The compiled task (must give the saved options).
            config: The configuration (its ``algo`` must match the save).
            **kwargs: Passed to the constructor.

        Raises:
            RmdslError: Not an HRM save, or one of another task or algorithm.
        """
        path = cls._zip_path(path)
        try:
            with zipfile.ZipFile(path) as zf:
                meta = json.loads(zf.read("hrm.json"))
                option_bytes = zf.read("option_model.zip")
                controller_bytes = zf.read("controller.pt")
        except (KeyError, zipfile.BadZipFile) as exc:
            raise RmdslError(f"{path} is not an HRM model: {exc}") from None
        if meta.get("format") != FORMAT_VERSION:
            raise RmdslError(f"{path}: unsupported HRM save format {meta.get('format')!r}")
        if meta["algo"] != config.algo:
            raise RmdslError(f"{path} holds {meta['algo']} option policies, the config asks for {config.algo}")
        model = cls(env, task, config, batch_size=meta["batch_size"], **kwargs)
        if [list(o) for o in model.options] != meta["options"]:
            raise RmdslError(f"{path} was trained with options {meta['options']}, this task has {model.options}")
        data, params, variables = load_from_zip_file(io.BytesIO(option_bytes), device=model.device)
        model.option_model.set_parameters(params, exact_match=True, device=model.device)
        for name, value in (variables or {}).items():
            if value is not None:  # e.g. SAC's log_ent_coef
                recursive_setattr(model.option_model, f"{name}.data", value.data)
        model.option_model._n_updates = int((data or {}).get("_n_updates", 0))
        if (data or {}).get("param_noise") is not None:  # the adapted stddev, not the initial one
            model.option_model.param_noise = data["param_noise"]
        model.controller.load_state_dict(
            th.load(io.BytesIO(controller_bytes), map_location=model.device, weights_only=True)
        )
        model.num_timesteps = int(meta["num_timesteps"])
        model._episode_num = int(meta.get("episodes", 0))
        return model

    def save_replay_buffer(self, path: str | pathlib.Path) -> None:
        """Pickles the option buffer and the controller's SMDP replay together."""
        save_to_pkl(
            path, {"format": FORMAT_VERSION, "options": self.replay_buffer, "controller": self.controller.replay}
        )

    def load_replay_buffer(self, path: str | pathlib.Path) -> None:
        """Restores :meth:`save_replay_buffer`'s buffers.

        Raises:
            RmdslError: The buffers belong to other options.
        """
        data = load_from_pkl(path)
        if not isinstance(data, dict) or data.get("format") != FORMAT_VERSION:
            raise RmdslError(f"{path} is not an HRM replay buffer")
        buf = data["options"]
        if tuple(buf.machine.options) != tuple(self.options) or buf.env_dim != self.env_dim:
            raise RmdslError(f"{path} holds experience for other options")
        buf.device = self.device
        self.option_model.replay_buffer = buf
        self.controller.replay = data["controller"]
