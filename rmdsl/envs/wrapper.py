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

Finite actions go to the environment unchanged: MuJoCo clamps controls to
their ranges, the point mass clips them. Either way the machine moves on the
labels of the state the environment actually reached. Actions holding NaN or
an infinity are refused with :class:`InvalidActionError` (a ``ValueError``
and an :class:`~rmdsl.errors.RmdslError`) before the environment sees them,
on every environment alike: MuJoCo would replace such a control vector by
zeros with a warning and report a NaN control penalty, so the machine's
reward would silently become NaN, while the point mass raises. Refusing is
the safer choice: a policy that outputs NaN is broken, and training on it
would only spread the NaN. An exception from the environment's ``step`` (or
a refused action) leaves the machine and the environment where they were.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from rmdsl.compiler.task_data import Task
from rmdsl.envs.adapters import EnvAdapter
from rmdsl.envs.labelling import Labeller
from rmdsl.envs.start import check_placeable, reset_to_start
from rmdsl.errors import RmdslError

OBS_MODES = ("flat", "dict")


class InvalidActionError(RmdslError, ValueError):
    """An action the environment must not receive: non-finite values, or a discrete action that is no integer.

    A ``ValueError`` too, as Gymnasium environments raise for bad actions.
    """


_isfinite = math.isfinite


def _shown(values: list) -> str:
    text = repr(values)
    return text if len(text) <= 200 else text[:190] + " ...]"


def missing_term(env_id: str, term: str, info) -> RmdslError:
    """The error for a reward term the step's ``info`` lacks, naming the keys it has."""
    have = ", ".join(sorted(str(k) for k in info if not str(k).startswith("rm_"))) or "nothing"
    return RmdslError(f"the task's reward term {term!r} is not in {env_id}'s step info; its info has: {have}")


def check_finite_action(action: Any) -> None:
    """Refuses an action holding NaN or an infinity (integer actions always pass).

    Raises:
        InvalidActionError: Naming the action.
    """
    a = action if type(action) is np.ndarray else np.asarray(action)
    kind = a.dtype.kind
    if kind == "f":
        # On the hot path: for the few values of an action, Python's isfinite
        # over a list is several times cheaper than np.isfinite(a).all().
        if all(map(_isfinite, a.tolist() if a.ndim == 1 else a.ravel().tolist())):
            return
    elif kind != "c":
        return
    raise InvalidActionError(
        f"action {_shown(a.ravel().tolist())} is not finite: rmdsl refuses NaN, infinite (and complex) actions "
        f"(the machine and the environment are left as they were)"
    )


def action_bounds(space: gym.Space) -> tuple[np.ndarray, np.ndarray] | None:
    """The bounds actions are clipped to (a float ``Box``'s), or ``None`` for other spaces."""
    if isinstance(space, gym.spaces.Box) and space.dtype.kind == "f":
        return space.low.astype(np.float64), space.high.astype(np.float64)
    return None


def clip_action(action: np.ndarray, bounds: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
    """``action`` inside the action space: every env alike, where MuJoCo's would charge the control cost on
    the unclipped value (``1e308`` gave a reward of ``-inf``) and the point mass clipped."""
    if bounds is None:
        return action
    low, high = bounds
    a = np.asarray(action)
    if a.shape[-low.ndim:] != low.shape:
        return action  # the env says what is wrong with its shape
    if (a >= low).all() and (a <= high).all():
        return action
    return np.clip(a, low, high).astype(a.dtype if a.dtype.kind == "f" else np.float32)


def _checked_action(action: Any, low: list[float] | None, high: list[float] | None) -> Any:
    """The scalar env's hot path: :func:`check_finite_action` and :func:`clip_action` in one pass over the values.

    For the few values of one action, Python comparisons over a list cost a
    fraction of numpy's array comparisons (this runs once per env step).
    """
    a = action if type(action) is np.ndarray else np.asarray(action)
    if a.dtype.kind != "f":
        check_finite_action(a)  # complex refused, integers pass
        return action
    values = a.tolist() if a.ndim == 1 else a.ravel().tolist()
    if not all(map(_isfinite, values)):
        check_finite_action(a)  # raises, naming the action
    if low is None or len(values) != len(low):
        return action  # not a float Box, or the env says what is wrong with the shape
    for v, lo, hi in zip(values, low, high):
        if v < lo or v > hi:
            return np.clip(a, low, high).astype(a.dtype)
    return action


class RewardMachineEnv(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Wraps an environment with a task's reward machine.

    Args:
        env: The environment (usually with a ``TimeLimit``).
        task: The compiled task, or a registered id / task-file path naming
            it. A name is what the wrapper records in its Gymnasium spec, so
            ``env.spec.to_json()`` works; a :class:`Task` is recorded as it is
            (picklable, compared by its source, but not JSON).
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
    ``info`` after :meth:`reset` holds ``rm_state``, ``rm_labels`` and
    ``rm_valuation`` of the start state (the labels at reset are reported but
    not consumed).
    """

    def __init__(
        self,
        env: gym.Env,
        task: Task | str,
        env_id: str | None = None,
        obs_mode: str = "flat",
        apply_start: bool = True,
    ) -> None:
        # Recorded so that ``env.spec.make()`` (and Gymnasium's checker) can rebuild it.
        gym.utils.RecordConstructorArgs.__init__(
            self, task=task, env_id=env_id, obs_mode=obs_mode, apply_start=apply_start
        )
        super().__init__(env)
        if not isinstance(task, Task):
            from rmdsl.compiler.shipped import resolve_task

            task = resolve_task(task)
        if obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {OBS_MODES}, got {obs_mode!r}")
        inner = env
        while isinstance(inner, gym.Wrapper):
            # A machine around a machine: usually a task id given where an environment id belongs.
            if isinstance(inner, RewardMachineEnv):
                raise RmdslError(
                    f"{env_id or 'the environment'} already runs a reward machine (a task id?); "
                    f"run a task on an environment id such as rmdsl/PointMass1D-v0"
                )
            inner = inner.env
        if not isinstance(env.observation_space, gym.spaces.Box) or len(env.observation_space.shape) != 1:
            raise RmdslError(f"RewardMachineEnv needs a flat Box observation space, got {env.observation_space}")
        self.task = task
        self.machine = task.machine
        self.tables = self.machine.tables
        self.obs_mode = obs_mode
        self.apply_start = apply_start and bool(task.start)
        self._start = tuple(task.start) if self.apply_start else ()
        self.adapter = EnvAdapter(env, env_id or task.env_id, task, start=self.apply_start)
        self.quantity_keys = self.adapter.quantity_keys
        self.labeller = Labeller(task, self.quantity_keys)
        check_placeable(self.adapter, self._start)
        # Quantities rmdsl computes (a body's position, an element of the observation) go into info
        # after every step, before labelling reads it; None when every quantity is an info key. Bound
        # to the env's arrays at each reset.
        self._fill = self.adapter.reader.fill if self.adapter.reader.computes else None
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
        self._flat = obs_mode == "flat"
        self._onehots = [self._eye[u].copy() for u in range(n)]
        # The hot path looks (state, valuation) up in a memo of plain Python
        # values built lazily from the tables (cheaper than numpy indexing).
        self._next = self.tables.next_state
        self._const = self.tables.reward_constant
        self._coef = self.tables.reward_coef
        self._width = self._next.shape[1]
        self._steps: dict[int, tuple] = {}
        self._terminal = frozenset(self.machine.terminal)
        self._env_end = float(task.env_end)
        bounds = action_bounds(env.action_space)
        self._low, self._high = (None, None) if bounds is None else (bounds[0].ravel().tolist(), bounds[1].ravel().tolist())
        self._compares = self.labeller.thresholds
        self._more_labels = not self.labeller.thresholds_only
        self._one_term = len(self._terms) == 1
        self._term0 = self._terms[0] if self._terms else None
        self.state = self.machine.initial
        self._env_obs: np.ndarray | None = None

    # -- pickling -------------------------------------------------------------
    #: Built from the task: compiled predicates are closures, so they are rebuilt rather than pickled.
    _FROM_TASK = ("labeller", "_compares", "_steps", "_fill")

    def __getstate__(self) -> dict:
        # A pickled env (vector envs with subprocesses send them) carries its task as source text
        # (a Task pickles so) and its state; the labelling is compiled again on loading.
        return {k: v for k, v in self.__dict__.items() if k not in self._FROM_TASK}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.labeller = Labeller(self.task, self.quantity_keys)
        self._compares = self.labeller.thresholds
        self._steps = {}
        self._fill = self.adapter.reader.fill if self.adapter.reader.computes else None

    # -- helpers ------------------------------------------------------------
    def observation(self, env_obs: np.ndarray, state: int) -> Any:
        """The wrapped observation for an env observation and a machine state."""
        if self._flat:
            return np.concatenate((env_obs, self._onehots[state]))
        return {"env": env_obs, "machine": self._eye[state].copy()}

    def split_observation(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Splits flat observations (``[..., d + n]``) into env part and one-hot part."""
        return obs[..., : -self.num_states], obs[..., -self.num_states :]

    def _transition(self, u: int, vid: int) -> tuple:
        """``(next state, constant reward, term coefficients, terminal, labels, one-hot)`` of a step."""
        u2 = int(self._next[u, vid])
        if u2 < 0:
            raise RmdslError(
                f"labels {self.labeller.labels(vid)} violate the task's domain constraints "
                f"({[c.description for c in self.task.constraints]}); the machine state is left at {u}"
            )
        entry = (
            u2,
            float(self._const[u, vid]),
            tuple(float(c) for c in self._coef[:, u, vid]),
            u2 in self._terminal,
            self.labeller.labels(vid) if vid else (),
            self._onehots[u2],
        )
        self._steps[u * self._width + vid] = entry
        return entry

    # -- gym API ------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = reset_to_start(self.env, self.adapter, self._start, seed=seed, options=options)
        if self._fill is not None:
            self._fill = self.adapter.reader.step_function()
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
        action = _checked_action(action, self._low, self._high)
        obs, env_reward, env_terminated, truncated, info = self.env.step(action)
        if self._fill is not None:
            self._fill(info, obs)
        u = self.state
        vid = 0
        try:
            # The labeller's fast path, inlined: the plan's thresholds (`quantity <op> constant`).
            for bit, key, op, c in self._compares:
                if op(info[key], c):
                    vid |= bit
            if self._more_labels:
                vid |= self.labeller.info_valuation(info, compares=False)
        except KeyError:
            # An info key the env does not report: its fallback source, or a located error naming what info has.
            self.adapter.reader.fill(info, obs)
            self.adapter.reader.check_step_info(info)
            vid = self.labeller.info_valuation(info)
        u2, reward, coefs, machine_done, labels, onehot = (
            self._steps.get(u * self._width + vid) or self._transition(u, vid)
        )
        try:
            if self._one_term:
                value = float(info[self._term0])
                terms = [value]
                reward += coefs[0] * value
            else:
                terms = [float(info[t]) for t in self._terms]
                for c, value in zip(coefs, terms):
                    reward += c * value
        except KeyError as exc:
            raise missing_term(self.adapter.env_id, exc.args[0], info) from None
        self.state = u2
        env_terminated = bool(env_terminated)
        if env_terminated and not machine_done:
            reward += self._env_end
        info["rm_state"] = u
        info["rm_next_state"] = u2
        info["rm_labels"] = labels
        info["rm_valuation"] = vid
        info["rm_terms"] = terms
        info["rm_env_obs"] = self._env_obs
        info["rm_env_next_obs"] = obs
        info["rm_env_terminated"] = env_terminated
        info["rm_reward"] = reward
        info["env_reward"] = float(env_reward)
        self._env_obs = obs
        if self._flat:
            out = np.concatenate((obs, onehot))
        else:
            out = {"env": obs, "machine": onehot.copy()}
        return out, reward, env_terminated or machine_done, bool(truncated), info
