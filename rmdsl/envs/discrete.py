"""A discrete-action version of the point mass, for DQN (and DQN-CRM) on the toy domain."""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np

from rmdsl.envs.point_mass import PointMassEnv
from rmdsl.envs.wrapper import InvalidActionError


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
        """The velocity command of action ``k``.

        Raises:
            InvalidActionError: ``action`` is not one integer in
                ``[0, 3**dim)``; a real such as 2.7 is refused, never rounded
                (2.0 is taken as 2).
        """
        a = np.asarray(action)
        n = len(self._table)
        if a.size != 1 or a.dtype.kind not in "biuf":
            raise InvalidActionError(f"a Discrete({n}) action must be one integer, got {action!r}")
        value = a.reshape(()).item()
        if isinstance(value, bool):
            raise InvalidActionError(f"a Discrete({n}) action must be an integer, not the Boolean {value!r}")
        if isinstance(value, float) and not value.is_integer():
            raise InvalidActionError(f"a Discrete({n}) action must be an integer, got {value!r} (it is never rounded)")
        k = int(value)
        if not 0 <= k < n:
            raise InvalidActionError(f"action {k} is outside Discrete({n}): use 0 to {n - 1}")
        return self._table[k].copy()


def make_discrete_point_mass(dim: int = 1, **kwargs) -> gym.Env:
    """Entry point of ``rmdsl/PointMass1DDiscrete-v0`` and ``rmdsl/PointMass2DDiscrete-v0``."""
    return DiscreteActions(PointMassEnv(dim=dim, **kwargs))
