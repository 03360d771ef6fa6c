"""A discrete-action version of the point mass, for DQN (and DQN-CRM) on the toy domain."""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np

from rmdsl.envs.point_mass import PointMassEnv


class DiscreteActions(gym.ActionWrapper):
    """Maps ``Discrete(3**dim)`` to velocity commands in ``{-1, 0, +1}**dim``.

    Action ``k`` is the ``k``-th vector of ``itertools.product((-1, 0, 1), repeat=dim)``;
    for one dimension that is left, stay, right.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        space = env.action_space
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
            raise ValueError(f"DiscreteActions needs a 1-D Box action space, got {space}")
        dim = space.shape[0]
        self._table = np.array(list(itertools.product((-1.0, 0.0, 1.0), repeat=dim)), dtype=space.dtype)
        self.action_space = gym.spaces.Discrete(len(self._table))

    def action(self, action) -> np.ndarray:
        k = int(np.asarray(action).reshape(()))
        if not 0 <= k < len(self._table):
            raise ValueError(f"action {k} is outside Discrete({len(self._table)})")
        return self._table[k].copy()


def make_discrete_point_mass(dim: int = 1, **kwargs) -> gym.Env:
    """Entry point of ``rmdsl/PointMass1DDiscrete-v0`` and ``rmdsl/PointMass2DDiscrete-v0``."""
    return DiscreteActions(PointMassEnv(dim=dim, **kwargs))
