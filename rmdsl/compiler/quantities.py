"""What each known environment exposes to task files.

Task files name environment quantities (``x``, ``y``, velocities, ...) in
proposition predicates and reward terms (``reward_ctrl``, ...). For the
environments listed here the compiler checks those names, so a typo is a
compile error rather than a crash mid-training. Unknown environments are
accepted; their names are checked when the environment is created.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class EnvQuantities:
    """The quantities and reward terms one environment provides.

    Attributes:
        position: The position quantities, in coordinate order (``("x",)`` or
            ``("x", "y")``); ``dist``/``near`` and points use these.
        quantities: Quantity name -> the ``info`` key it is read from.
        reward_terms: ``info`` keys usable as per-step reward terms.
        reset_quantities: Quantities available in the ``info`` of ``reset``.
        nonpositive_terms: Reward terms that are never positive (a cost such
            as ``reward_ctrl``).
        terminates: Whether the environment ends episodes by itself (besides
            its time limit), with its default settings.
        termination_switch: The keyword argument that turns that off (e.g.
            ``terminate_when_unhealthy``), or ``None``.
        observation_columns: The columns of the observation that hold the
            position quantities (in :attr:`position` order) when the
            observation includes them; empty when unknown.
        positions_observed_by_default: Whether the observation includes the
            positions unless ``exclude_current_positions_from_observation``
            says otherwise (MuJoCo's envs leave them out by default).
    """

    position: tuple[str, ...]
    quantities: dict[str, str]
    reward_terms: frozenset[str]
    reset_quantities: frozenset[str]
    nonpositive_terms: frozenset[str] = frozenset()
    terminates: bool = False
    termination_switch: str | None = None
    observation_columns: tuple[int, ...] = ()
    positions_observed_by_default: bool = False

    def position_columns(self, env_kwargs: dict) -> tuple[int, ...] | None:
        """The observation columns of the positions for an env made with ``env_kwargs``, or ``None`` when it has none."""
        if not self.observation_columns:
            return None
        excluded = env_kwargs.get("exclude_current_positions_from_observation", not self.positions_observed_by_default)
        return None if excluded else self.observation_columns

    def can_terminate(self, env_kwargs: dict) -> bool:
        """Whether the environment made with ``env_kwargs`` may end an episode by itself."""
        if not self.terminates:
            return False
        return self.termination_switch is None or bool(env_kwargs.get(self.termination_switch, True))


_CHEETAH_LIKE = EnvQuantities(
    position=("x",),
    quantities={"x": "x_position", "x_velocity": "x_velocity"},
    reward_terms=frozenset({"reward_ctrl", "reward_forward"}),
    reset_quantities=frozenset({"x"}),
    nonpositive_terms=frozenset({"reward_ctrl"}),
    observation_columns=(0,),  # HalfCheetah: qpos[0], the root's x, comes first when kept
)
_ANT_LIKE = EnvQuantities(
    position=("x", "y"),
    quantities={
        "x": "x_position",
        "y": "y_position",
        "x_velocity": "x_velocity",
        "y_velocity": "y_velocity",
        "distance_from_origin": "distance_from_origin",
    },
    reward_terms=frozenset({"reward_ctrl", "reward_forward", "reward_contact", "reward_survive"}),
    reset_quantities=frozenset({"x", "y", "distance_from_origin"}),
    nonpositive_terms=frozenset({"reward_ctrl", "reward_contact"}),
    terminates=True,  # Ant-v5 ends an episode when its torso leaves the healthy height range
    termination_switch="terminate_when_unhealthy",
    observation_columns=(0, 1),  # Ant: qpos[0:2], the torso's x and y, come first when kept
)
_POINT_2D = EnvQuantities(
    position=("x", "y"),
    quantities=dict(_ANT_LIKE.quantities),
    reward_terms=frozenset({"reward_ctrl", "reward_forward"}),
    reset_quantities=frozenset({"x", "y", "distance_from_origin"}),
    nonpositive_terms=frozenset({"reward_ctrl"}),
    observation_columns=(0, 1),
    positions_observed_by_default=True,
)
_POINT_1D = EnvQuantities(
    position=_CHEETAH_LIKE.position,
    quantities=dict(_CHEETAH_LIKE.quantities),
    reward_terms=_CHEETAH_LIKE.reward_terms,
    reset_quantities=_CHEETAH_LIKE.reset_quantities,
    nonpositive_terms=_CHEETAH_LIKE.nonpositive_terms,
    observation_columns=(0,),  # the point mass observes [position, velocity]
    positions_observed_by_default=True,
)

KNOWN_ENVS: dict[str, EnvQuantities] = {
    "HalfCheetah-v5": _CHEETAH_LIKE,
    "Ant-v5": _ANT_LIKE,
    "rmdsl/PointMass1D-v0": _POINT_1D,
    "rmdsl/PointMass2D-v0": _POINT_2D,
    "rmdsl/PointMass1DDiscrete-v0": _POINT_1D,
    "rmdsl/PointMass2DDiscrete-v0": _POINT_2D,
}


def env_quantities(env_id: str) -> EnvQuantities | None:
    """What ``env_id`` exposes, or ``None`` for environments rmdsl does not know."""
    return KNOWN_ENVS.get(env_id)
