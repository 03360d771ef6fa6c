"""What the wrappers need to know about each family of environments.

Reading quantities at reset (HalfCheetah-v5's reset ``info`` has only
``x_position``), placing the robot at a start position, and listing which
quantities and reward terms an environment provides.
"""

from __future__ import annotations

from collections.abc import Mapping

import gymnasium as gym
import numpy as np

from rmdsl.compiler.quantities import EnvQuantities, env_quantities
from rmdsl.envs.point_mass import PointMassEnv
from rmdsl.errors import RmdslError

# Quantity -> index into MuJoCo's qpos / qvel for the free-moving robots
# (HalfCheetah's root slides along x; the Ant's free joint starts with x, y).
_QPOS = {"x": 0, "y": 1}
_QVEL = {"x_velocity": 0, "y_velocity": 1}


class EnvAdapter:
    """Access to an environment's quantities and start state.

    Args:
        env: The (possibly wrapped) environment.
        env_id: Its id, to look up what it provides.
    """

    def __init__(self, env: gym.Env, env_id: str) -> None:
        self.env = env
        self.base = env.unwrapped
        self.env_id = env_id
        self.spec: EnvQuantities | None = env_quantities(env_id)
        self.is_point = isinstance(self.base, PointMassEnv)
        self.is_mujoco = hasattr(self.base, "data") and hasattr(self.base, "set_state")

    @property
    def quantity_keys(self) -> dict[str, str]:
        """Quantity -> ``info`` key (identity for unknown environments)."""
        return dict(self.spec.quantities) if self.spec else {}

    def check_quantities(self, needed: set[str] | frozenset[str], terms: tuple[str, ...]) -> None:
        """Fails early when a task needs something this environment lacks.

        Raises:
            RmdslError: Naming the missing quantity or term and what is available.
        """
        check_quantities(self.env_id, needed, terms)

    def complete_info(self, info: dict, keys: Mapping[str, str]) -> dict:
        """Fills quantities that ``info`` lacks (at reset) from the simulator state."""
        for q, key in keys.items():
            if key in info:
                continue
            if self.is_point:
                pos, vel = self.base.position, self.base.velocity
                value = {"x": pos[0], "x_velocity": vel[0]}.get(q)
                if value is None and len(pos) > 1:
                    value = {"y": pos[1], "y_velocity": vel[1], "distance_from_origin": float(np.hypot(*pos))}.get(q)
            elif self.is_mujoco:
                data = self.base.data
                value = None
                if q in _QPOS:
                    value = data.qpos[_QPOS[q]]
                elif q in _QVEL:
                    value = data.qvel[_QVEL[q]]
                elif q == "distance_from_origin":
                    value = float(np.hypot(data.qpos[0], data.qpos[1]))
            else:
                value = None
            if value is None:
                raise RmdslError(f"environment {self.env_id} gives no {key!r} in info and rmdsl cannot read it otherwise")
            info[key] = float(value)
        return info

    def can_place(self) -> bool:
        """Whether start positions can be set."""
        return self.is_point or self.is_mujoco

    def placeable(self) -> tuple[str, ...]:
        """The position quantities a start can set (empty where none can be set).

        The point mass: its axes. MuJoCo: the position quantities rmdsl knows
        for the id; for other MuJoCo models ``x`` and ``y`` when the first
        joint is a free joint (qpos starts with x, y), else only ``x`` (a
        slide joint along x, as HalfCheetah's root).
        """
        if self.is_point:
            return ("x", "y")[: self.base.dim]
        if not self.is_mujoco:
            return ()
        if self.spec is not None:
            return tuple(q for q in self.spec.position if q in _QPOS)
        model = getattr(self.base, "model", None)
        free = model is not None and model.njnt > 0 and int(model.jnt_type[0]) == 0  # mjJNT_FREE
        return ("x", "y") if free else ("x",)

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
        base = self.base
        if self.is_point:
            pos = base.position
            for q, v in position.items():
                pos[_QPOS[q]] = v
            base.set_position(pos)
        elif self.is_mujoco:
            qpos = base.data.qpos.copy()
            qvel = base.data.qvel.copy()
            for q, v in position.items():
                qpos[_QPOS[q]] = v
            base.set_state(qpos, qvel)
        else:  # pragma: no cover - make_env refuses this case first
            raise RmdslError(f"cannot set the start position of {self.env_id}")
        return base._get_obs(), dict(base._get_reset_info())


def check_quantities(env_id: str, needed: set[str] | frozenset[str], terms: tuple[str, ...]) -> None:
    """Fails early when a task needs a quantity or reward term ``env_id`` lacks.

    Unknown environments pass: their names are checked when info is read.

    Raises:
        RmdslError: Naming the missing quantity or term and what is available.
    """
    spec = env_quantities(env_id)
    if spec is None:
        return
    missing = sorted(set(needed) - set(spec.quantities))
    if missing:
        raise RmdslError(
            f"environment {env_id} does not provide quantit{'y' if len(missing) == 1 else 'ies'} "
            f"{', '.join(missing)}; available: {', '.join(sorted(spec.quantities))}"
        )
    missing_terms = sorted(set(terms) - set(spec.reward_terms))
    if missing_terms:
        raise RmdslError(
            f"environment {env_id} does not provide reward term(s) {', '.join(missing_terms)}; "
            f"available: {', '.join(sorted(spec.reward_terms))}"
        )


def task_quantity_keys(task, env_id: str) -> dict[str, str]:
    """Quantity -> ``info`` key for the quantities ``task`` reads, on ``env_id``.

    Known environments map names to their ``info`` keys (``x`` ->
    ``x_position``); on unknown ones a quantity is its own key.

    Raises:
        RmdslError: ``env_id`` lacks a quantity or reward term the task needs.
    """
    spec = env_quantities(env_id)
    keys = dict(spec.quantities) if spec else {}
    for q in task.quantities:
        keys.setdefault(q, q)
    check_quantities(env_id, task.quantities, task.machine.reward_terms)
    return {q: keys[q] for q in task.quantities}
