"""Vector environments with the reward machine run for all sub-envs at once.

:class:`RewardMachineVecEnv` wraps an SB3 ``VecEnv`` of *bare* environments
(each under a :class:`~rmdsl.envs.start.StartStateWrapper`) and steps the
machine of every sub-env in one call: labels with
:meth:`Labeller.batch_values` and :meth:`Labeller.valuation_ids`, transitions
and rewards with :meth:`MachineTables.step`. It gives the same transitions,
``info`` keys and SB3 conventions (``terminal_observation``,
``TimeLimit.truncated``) as a ``VecEnv`` of :class:`RewardMachineEnv`; a sub-env
whose machine reaches a terminal state is reset by the wrapper, as SB3 resets
one whose environment ends.

:func:`make_vec_env` builds either form for a task.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from rmdsl.compiler.task_data import Task
from rmdsl.envs.adapters import task_quantity_keys
from rmdsl.compiler.shipped import resolve
from rmdsl.envs.factory import env_settings, make_base_env
from rmdsl.envs.labelling import Labeller
from rmdsl.envs.start import StartStateWrapper
from rmdsl.envs.wrapper import OBS_MODES, RewardMachineEnv, action_bounds, check_finite_action, clip_action
from rmdsl.errors import RmdslError

__all__ = ["RewardMachineVecEnv", "make_vec_env"]


class RewardMachineVecEnv(VecEnvWrapper):
    """Runs a task's reward machine, batched, over a ``VecEnv`` of bare environments.

    Args:
        venv: The vector env. Its sub-envs must not contain a
            :class:`RewardMachineEnv`; each should be wrapped in a
            :class:`StartStateWrapper` (which applies the start distribution
            and puts the quantities into the reset ``info``).
        task: The compiled task.
        env_id: The id the sub-envs were made from (default: the task's).
        obs_mode: ``"flat"`` or ``"dict"``, as for :class:`RewardMachineEnv`.
        apply_start: Whether the start distribution must be applied; then
            every sub-env must be wrapped in a :class:`StartStateWrapper`.

    Observations are the env observations with the one-hot machine state
    appended (or ``{"env", "machine"}``); rewards come from the machine;
    ``dones`` are the environment's or the machine's. Each sub-env's ``info``
    holds the keys :class:`RewardMachineEnv` documents (``rm_state``,
    ``rm_next_state``, ``rm_labels``, ``rm_valuation``, ``rm_terms``,
    ``rm_env_obs``, ``rm_env_next_obs``, ``rm_env_terminated``, ``rm_reward``,
    ``env_reward``); ``reset_infos`` hold ``rm_state``, ``rm_labels`` and
    ``rm_valuation``.

    Non-finite actions raise :class:`~rmdsl.envs.wrapper.InvalidActionError`
    (a ``ValueError``) before any sub-env steps, as :class:`RewardMachineEnv`
    refuses them.

    Raises:
        RmdslError: A sub-env already runs a machine, lacks a quantity the task
            needs, or does not apply the task's start distribution.
    """

    def __init__(
        self,
        venv: VecEnv,
        task: Task,
        env_id: str | None = None,
        obs_mode: str = "flat",
        apply_start: bool = True,
    ) -> None:
        if obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {OBS_MODES}, got {obs_mode!r}")
        base = venv.observation_space
        if not isinstance(base, gym.spaces.Box) or len(base.shape) != 1:
            raise RmdslError(f"RewardMachineVecEnv needs a flat Box observation space, got {base}")
        if any(venv.env_is_wrapped(RewardMachineEnv)):
            raise RmdslError("the sub-environments already run a reward machine (RewardMachineEnv inside)")
        if apply_start and task.start and not all(venv.env_is_wrapped(StartStateWrapper)):
            raise RmdslError(
                "the task sets a start distribution: wrap every sub-environment in a StartStateWrapper "
                "(make_vec_env does), or pass apply_start=False"
            )
        self.task = task
        self.machine = task.machine
        self.tables = self.machine.tables
        self.env_id = env_id or task.env_id
        self.obs_mode = obs_mode
        self.quantity_keys = task_quantity_keys(task, self.env_id)
        self.labeller = Labeller(task, self.quantity_keys)
        n = self.machine.num_states
        self.num_states = n
        self._eye = np.eye(n, dtype=base.dtype)
        self._terms = self.machine.reward_terms
        self._env_end = float(task.env_end)
        self._bounds = action_bounds(venv.action_space)
        if obs_mode == "flat":
            space: gym.spaces.Space = gym.spaces.Box(
                low=np.concatenate([base.low, np.zeros(n, dtype=base.dtype)]),
                high=np.concatenate([base.high, np.ones(n, dtype=base.dtype)]),
                dtype=base.dtype,
            )
        else:
            space = gym.spaces.Dict({"env": base, "machine": gym.spaces.Box(0.0, 1.0, shape=(n,), dtype=base.dtype)})
        super().__init__(venv, observation_space=space)
        self._dtype = base.dtype
        self._labels: dict[int, tuple[str, ...]] = {}
        self.states = np.full(self.num_envs, self.machine.initial, dtype=np.int64)
        self._env_obs: np.ndarray | None = None

    # -- helpers ------------------------------------------------------------
    def _labels_of(self, vid: int) -> tuple[str, ...]:
        labels = self._labels.get(vid)
        if labels is None:
            labels = self._labels[vid] = self.labeller.labels(vid)
        return labels

    def _observe(self, env_obs: np.ndarray, states: np.ndarray) -> VecEnvObs:
        """Batched wrapped observations (``env_obs [n, d]``, ``states [n]``)."""
        if self.obs_mode == "flat":
            return np.concatenate((env_obs, self._eye[states]), axis=1)
        return {"env": env_obs, "machine": self._eye[states]}

    def _observe_one(self, env_obs: np.ndarray, state: int) -> Any:
        """One wrapped observation (as :class:`RewardMachineEnv` returns it)."""
        if self.obs_mode == "flat":
            return np.concatenate((np.asarray(env_obs, dtype=self._dtype), self._eye[state]))
        return {"env": env_obs, "machine": self._eye[state].copy()}

    def _valuations(self, infos) -> np.ndarray:
        try:
            return self.labeller.valuation_ids(self.labeller.batch_values(infos))
        except KeyError as exc:
            raise RmdslError(
                f"a sub-environment's info lacks {exc.args[0]!r}; wrap the sub-environments in a "
                f"StartStateWrapper (make_vec_env does) so that rmdsl fills the task's quantities in"
            ) from None

    def _mark_reset(self, info: dict, vid: int) -> None:
        info["rm_state"] = self.machine.initial
        info["rm_labels"] = self._labels_of(vid)
        info["rm_valuation"] = vid

    # -- VecEnv API ----------------------------------------------------------
    def reset(self) -> VecEnvObs:
        obs = np.asarray(self.venv.reset(), dtype=self._dtype)
        self.reset_infos = [dict(info) for info in self.venv.reset_infos]
        vids = self._valuations(self.reset_infos).tolist()
        for info, vid in zip(self.reset_infos, vids):
            self._mark_reset(info, vid)
        self.states = np.full(self.num_envs, self.machine.initial, dtype=np.int64)
        self._env_obs = obs
        return self._observe(obs, self.states)

    def step_async(self, actions: np.ndarray) -> None:
        if self._env_obs is None:
            raise RmdslError("call reset() before step()")
        check_finite_action(actions)
        self.venv.step_async(clip_action(actions, self._bounds))

    def step_wait(self) -> VecEnvStepReturn:
        obs, env_rewards, env_dones, infos = self.venv.step_wait()
        obs = np.asarray(obs, dtype=self._dtype)
        env_dones = np.asarray(env_dones, dtype=bool)
        infos = list(infos)
        n_terms = len(self._terms)
        u = self.states
        vids = self._valuations(infos)
        # An explicit row count: reshape(-1, 0) is ambiguous for tasks without reward terms.
        terms = np.array([[info[t] for t in self._terms] for info in infos], dtype=np.float64).reshape(len(infos), n_terms)
        try:
            u2, rewards = self.tables.step(u, vids, terms)
        except ValueError:
            bad = int(np.flatnonzero(self.tables.next_state[u, vids] < 0)[0])
            raise RmdslError(
                f"sub-env {bad}: labels {self.labeller.labels(int(vids[bad]))} violate the task's domain "
                f"constraints ({[c.description for c in self.task.constraints]}); the machine states are "
                f"left at {u.tolist()}"
            ) from None
        u2 = u2.astype(np.int64)
        machine_dones = self.tables.terminal[u2]
        dones = env_dones | machine_dones
        if self._env_end and env_dones.any():
            # reward env_end: the env ended by itself (not its time limit) while the machine did not.
            own_end = env_dones & ~machine_dones & ~np.array([bool(i.get("TimeLimit.truncated", False)) for i in infos])
            rewards = rewards + self._env_end * own_end
        # The env's last observation of a sub-env that ended (before its reset).
        final: dict[int, np.ndarray] = {}
        if dones.any():
            self.reset_infos = list(self.reset_infos)
            venv_reset_infos = self.venv.reset_infos
            for i in np.flatnonzero(env_dones).tolist():
                final[i] = infos[i]["terminal_observation"]
                self.reset_infos[i] = dict(venv_reset_infos[i])
            # Sub-envs the machine ended but the environment did not: reset them
            # here, as SB3 resets those whose environment ends.
            own = np.flatnonzero(machine_dones & ~env_dones).tolist()
            if own:
                for i, (reset_obs, reset_info) in zip(own, self.venv.env_method("reset", indices=own)):
                    final[i] = obs[i].copy()
                    obs[i] = reset_obs
                    self.reset_infos[i] = dict(reset_info)
            done_idx = sorted(final)
            for i, vid in zip(done_idx, self._valuations([self.reset_infos[i] for i in done_idx]).tolist()):
                self._mark_reset(self.reset_infos[i], vid)
        prev = self._env_obs
        u_list, u2_list, vid_list = u.tolist(), u2.tolist(), vids.tolist()
        reward_list, term_rows = rewards.tolist(), terms.tolist()
        env_done_list, machine_done_list = env_dones.tolist(), machine_dones.tolist()
        labels_of = self._labels
        for i, info in enumerate(infos):
            vid = vid_list[i]
            truncated = bool(info.get("TimeLimit.truncated", False))
            info["rm_env_terminated"] = env_done_list[i] and not truncated
            last = final.get(i) if final else None
            if last is None:
                info["rm_env_next_obs"] = obs[i]
            else:
                info["terminal_observation"] = self._observe_one(last, u2_list[i])
                info["TimeLimit.truncated"] = truncated and not machine_done_list[i]
                info["rm_env_next_obs"] = last
            info["rm_state"] = u_list[i]
            info["rm_next_state"] = u2_list[i]
            info["rm_labels"] = (labels_of.get(vid) or self._labels_of(vid)) if vid else ()
            info["rm_valuation"] = vid
            info["rm_terms"] = term_rows[i]
            info["rm_env_obs"] = prev[i]
            info["rm_reward"] = reward_list[i]
            if "env_reward" not in info:  # no StartStateWrapper: SB3's float32 copy is all there is
                info["env_reward"] = float(env_rewards[i])
        self.states = np.where(dones, self.machine.initial, u2)
        self._env_obs = obs
        return self._observe(obs, self.states), rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()


def _bare_env_fn(target: str, steps: int, kwargs: dict, task: Task, apply_start: bool, seed: int | None, rank: int):
    def make() -> gym.Env:
        env = StartStateWrapper(make_base_env(target, steps, kwargs), task, env_id=target, apply_start=apply_start)
        if seed is not None:
            env.action_space.seed(seed + rank)
        return env

    return make


def _machine_env_fn(
    target: str, steps: int, kwargs: dict, task: Task, obs_mode: str, apply_start: bool, seed: int | None, rank: int
):
    def make() -> gym.Env:
        env = make_base_env(target, steps, kwargs)
        try:
            wrapped = RewardMachineEnv(env, task, env_id=target, obs_mode=obs_mode, apply_start=apply_start)
        except Exception:
            env.close()
            raise
        if seed is not None:
            wrapped.action_space.seed(seed + rank)
        return wrapped

    return make


def make_vec_env(
    task: str | Path | Task,
    n_envs: int,
    *,
    vec_cls: type[VecEnv] = DummyVecEnv,
    env_id: str | None = None,
    seed: int | None = None,
    batched: bool = True,
    env_kwargs: dict | None = None,
    max_episode_steps: int | None = None,
    obs_mode: str = "flat",
    apply_start: bool = True,
    vec_env_kwargs: dict | None = None,
) -> VecEnv:
    """A vector env of ``n_envs`` copies of a task's reward-machine environment.

    Args:
        task: A task file path, a compiled task or a registered rmdsl id.
        n_envs: Number of sub-environments.
        vec_cls: ``DummyVecEnv`` or ``SubprocVecEnv`` (or another SB3 VecEnv
            taking a list of env functions).
        env_id: Override the task's environment binding.
        seed: Sub-env ``i`` is reset with seed ``seed + i`` first (SB3's
            convention), and its action space seeded likewise.
        batched: ``True``: a :class:`RewardMachineVecEnv` over bare envs, the
            machine stepped for all at once. ``False``: a ``vec_cls`` of
            :class:`RewardMachineEnv`. Both give the same transitions.
        env_kwargs: Extra or overriding keyword arguments for ``gymnasium.make``.
        max_episode_steps: Override the task's time limit.
        obs_mode: ``"flat"`` or ``"dict"``.
        apply_start: Apply the task's start distribution at every reset.
        vec_env_kwargs: Keyword arguments for ``vec_cls`` (e.g.
            ``{"start_method": "fork"}``).

    Raises:
        RmdslError: Bad task or environment, or the environment lacks a
            quantity the task needs.
    """
    if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
        raise RmdslError(f"n_envs must be a whole number >= 1, got {n_envs!r}")
    t, override = resolve(task)
    target, steps, kwargs = env_settings(t, override, env_id, env_kwargs, max_episode_steps)
    # Fail in this process, with a clear message, before any worker starts.
    task_quantity_keys(t, target)
    # Guards do not survive pickling into worker processes; the tables they
    # were tabulated into (what the wrappers use) do, once computed.
    _ = t.machine.tables
    if batched:
        fns: list[Callable[[], gym.Env]] = [
            _bare_env_fn(target, steps, kwargs, t, apply_start, seed, i) for i in range(n_envs)
        ]
    else:
        fns = [_machine_env_fn(target, steps, kwargs, t, obs_mode, apply_start, seed, i) for i in range(n_envs)]
    venv = vec_cls(fns, **(vec_env_kwargs or {}))
    try:
        if batched:
            venv = RewardMachineVecEnv(venv, t, env_id=target, obs_mode=obs_mode, apply_start=apply_start)
        if seed is not None:
            venv.seed(seed)
    except Exception:
        venv.close()
        raise
    return venv

