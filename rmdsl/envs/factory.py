"""``make_env``: a task file (or task) in, a wrapped Gymnasium environment out."""

from __future__ import annotations

import numbers
from pathlib import Path

import gymnasium as gym

from rmdsl.compiler.shipped import is_task_id, resolve
from rmdsl.compiler.task import Task
from rmdsl.envs.mujoco_warnings import route_mujoco_warnings
from rmdsl.envs.wrapper import RewardMachineEnv
from rmdsl.errors import RmdslError
from rmdsl.extras import missing_extra


def make_base_env(
    target: str,
    max_episode_steps: int,
    kwargs: dict,
) -> gym.Env:
    """``gymnasium.make(target)`` with a time limit, its errors as :class:`RmdslError`."""
    check_env_kwargs(target, kwargs)
    route_mujoco_warnings()
    try:
        return gym.make(target, max_episode_steps=max_episode_steps, **kwargs)
    except RmdslError:
        raise
    except ModuleNotFoundError as exc:
        # An environment of an optional package (MiniGrid's): name the extra that brings it.
        raise RmdslError(f"cannot make environment {target!r}: {missing_extra(exc) or exc}") from None
    except gym.error.Error as exc:
        raise RmdslError(f"cannot make environment {target!r}: {exc}") from None
    except TypeError as exc:
        raise RmdslError(f"bad keyword arguments for {target!r}: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - the env's own constructor, fed the task's settings
        # ValueError, ZeroDivisionError (frame_skip = 0), OverflowError, a missing xml_file, ...:
        # the user's env settings, not a bug in rmdsl; say which settings were used.
        shown = ", ".join(f"{k} = {v!r}" for k, v in kwargs.items()) or "no settings"
        raise RmdslError(f"cannot make environment {target!r} with {shown}: {type(exc).__name__}: {exc}") from None


#: Numeric env settings beyond this magnitude only overflow inside the simulator.
MAX_ENV_NUMBER = 1e12


def check_env_kwargs(target: str, kwargs: dict) -> None:
    """Checks env settings against the kinds of the env constructor's defaults.

    Gymnasium's envs check few of their arguments, and a wrong kind fails only
    at the first reset or step (``ctrl_cost_weight = "abc"``), a huge number
    as an overflow there (``reset_noise_scale = 1e308``). A setting whose
    default is a number must be a finite number of magnitude at most
    :data:`MAX_ENV_NUMBER`; one whose default is a Boolean or text must be one.

    Raises:
        RmdslError: Naming the setting, the kind expected and the value.
    """
    import inspect

    try:
        spec = gym.spec(target)
        creator = spec.entry_point if callable(spec.entry_point) else gym.envs.registration.load_env_creator(spec.entry_point)
        params = inspect.signature(creator).parameters
    except Exception:  # noqa: BLE001 - unknown ids are reported by gym.make itself
        return
    for key, value in kwargs.items():
        p = params.get(key)
        if p is None or p.default is inspect.Parameter.empty or p.default is None:
            continue
        default = p.default
        if isinstance(default, bool):
            ok, kind = isinstance(value, bool), "true or false"
        elif isinstance(default, (int, float)):
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) and abs(value) <= MAX_ENV_NUMBER
            kind = f"a finite number of magnitude at most {MAX_ENV_NUMBER:g}"
        elif isinstance(default, str):
            ok, kind = isinstance(value, str), "text"
        else:
            continue
        if not ok:
            raise RmdslError(f"env setting {key} of {target!r} must be {kind}, got {value!r}")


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
    if "render_mode" in task.env_kwargs:
        # A window ("human") aborts the process without a display; rmc eval --video picks rgb_array itself.
        raise RmdslError(f"{task.filename or task.name}: render_mode is not a setting of the env block; "
                         "rmc eval --video renders offscreen by itself")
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
