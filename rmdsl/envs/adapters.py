"""What the wrappers need to know about an environment for a task.

Reading the task's quantities (:mod:`rmdsl.envs.quantities`: from ``info``,
the observation or the simulator, also at reset, where ``info`` lacks some),
placing the robot at a start position, and the bounds a start must respect.
"""

from __future__ import annotations

from collections.abc import Mapping

import gymnasium as gym
import numpy as np

from rmdsl.compiler.quantities import EnvQuantities, env_quantities
from rmdsl.compiler.task_data import Task
from rmdsl.envs.quantities import QuantityReader, task_quantities

__all__ = ["EnvAdapter", "task_quantity_keys"]


class EnvAdapter:
    """Access to an environment's quantities and start state, for one task.

    Args:
        env: The (possibly wrapped) environment.
        env_id: Its id, to look up its shipped domain.
        task: The compiled task whose quantities are read.
        start: Whether the task's start distribution is applied (its
            quantities are then bound too, to place them).

    Attributes:
        reader: The task's quantities bound to ``env``.
        spec: ``env_id``'s shipped domain, or ``None``.

    Raises:
        RmdslError: The environment's domain lacks a quantity or reward term
            the task needs.
        SourceError: A declared source names something the environment lacks
            (located at the declaration).
    """

    def __init__(self, env: gym.Env, env_id: str, task: Task, start: bool = True) -> None:
        self.env = env
        self.base = env.unwrapped
        self.env_id = env_id
        self.spec: EnvQuantities | None = env_quantities(env_id)
        self.reader = QuantityReader(env, env_id, task_quantities(task, env_id, start=start), stepped=task.quantities)
        self.is_point = self.reader.is_point
        self.is_mujoco = self.reader.is_mujoco
        self.position: tuple[str, ...] = task.env_info.position if task.env_info else ("x", "y")

    @property
    def quantity_keys(self) -> dict[str, str]:
        """Quantity -> the ``info`` key it is read from."""
        return dict(self.reader.keys)

    def complete_info(self, info: dict, obs) -> dict:
        """After a reset: the task's quantities into ``info`` (see :meth:`QuantityReader.at_reset`)."""
        return self.reader.at_reset(info, obs)

    def can_place(self) -> bool:
        """Whether start positions can be set at all (the point mass and MuJoCo envs)."""
        return self.is_point or self.is_mujoco

    def placeable(self) -> tuple[str, ...]:
        """The position quantities a start can set (empty where none can be set)."""
        return self.reader.placeable(self.position)

    def position_bounds(self) -> tuple[float, float] | None:
        """The interval every position coordinate must lie in, or ``None`` when unbounded."""
        if self.is_point:
            return (-self.base.bounds, self.base.bounds)
        return None

    def place(self, position: Mapping[str, float]) -> tuple[np.ndarray, dict]:
        """Moves the robot to ``position`` (quantity -> value) after a reset.

        Returns:
            The new observation and reset ``info``.
        """
        self.reader.place(position)
        return self.base._get_obs(), dict(self.base._get_reset_info())


def task_quantity_keys(task: Task, env_id: str) -> dict[str, str]:
    """Quantity -> ``info`` key for the quantities ``task`` reads, on ``env_id``.

    Declared quantities map to their ``info`` keys (``x`` ->
    ``x_position``; a quantity rmdsl computes to ``rm_quantity_NAME``, which
    :class:`~rmdsl.envs.quantities.QuantityReader` fills); on an environment
    without declarations a quantity is its own key.

    Raises:
        RmdslError: ``env_id`` lacks a quantity or reward term the task needs.
    """
    quantities = task_quantities(task, env_id, start=False)
    return {q: quantities[q].info_key for q in task.quantities}
