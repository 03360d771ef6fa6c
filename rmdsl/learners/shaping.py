"""Automated reward shaping from the reward machine (the original code's method).

Potentials come from value iteration over the machine with discount
``rs_gamma``, where each transition is worth its *constant* reward: env terms
such as the control penalty count as 0, because they are not known before the
step (exactly as the original code treats non-constant reward functions).
Terminal states have value 0. The potential is ``Φ(u) = -V(u)`` (the original
code's sign; ``rs_sign=1`` flips it) and the shaped reward is ``r + γΦ(u') − Φ(u)``, with ``u'`` taken
as terminal (``Φ = 0``) when the environment itself terminated. Shaping is
potential-based, so optimal policies are unchanged; logged returns are always
the unshaped machine rewards.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from rmdsl.automaton.tables import MachineTables


def value_iteration(tables: MachineTables, gamma: float, tol: float = 1e-7, max_iter: int = 100_000) -> np.ndarray:
    """Optimal values of the machine states under constant rewards.

    Args:
        tables: The machine's tables; only valuations in the domain count.
        gamma: Discount of the value iteration (``rs_gamma``).
        tol: Stop when no value moves more than this.
        max_iter: Safety bound on sweeps.
    """
    n = tables.num_states
    values = np.zeros(n)
    possible = tables.possible
    nxt = tables.next_state[:, possible]
    rew = tables.reward_constant[:, possible]
    live = ~tables.terminal
    for _ in range(max_iter):
        q = rew + gamma * values[nxt]
        new = np.where(live, q.max(axis=1), 0.0)
        if np.max(np.abs(new - values)) <= tol:
            return new
        values = new
    return values


def potentials(tables: MachineTables, rs_gamma: float, sign: int = -1) -> np.ndarray:
    """Shaping potentials ``Φ = sign · V`` (``Φ`` of terminal states is 0).

    ``sign=-1`` is the original code's choice. With ``rs_gamma < gamma`` it
    makes the shaping term negative on transitions towards the goal and
    positive on self-loops; ``sign=+1`` (``Φ = V``, Ng et al.'s ideal
    potential) rewards progress instead. Both leave optimal policies unchanged.
    """
    if sign not in (-1, 1):
        raise ValueError("sign must be -1 or +1")
    return sign * value_iteration(tables, rs_gamma)


class ShapedRewardEnv(gym.Wrapper):
    """Adds ``γΦ(u') − Φ(u)`` to the reward of a :class:`RewardMachineEnv`.

    ``Φ`` is the machine's (``phi[u]``) or the task geometry's
    (``geometry(u, env_obs)``, :class:`rmdsl.learners.geometry_shaping.GeometryPotential`).

    The unshaped reward stays in ``info["rm_reward"]`` for logging.
    """

    def __init__(self, env: gym.Env, phi: np.ndarray | None, gamma: float, geometry=None) -> None:
        super().__init__(env)
        if (phi is None) == (geometry is None):
            raise ValueError("ShapedRewardEnv needs either machine potentials phi or a geometry potential")
        self.phi = None if phi is None else np.asarray(phi, dtype=np.float64)
        self.geometry = geometry
        self.gamma = float(gamma)

    def _potential(self, u: int, env_obs) -> float:
        if self.geometry is not None:
            return float(self.geometry(np.array([u]), np.asarray(env_obs)[None])[0])
        return float(self.phi[u])

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        after = 0.0 if info["rm_env_terminated"] else self._potential(info["rm_next_state"], info["rm_env_next_obs"])
        shaping = self.gamma * after - self._potential(info["rm_state"], info["rm_env_obs"])
        info["rm_shaping"] = shaping
        return obs, reward + shaping, terminated, truncated, info
