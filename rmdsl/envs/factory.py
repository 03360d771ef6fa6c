"""``make_env``: a task file (or task) in, a wrapped Gymnasium environment out."""

from __future__ import annotations

import numbers
from pathlib import Path

import gymnasium as gym

from rmdsl.compiler.shipped import SHIPPED_TASKS, is_task_id, load_shipped, shipped_task
from rmdsl.compiler.task import Task, load_task
from rmdsl.envs.wrapper import RewardMachineEnv
from rmdsl.errors import RmdslError


def resolve_task(task: str | Path | Task) -> Task:
    """A compiled task from a task, a task-file path or a registered rmdsl id."""
    return resolve(task)[0]


def resolve(task: str | Path | Task) -> tuple[Task, str | None]:
    """The compiled task and, for a registered id, the environment it runs on.

    Raises:
        RmdslError: ``task`` looks like an rmdsl id but is not a registered one.
        SourceError: Problems in the task file.
    """
    if isinstance(task, Task):
        return task, None
    text = str(task)
    if is_task_id(text):
        return load_shipped(text), shipped_task(text).env_id
    return load_task(text), None


def registered_env_override(task: str) -> str | None:
    """The environment a registered task id runs on, when it overrides its task file's (else ``None``)."""
    if not is_task_id(task) or task not in SHIPPED_TASKS:
        return None
    return SHIPPED_TASKS[task].env_id


def make_base_env(
    target: str,
    max_episode_steps: int,
    kwargs: dict,
) -> gym.Env:
    """``gymnasium.make(target)`` with a time limit, its errors as :class:`RmdslError`."""
    if target.startswith("rmdsl/"):
        import rmdsl.envs.registration  # noqa: F401 - registers the base ids
    try:
        return gym.make(target, max_episode_steps=max_episode_steps, **kwargs)
    except gym.error.Error as exc:
        raise RmdslError(f"cannot make environment {target!r}: {exc}") from None
    except TypeError as exc:
        raise RmdslError(f"bad keyword arguments for {target!r}: {exc}") from None


def env_settings(
    task: Task,
    override: str | None,
    env_id: str | None,
    env_kwargs: dict | None,
    max_episode_steps: int | None,
    render_mode: str | None = None,
) -> tuple[str, int, dict]:
    """The environment id, time limit and ``gymnasium.make`` keyword arguments of a task."""
    target = env_id or override or task.env_id
    kwargs = dict(task.env_kwargs)
    kwargs.update(env_kwargs or {})
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    if max_episode_steps is None:
        return target, task.max_episode_steps, kwargs
    # 0 used to mean "the task's limit" by accident; a limit is a positive whole number.
    if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, numbers.Integral) or max_episode_steps < 1:
        raise RmdslError(f"max_episode_steps must be a whole number >= 1 or None (the task's max_steps), got {max_episode_steps!r}")
    return target, int(max_episode_steps), kwargs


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
            task on ``"rmdsl/PointMass1D-v0"``). A registered id brings its
            own binding (``rmdsl/Point1D-Task1-v0`` runs on the point mass).
        env_kwargs: Extra or overriding keyword arguments for ``gymnasium.make``.
        max_episode_steps: Override the task's time limit.
        obs_mode: ``"flat"`` or ``"dict"`` observations.
        apply_start: Apply the task's start distribution at each reset.
        render_mode: Passed to ``gymnasium.make``.

    Raises:
        RmdslError: The environment lacks a quantity the task needs (the
            message names it and what is available), or cannot be made.
    """
    t, override = resolve(task)
    target, steps, kwargs = env_settings(t, override, env_id, env_kwargs, max_episode_steps, render_mode)
    env = make_base_env(target, steps, kwargs)
    # A name is passed on so the wrapper's spec records it (a path absolutely, so
    # `spec.make()` works from another folder).
    given = t if isinstance(task, Task) else str(task) if is_task_id(str(task)) else str(Path(task).resolve())
    try:
        return RewardMachineEnv(env, given, env_id=target, obs_mode=obs_mode, apply_start=apply_start)
    except Exception:
        env.close()
        raise
