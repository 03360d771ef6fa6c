"""The Gymnasium wrapper that runs a reward machine alongside an environment.

The observation is the environment's observation plus a one-hot encoding of
the machine state; the reward comes from the machine alone (env reward terms
such as the control penalty are read from ``info``). The machine moves on the
labels of each *new* state, as in the original reward-machine code: the labels
at reset are reported but not consumed.

Termination and truncation are kept apart, since off-policy bootstrapping
depends on it: ``terminated`` when the machine reaches a terminal state or the
environment itself terminates (e.g. the Ant's unhealthy end), ``truncated``
only from the time limit.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from rmdsl.compiler.task import Task
from rmdsl.envs.adapters import EnvAdapter
from rmdsl.envs.labelling import Labeller
from rmdsl.errors import RmdslError

OBS_MODES = ("flat", "dict")


class RewardMachineEnv(gym.Wrapper):
    """Wraps an environment with a task's reward machine.

    Args:
        env: The environment (usually with a ``TimeLimit``).
        task: The compiled task.
        env_id: The id ``env`` was made from (to look up its quantities).
        obs_mode: ``"flat"`` (one ``Box``) or ``"dict"`` (``{"env", "machine"}``).
        apply_start: Draw the start position from the task's start
            distribution at every reset.

    ``info`` after :meth:`step` holds ``rm_state`` and ``rm_next_state`` (the
    machine state before and after), ``rm_labels`` (true propositions),
    ``rm_valuation`` (their valuation id), ``rm_terms`` (the env reward terms,
    in the order of ``machine.reward_terms``), ``rm_env_obs`` and
    ``rm_env_next_obs`` (observations without the one-hot part),
    ``rm_env_terminated`` (the environment's own termination), ``rm_reward``
    and ``env_reward`` — enough to recompute the step for any machine state.
    """

    def __init__(
        self,
        env: gym.Env,
        task: Task,
        env_id: str | None = None,
        obs_mode: str = "flat",
        apply_start: bool = True,
    ) -> None:
        super().__init__(env)
        if obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {OBS_MODES}, got {obs_mode!r}")
        if not isinstance(env.observation_space, gym.spaces.Box) or len(env.observation_space.shape) != 1:
            raise RmdslError(f"RewardMachineEnv needs a flat Box observation space, got {env.observation_space}")
        self.task = task
        self.machine = task.machine
        self.tables = self.machine.tables
        self.obs_mode = obs_mode
        self.adapter = EnvAdapter(env, env_id or task.env_id)
        keys = self.adapter.quantity_keys or {q: q for q in task.quantities}
        for q in task.quantities:
            keys.setdefault(q, q)
        self.adapter.check_quantities(task.quantities, self.machine.reward_terms)
        self.quantity_keys = {q: keys[q] for q in task.quantities}
        self.labeller = Labeller(task, self.quantity_keys)
        self.apply_start = apply_start and bool(task.start)
        if self.apply_start and not self.adapter.can_place():
            raise RmdslError(
                f"the task sets a start distribution but rmdsl cannot place the robot in {self.adapter.env_id}"
            )
        n = self.machine.num_states
        self.num_states = n
        self._eye = np.eye(n, dtype=env.observation_space.dtype)
        self._terms = self.machine.reward_terms
        base = env.observation_space
        if obs_mode == "flat":
            self.observation_space = gym.spaces.Box(
                low=np.concatenate([base.low, np.zeros(n, dtype=base.dtype)]),
                high=np.concatenate([base.high, np.ones(n, dtype=base.dtype)]),
                dtype=base.dtype,
            )
        else:
            self.observation_space = gym.spaces.Dict(
                {"env": base, "machine": gym.spaces.Box(0.0, 1.0, shape=(n,), dtype=base.dtype)}
            )
        # The fast path steps one (state, valuation) with flat tables.
        self._next = self.tables.next_state
        self._const = self.tables.reward_constant
        self._coef = self.tables.reward_coef
        self.state = self.machine.initial
        self._env_obs: np.ndarray | None = None

    # -- helpers ------------------------------------------------------------
    def observation(self, env_obs: np.ndarray, state: int) -> Any:
        """The wrapped observation for an env observation and a machine state."""
        if self.obs_mode == "flat":
            return np.concatenate((env_obs, self._eye[state]))
        return {"env": env_obs, "machine": self._eye[state].copy()}

    def split_observation(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Splits flat observations (``[..., d + n]``) into env part and one-hot part."""
        return obs[..., : -self.num_states], obs[..., -self.num_states :]

    def _start_position(self) -> dict[str, float]:
        rng = self.env.unwrapped.np_random
        out = {}
        for s in self.task.start:
            out[s.quantity] = float(s.low if s.distribution == "fixed" else rng.uniform(s.low, s.high))
        return out

    # -- gym API ------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        if self.apply_start:
            obs, info = self.adapter.place(self._start_position())
        self.adapter.complete_info(info, self.quantity_keys)
        self.state = self.machine.initial
        vid = self.labeller.valuation_id(self.labeller.values(info))
        info["rm_state"] = self.state
        info["rm_labels"] = self.labeller.labels(vid)
        info["rm_valuation"] = vid
        self._env_obs = obs
        return self.observation(obs, self.state), info

    def step(self, action):
        if self._env_obs is None:
            raise RmdslError("call reset() before step()")
        obs, env_reward, env_terminated, truncated, info = self.env.step(action)
        u = self.state
        try:
            values = {q: info[k] for q, k in self.quantity_keys.items()}
        except KeyError:
            self.adapter.complete_info(info, self.quantity_keys)
            values = {q: info[k] for q, k in self.quantity_keys.items()}
        vid = self.labeller.valuation_id(values)
        u2 = int(self._next[u, vid])
        if u2 < 0:
            raise RmdslError(
                f"labels {self.labeller.labels(vid)} violate the task's domain constraints "
                f"({[c.description for c in self.task.constraints]}); the machine state is left at {u}"
            )
        reward = float(self._const[u, vid])
        terms = [float(info[t]) for t in self._terms]
        for i, value in enumerate(terms):
            reward += self._coef[i, u, vid] * value
        self.state = u2
        machine_done = u2 in self.machine.terminal
        info["rm_state"] = u
        info["rm_next_state"] = u2
        info["rm_labels"] = self.labeller.labels(vid) if vid else ()
        info["rm_valuation"] = vid
        info["rm_terms"] = terms
        info["rm_env_obs"] = self._env_obs
        info["rm_env_next_obs"] = obs
        info["rm_env_terminated"] = bool(env_terminated)
        info["rm_reward"] = reward
        info["env_reward"] = float(env_reward)
        self._env_obs = obs
        return self.observation(obs, u2), reward, bool(env_terminated or machine_done), bool(truncated), info
