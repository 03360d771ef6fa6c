"""``make_env``: a task file (or task) in, a wrapped Gymnasium environment out."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym

from rmdsl.compiler.task import Task, load_task
from rmdsl.envs.wrapper import RewardMachineEnv
from rmdsl.errors import RmdslError


def resolve_task(task: str | Path | Task) -> Task:
    """A compiled task from a task, a task-file path or a registered rmdsl id."""
    if isinstance(task, Task):
        return task
    text = str(task)
    if text.startswith("rmdsl/") and not Path(text).exists():
        from rmdsl.envs.registration import task_for_id

        return task_for_id(text)
    return load_task(text)


def make_env(
    task: str | Path | Task,
    *,
    env_id: str | None = None,
    env_kwargs: dict | None = None,
    max_episode_steps: int | None = None,
    obs_mode: str = "flat",
    apply_start: bool = True,
    render_mode: str | None = None,
) -> RewardMachineEnv:
    """Builds the reward-machine environment of a task.

    Args:
        task: A task file path, a compiled :class:`Task`, or a registered id
            such as ``"rmdsl/HalfCheetah-Task1-v0"``.
        env_id: Override the task's environment binding (e.g. run a cheetah
            task on ``"rmdsl/PointMass1D-v0"``).
        env_kwargs: Extra or overriding keyword arguments for ``gymnasium.make``.
        max_episode_steps: Override the task's time limit.
        obs_mode: ``"flat"`` or ``"dict"`` observations.
        apply_start: Apply the task's start distribution at each reset.
        render_mode: Passed to ``gymnasium.make``.

    Raises:
        RmdslError: The environment lacks a quantity the task needs (the
            message names it and what is available), or cannot be made.
    """
    t = resolve_task(task)
    target = env_id or t.env_id
    kwargs = dict(t.env_kwargs)
    kwargs.update(env_kwargs or {})
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    steps = max_episode_steps or t.max_episode_steps
    if target.startswith("rmdsl/"):
        import rmdsl.envs.registration  # noqa: F401 - registers the base ids
    try:
        env = gym.make(target, max_episode_steps=steps, **kwargs)
    except gym.error.Error as exc:
        raise RmdslError(f"cannot make environment {target!r}: {exc}") from None
    except TypeError as exc:
        raise RmdslError(f"bad keyword arguments for {target!r}: {exc}") from None
    try:
        return RewardMachineEnv(env, t, env_id=target, obs_mode=obs_mode, apply_start=apply_start)
    except Exception:
        env.close()
        raise
