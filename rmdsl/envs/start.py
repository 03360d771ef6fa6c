"""Start states: the task's start distribution, applied at every reset.

:func:`reset_to_start` is the one place a reset happens for a task: the
environment resets (with the seed), then the start position is drawn from the
environment's own ``np_random`` and the robot is placed there, and the reset
``info`` is completed with the quantities the task reads. The single-env
wrapper (:class:`~rmdsl.envs.wrapper.RewardMachineEnv`) calls it directly;
vector envs whose machine runs batched (:class:`~rmdsl.envs.vec.RewardMachineVecEnv`)
wrap each bare sub-environment with :class:`StartStateWrapper`. Both draw the
same numbers in the same order, so they give the same episodes for a seed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import gymnasium as gym
import numpy as np

from rmdsl.compiler.task_data import StartSpec, Task
from rmdsl.envs.adapters import EnvAdapter
from rmdsl.errors import RmdslError


def draw_start(start: Sequence[StartSpec], rng: np.random.Generator) -> dict[str, float]:
    """A start position (quantity -> value) drawn from ``start`` with ``rng``."""
    out = {}
    for s in start:
        out[s.quantity] = float(s.low if s.distribution == "fixed" else rng.uniform(s.low, s.high))
    return out


def _describe(s: StartSpec) -> str:
    return f"{s.quantity} = {s.low:g}" if s.distribution == "fixed" else f"{s.quantity} ~ uniform({s.low:g}, {s.high:g})"


def check_placeable(adapter: EnvAdapter, start: Sequence[StartSpec]) -> None:
    """Fails when ``start`` is set but rmdsl cannot place the robot there in the environment.

    Checked when the wrapper is made, so that a start the environment cannot
    take is a clear error before the first reset, not a crash at one.

    Raises:
        RmdslError: The environment is neither the point mass nor a MuJoCo
            env, it has no such position axis (``y`` on a line), or the start
            range leaves the environment's bounds (the point mass's walls).
    """
    if not start:
        return
    if not adapter.can_place():
        raise RmdslError(
            f"the task sets a start distribution but rmdsl cannot place the robot in {adapter.env_id}"
        )
    axes = adapter.placeable()
    bounds = adapter.position_bounds()
    for s in start:
        if s.quantity not in axes:
            along = f"can only be placed along {', '.join(axes)}" if axes else "cannot be placed along any position quantity"
            raise RmdslError(
                f"the task's start {_describe(s)} sets {s.quantity!r}, but {adapter.env_id} {along} "
                f"(a start needs a qpos[i] source, or a body's or site's x, y or z moved by a free or slide joint)"
            )
        if not (math.isfinite(s.low) and math.isfinite(s.high)):
            raise RmdslError(f"the task's start {_describe(s)} must have finite bounds")
        if bounds is not None and (s.low < bounds[0] or s.high > bounds[1]):
            raise RmdslError(
                f"the task's start {_describe(s)} leaves {adapter.env_id}'s arena: positions must lie in "
                f"[{bounds[0]:g}, {bounds[1]:g}] (choose a start inside it, or another --env-id)"
            )
    walls_near = getattr(adapter.base, "walls_near", None)  # a maze (rmdsl.envs.maze.MazeDomain)
    by_axis = {s.quantity: s for s in start}
    if callable(walls_near) and "x" in by_axis and "y" in by_axis:
        x, y = by_axis["x"], by_axis["y"]
        hit = walls_near((x.low, y.low), (x.high, y.high))
        if hit:
            cells = ", ".join(f"row {i} col {j} (centre {cx:g}, {cy:g})" for i, j, cx, cy in hit[:4])
            more = f" and {len(hit) - 4} more" if len(hit) > 4 else ""
            raise RmdslError(
                f"the task's start {_describe(x)}, {_describe(y)} puts the robot into walls of {adapter.env_id}'s "
                f"maze: {cells}{more} (choose a start inside free cells, away from their walls by the robot's size)"
            )


def reset_to_start(
    env: gym.Env,
    adapter: EnvAdapter,
    start: Sequence[StartSpec],
    *,
    seed: int | None = None,
    options: dict | None = None,
) -> tuple[np.ndarray, dict]:
    """Resets ``env``, places the robot at a start drawn from ``start`` and completes ``info``.

    Returns:
        The observation and the reset ``info`` (holding the ``info`` key of
        every quantity the adapter reads).
    """
    obs, info = env.reset(seed=seed, options=options)
    if start:
        obs, info = adapter.place(draw_start(start, env.unwrapped.np_random))
    adapter.complete_info(info, obs)
    return obs, info


class StartStateWrapper(gym.Wrapper):
    """Applies a task's start distribution at every reset of a bare environment.

    Used under a vector env whose machine runs batched, where the machine
    wrapper cannot reach the simulators of the sub-environments (they may live
    in other processes). Besides placing the robot it makes ``info`` hold what
    the batched machine reads: the task's quantities (filled from the
    simulator where ``info`` lacks them, as at reset) and ``env_reward``, the
    environment's reward at full precision (SB3 vector envs keep rewards as
    float32).

    Args:
        env: The bare environment (a ``TimeLimit`` inside is fine).
        task: The compiled task (its start distribution and quantities).
        env_id: The id ``env`` was made from (default: the task's).
        apply_start: ``False`` keeps the environment's own start state.

    Raises:
        RmdslError: The environment lacks a quantity the task needs, or the
            task sets a start the environment cannot be placed at.
    """

    def __init__(self, env: gym.Env, task: Task, env_id: str | None = None, apply_start: bool = True) -> None:
        super().__init__(env)
        self.start: tuple[StartSpec, ...] = tuple(task.start) if apply_start else ()
        self.adapter = EnvAdapter(env, env_id or task.env_id, task, start=bool(self.start))
        self.quantity_keys = self.adapter.quantity_keys
        check_placeable(self.adapter, self.start)
        self._reader = self.adapter.reader
        self._info_keys = tuple(self.quantity_keys.values())

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        return reset_to_start(self.env, self.adapter, self.start, seed=seed, options=options)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        reader = self._reader
        if reader.computes or any(k not in info for k in self._info_keys):
            reader.fill(info, obs)
            reader.check_step_info(info)
        info["env_reward"] = float(reward)
        return obs, reward, terminated, truncated, info
