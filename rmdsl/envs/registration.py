"""Gymnasium ids for the benchmark tasks, the toy point-mass domain, MiniGrid's rooms and Gymnasium-Robotics' mazes.

``import rmdsl`` registers them, so ``gymnasium.make("rmdsl/HalfCheetah-Task1-v0")``
works. The task ids build their environments from the task files shipped with
rmdsl (the table :data:`rmdsl.compiler.shipped.SHIPPED_TASKS`); the point-mass
ids run the same task files on the toy domain.

Every id is registered with an importable string entry point and plain,
JSON-serialisable keyword arguments (the task id itself), so Gymnasium can
rebuild an environment from its spec: ``env.spec.make()``, ``pickle`` of the
spec, ``env.spec.to_json()`` and ``gymnasium.utils.env_checker.check_env``
all work.
"""

from __future__ import annotations

import gymnasium as gym

from rmdsl.compiler.shipped import SHIPPED_TASKS, load_shipped
from rmdsl.compiler.task_data import Task
from rmdsl.errors import RmdslError

POINT_MASS_IDS = {"rmdsl/PointMass1D-v0": 1, "rmdsl/PointMass2D-v0": 2}
#: The same with actions in {-1, 0, +1} per axis (for DQN).
DISCRETE_POINT_MASS_IDS = {"rmdsl/PointMass1DDiscrete-v0": 1, "rmdsl/PointMass2DDiscrete-v0": 2}
#: The toy domain moves 0.25 per step at full speed: the benchmark tasks'
#: points (2 apart) are then a few steps apart, which keeps learner tests short.
POINT_MASS_KWARGS = {"max_speed": 2.5, "dt": 0.1, "bounds": 12.0}
#: MiniGrid environments with flat observations and their facts in ``info`` (:mod:`rmdsl.envs.minigrid`;
#: ``tasks/domains/minigrid.domain``): id -> (entry point, keyword arguments). Made only when ``minigrid`` is installed.
MINIGRID_IDS: dict[str, tuple[str, dict]] = {
    "rmdsl/MiniGrid-Office-v0": ("rmdsl.envs.minigrid_office:make_office", {}),
    **{f"rmdsl/MiniGrid-{name}-v0": ("rmdsl.envs.minigrid:make_minigrid", {"minigrid_id": f"MiniGrid-{name}-v0"})
       for name in ("Empty-5x5", "DoorKey-5x5", "LavaGapS5")},
}
#: Gymnasium-Robotics' mazes with flat observations and the robot's simulation exposed (:mod:`rmdsl.envs.maze`;
#: ``tasks/domains/point_maze.domain``, ``ant_maze.domain``): id -> (entry point, keyword arguments). Made only
#: when ``gymnasium-robotics`` is installed.
MAZE_IDS: dict[str, tuple[str, dict]] = {
    **{f"rmdsl/PointMaze-{name}-v0": ("rmdsl.envs.maze:make_point_maze", {"maze_map": name.lower()})
       for name in ("Rooms", "UMaze", "Open", "Medium", "Large")},
    **{f"rmdsl/AntMaze-{name}-v0": ("rmdsl.envs.maze:make_ant_maze", {"maze_map": name.lower()})
       for name in ("Rooms", "UMaze")},
}

#: Registered id -> (task file under tasks/, environment override or None).
TASK_IDS: dict[str, tuple[str, str | None]] = {k: (v.task_file, v.env_id) for k, v in SHIPPED_TASKS.items()}


def task_for_id(env_id: str) -> Task:
    """The compiled task behind a registered task id.

    Raises:
        KeyError: Not a registered rmdsl task id (lists the known ones).
    """
    try:
        return load_shipped(env_id)
    except RmdslError as exc:
        raise KeyError(str(exc)) from None


def make_registered(task_id: str, obs_mode: str = "flat", **kwargs):
    """Entry point of the task ids (called by ``gymnasium.make``).

    Args:
        task_id: The registered id (the spec's only registered keyword).
        obs_mode: ``"flat"`` or ``"dict"`` observations.
        **kwargs: Keyword arguments of the base environment.
    """
    from rmdsl.envs.factory import make_env

    return make_env(task_id, env_kwargs=kwargs, obs_mode=obs_mode)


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
    for env_id, (entry, kwargs) in {**MINIGRID_IDS, **MAZE_IDS}.items():
        if env_id not in registry:
            gym.register(env_id, entry_point=entry, kwargs=kwargs)
    for env_id in SHIPPED_TASKS:
        if env_id not in registry:
            # make_env applies the task's time limit inside the machine wrapper.
            gym.register(env_id, entry_point="rmdsl.envs.registration:make_registered", kwargs={"task_id": env_id})


register_envs()
