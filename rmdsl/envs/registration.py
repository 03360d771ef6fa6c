"""Gymnasium ids for the benchmark tasks and the toy point-mass domain.

``import rmdsl`` registers them, so ``gymnasium.make("rmdsl/HalfCheetah-Task1-v0")``
works. The task ids build their environments from the task files shipped with
rmdsl; the point-mass ids run the same task files on the toy domain.
"""

from __future__ import annotations

import functools

import gymnasium as gym

from rmdsl.compiler.task import Task, load_task
from rmdsl.resources import data_path

POINT_MASS_IDS = {"rmdsl/PointMass1D-v0": 1, "rmdsl/PointMass2D-v0": 2}
#: The same with actions in {-1, 0, +1} per axis (for DQN).
DISCRETE_POINT_MASS_IDS = {"rmdsl/PointMass1DDiscrete-v0": 1, "rmdsl/PointMass2DDiscrete-v0": 2}
#: The toy domain moves 0.25 per step at full speed: the benchmark tasks'
#: points (2 apart) are then a few steps apart, which keeps learner tests short.
POINT_MASS_KWARGS = {"max_speed": 2.5, "dt": 0.1, "bounds": 12.0}

#: Registered id -> (task file under tasks/, environment override or None).
TASK_IDS: dict[str, tuple[str, str | None]] = {}
for _i in range(1, 6):
    TASK_IDS[f"rmdsl/HalfCheetah-Task{_i}-v0"] = (f"half_cheetah/task{_i}.rm", None)
for _i in range(1, 4):
    TASK_IDS[f"rmdsl/Ant-Task{_i}-v0"] = (f"ant/task{_i}.rm", None)
for _i in range(1, 6):
    TASK_IDS[f"rmdsl/Point1D-Task{_i}-v0"] = (f"half_cheetah/task{_i}.rm", "rmdsl/PointMass1D-v0")
for _i in range(1, 4):
    TASK_IDS[f"rmdsl/Point2D-Task{_i}-v0"] = (f"ant/task{_i}.rm", "rmdsl/PointMass2D-v0")


@functools.cache
def _load(rel: str) -> Task:
    return load_task(data_path("tasks", rel))


def task_for_id(env_id: str) -> Task:
    """The compiled task behind a registered task id.

    Raises:
        KeyError: Not a registered rmdsl task id (lists the known ones).
    """
    if env_id not in TASK_IDS:
        raise KeyError(f"{env_id!r} is not an rmdsl task id; known: {', '.join(TASK_IDS)}")
    return _load(TASK_IDS[env_id][0])


def env_override_for_id(env_id: str) -> str | None:
    """The environment a registered task id runs on, when it overrides the task file's."""
    return TASK_IDS[env_id][1]


def make_registered(task_id: str, **kwargs):
    """Entry point of the task ids (called by ``gymnasium.make``)."""
    from rmdsl.envs.factory import make_env

    obs_mode = kwargs.pop("obs_mode", "flat")
    return make_env(
        task_for_id(task_id), env_id=env_override_for_id(task_id), env_kwargs=kwargs, obs_mode=obs_mode
    )


def register_envs() -> None:
    """Registers every rmdsl id with Gymnasium (idempotent)."""
    registry = gym.envs.registry
    for env_id, dim in POINT_MASS_IDS.items():
        if env_id not in registry:
            gym.register(env_id, entry_point="rmdsl.envs.point_mass:PointMassEnv", kwargs={"dim": dim, **POINT_MASS_KWARGS})
    for env_id, dim in DISCRETE_POINT_MASS_IDS.items():
        if env_id not in registry:
            gym.register(
                env_id, entry_point="rmdsl.envs.discrete:make_discrete_point_mass", kwargs={"dim": dim, **POINT_MASS_KWARGS}
            )
    for env_id in TASK_IDS:
        if env_id not in registry:
            gym.register(
                env_id,
                entry_point=functools.partial(make_registered, env_id),
                # make_env applies the task's time limit inside the machine wrapper.
                disable_env_checker=False,
            )


register_envs()
