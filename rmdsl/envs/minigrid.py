"""MiniGrid as an rmdsl domain: flat observations, and the grid's facts as ``info`` keys a domain file declares.

MiniGrid's environments (``minigrid`` on PyPI) observe a dict (the agent's
view as an encoded image, its direction, a mission text) and report nothing
in ``info``. :class:`MiniGridDomain` wraps one so that a reward machine can
run on it through the ordinary declared-quantity mechanism
(:mod:`rmdsl.compiler.quantities`): it gives a flat ``Box`` observation for
the learners, and writes the facts propositions talk about into ``info``
after every reset and step, as plain floats (:data:`INFO_KEYS`), which
``tasks/domains/minigrid.domain`` declares as quantities
(``quantity x = info["agent_x"]``, ...). Nothing else in rmdsl knows about
MiniGrid.

The facts
---------
* ``agent_x``, ``agent_y``: the agent's cell, MiniGrid's ``agent_pos``
  (column and row; the row grows downwards, the outer walls are row and
  column 0); ``agent_dir``: 0 right, 1 down, 2 left, 3 up.
* ``carrying_key``, ``carrying_ball``, ``carrying_box``: 1 while the agent
  carries an object of that type, else 0.
* ``seeing_key``, ``seeing_ball``, ``seeing_box``, ``seeing_door``,
  ``seeing_goal``, ``seeing_lava``: how many such objects the agent's own view
  shows (MiniGrid's partial view, walls occluding unless the env sees through
  them), not counting what it carries.
* ``doors_open``, ``doors_locked``: how many doors of the grid are open, locked.
* ``on_goal``, ``on_lava``: 1 while the agent stands on a goal or lava cell.
  MiniGrid ends the episode on both, so these hold on the last step.

Observations
------------
``observation="full"`` (default): the whole grid encoded as MiniGrid's
``FullyObsWrapper`` encodes it (object type, colour and state per cell, the
agent's cell holding its direction), followed by the type and colour of
the carried object (0 and 0 when none), each channel divided by its largest
value so that every element lies in [0, 1]. ``"view"``: the agent's view,
encoded and scaled alike, followed by a one-hot of its direction. The
mission text is dropped (a task file says what to do).

MiniGrid's own step limit is lifted by the entry points here (the task's
``max_steps`` is the time limit, as on every other domain); its reward is
ignored like every environment's.
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np

from rmdsl.errors import RmdslError
from rmdsl.extras import missing_extra

__all__ = ["INFO_KEYS", "OBSERVATIONS", "MiniGridDomain", "make_minigrid"]

#: Object types whose carrying is reported, and those whose sight is.
CARRIED = ("key", "ball", "box")
SEEN = ("key", "ball", "box", "door", "goal", "lava")
#: Every ``info`` key :class:`MiniGridDomain` writes (see the module docstring).
INFO_KEYS = (
    "agent_x", "agent_y", "agent_dir",
    *(f"carrying_{t}" for t in CARRIED),
    *(f"seeing_{t}" for t in SEEN),
    "doors_open", "doors_locked",
    "on_goal", "on_lava",
)
OBSERVATIONS = ("full", "view")
#: MiniGrid's step limit where the entry points lift it: far beyond any task's ``max_steps``.
NO_STEP_LIMIT = 2**31 - 1


def _constants():
    try:
        from minigrid.core import constants
    except ModuleNotFoundError as exc:
        raise RmdslError(missing_extra(exc) or str(exc)) from None
    return constants


class MiniGridDomain(gym.Wrapper):
    """A MiniGrid environment with a flat observation and its facts in ``info`` (see the module docstring).

    Args:
        env: A MiniGrid environment (its ``unwrapped`` is a ``MiniGridEnv``),
            observing MiniGrid's own dict.
        observation: ``"full"`` or ``"view"``.

    Raises:
        RmdslError: ``env`` is not a MiniGrid environment, or ``observation``
            is unknown.
    """

    def __init__(self, env: gym.Env, observation: str = "full") -> None:
        super().__init__(env)
        c = _constants()
        from minigrid.minigrid_env import MiniGridEnv

        base = env.unwrapped
        if not isinstance(base, MiniGridEnv):
            raise RmdslError(f"MiniGridDomain needs a MiniGrid environment, got {type(base).__name__}")
        if observation not in OBSERVATIONS:
            raise RmdslError(f"observation must be one of {', '.join(OBSERVATIONS)}, got {observation!r}")
        self.observation_kind = observation
        self._types = c.OBJECT_TO_IDX
        self._colours = c.COLOR_TO_IDX
        # Divisors that bring each encoded channel into [0, 1]: type, colour, state (a door's or the agent's direction).
        self._scale = np.array([max(c.OBJECT_TO_IDX.values()), max(c.COLOR_TO_IDX.values()), 3], dtype=np.float32)
        if observation == "full":
            size = base.width * base.height * 3 + 2
        else:
            size = base.agent_view_size * base.agent_view_size * 3 + 4
        self.observation_space = gym.spaces.Box(0.0, 1.0, shape=(size,), dtype=np.float32)
        self._seen = tuple((f"seeing_{t}", c.OBJECT_TO_IDX[t]) for t in SEEN)
        self._doors: tuple = ()

    # -- observation ----------------------------------------------------------
    def _observe(self, obs: dict) -> np.ndarray:
        base = self.env.unwrapped
        if self.observation_kind == "full":
            grid = base.grid.encode()
            x, y = base.agent_pos
            grid[x, y] = (self._types["agent"], self._colours["red"], base.agent_dir)
            carried = base.carrying
            tail = ((self._types[carried.type], self._colours[carried.color]) if carried is not None else (0, 0))
            scaled = (grid.astype(np.float32) / self._scale).ravel()
            extra = np.array(tail, dtype=np.float32) / self._scale[:2]
        else:
            scaled = (obs["image"].astype(np.float32) / self._scale).ravel()
            extra = np.zeros(4, dtype=np.float32)
            extra[base.agent_dir] = 1.0
        return np.concatenate((scaled, extra))

    # -- facts ----------------------------------------------------------------
    def _facts(self, obs: dict, info: dict) -> dict:
        base = self.env.unwrapped
        x, y = base.agent_pos
        info["agent_x"], info["agent_y"], info["agent_dir"] = float(x), float(y), float(base.agent_dir)
        carried = base.carrying.type if base.carrying is not None else None
        for t in CARRIED:
            info[f"carrying_{t}"] = float(carried == t)
        kinds = obs["image"][:, :, 0]
        # The agent's own cell of the view (bottom centre) shows what it carries: not something seen.
        view = base.agent_view_size
        own = kinds[view // 2, view - 1]
        for key, idx in self._seen:
            info[key] = float(np.count_nonzero(kinds == idx) - (own == idx))
        info["doors_open"] = float(sum(d.is_open for d in self._doors))
        info["doors_locked"] = float(sum(d.is_locked for d in self._doors))
        under = base.grid.get(x, y)
        kind = under.type if under is not None else None
        info["on_goal"], info["on_lava"] = float(kind == "goal"), float(kind == "lava")
        return info

    # -- gym API --------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        # Doors never move or vanish: found once per layout (a reset may draw a new one).
        self._doors = tuple(o for o in self.env.unwrapped.grid.grid if o is not None and o.type == "door")
        return self._observe(obs), self._facts(obs, dict(info))

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._observe(obs), reward, terminated, truncated, self._facts(obs, dict(info))


def make_minigrid(minigrid_id: str | None = None, observation: str = "full", *,
                  factory: Callable[..., gym.Env] | None = None, **kwargs) -> gym.Env:
    """Entry point of the ``rmdsl/MiniGrid-*`` ids: a MiniGrid env (by id, or built by ``factory``) in a :class:`MiniGridDomain`.

    MiniGrid's own step limit (``max_steps``) is lifted unless given: the
    task's ``max_steps`` is the time limit.

    Raises:
        RmdslError: ``minigrid`` is not installed (naming the extra).
    """
    _constants()
    import minigrid  # noqa: F401  # registers MiniGrid's ids with Gymnasium

    kwargs.setdefault("max_steps", NO_STEP_LIMIT)
    if factory is not None:
        env = factory(**kwargs)
    else:
        env = gym.make(minigrid_id, disable_env_checker=True, **kwargs)
    return MiniGridDomain(env, observation)
