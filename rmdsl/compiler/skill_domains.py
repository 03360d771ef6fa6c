"""The domains a goal-conditioned skill is trained for (``rmc skills DOMAIN``), as plain data.

A domain is one environment, made with one set of keyword arguments, whose
robot is to be driven to a goal position: a mark ``x`` on a line
(Half-Cheetah, the 1D point mass) or a point ``(x, y)`` in a plane (Ant, the
2D point mass). What the skill is trained on follows from the shipped tasks
of that domain, through the compiler, so that a skill covers every one of
them:

* the environment and its keyword arguments are the shipped tasks' (they
  agree; a skill's observation must be laid out as the tasks' is);
* the goals are drawn uniformly from the box of the tasks' regions
  (:func:`rmdsl.compiler.regions.bounding_box`) widened on each side by
  :data:`GOAL_SPREAD` of its width and one unit: wider than any shipped task
  needs, so that new task files over the same ground, and a little beyond,
  are covered too.

The position quantities, and which observation columns hold them, are the
environment's (:mod:`rmdsl.compiler.quantities`).

A domain may also carry the learner settings its new runs start from
(:attr:`SkillDomain.learner_defaults`), where a robot needs other settings
than the point masses the general defaults were measured on; a user's
``--set`` still wins, and a stored run keeps what it was trained with.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

from rmdsl.compiler.quantities import EnvQuantities, env_quantities
from rmdsl.compiler.regions import bounding_box, proposition_regions
from rmdsl.compiler.shipped import SHIPPED_TASKS, load_shipped
from rmdsl.errors import RmdslError, did_you_mean

__all__ = ["GOAL_SPREAD", "SKILL_DOMAINS", "SkillDomain", "skill_domain"]

#: How far the goal box reaches beyond the shipped tasks' regions, as a share of its width on each side.
GOAL_SPREAD = 0.25


@dataclass(frozen=True)
class SkillDomain:
    """One domain of skills.

    Attributes:
        name: The name ``rmc skills`` takes.
        env_id: The Gymnasium id of its environment.
        task_ids: The shipped task ids that run on it (they fix its keyword
            arguments and its goal box).
        tolerance: How near the goal counts as reached, by default (a
            distance on the line, a radius in the plane).
        max_episode_steps: A skill episode's time limit, by default.
        learner_defaults: Skill settings (:class:`rmdsl.runs.skill_config.SkillConfig`
            keys) that replace the general defaults for this domain's new runs.
        fall_kwargs: Environment keywords that make the environment end an
            episode when the robot falls (the skill setting ``end_on_fall``).
            They decide when episodes end, not what is observed, so a task
            may set them either way and still be composed from the skill
            (:attr:`termination_keys`).
    """

    name: str
    env_id: str
    task_ids: tuple[str, ...]
    tolerance: float
    max_episode_steps: int
    learner_defaults: tuple[tuple[str, object], ...] = ()
    fall_kwargs: tuple[tuple[str, object], ...] = ()

    @property
    def termination_keys(self) -> tuple[str, ...]:
        """The environment keywords a task may set otherwise than the skill's runs (:attr:`fall_kwargs`'s)."""
        return tuple(k for k, _ in self.fall_kwargs)

    @functools.cached_property
    def quantities(self) -> EnvQuantities:
        """What the environment exposes (its position quantities and their observation columns)."""
        info = env_quantities(self.env_id)
        if info is None:  # pragma: no cover - every domain here has a shipped domain file
            raise RmdslError(f"rmdsl knows no quantities of {self.env_id}")
        return info

    @functools.cached_property
    def env_kwargs(self) -> dict:
        """The environment's keyword arguments: those of the shipped tasks (which agree)."""
        kwargs = [dict(load_shipped(t).env_kwargs) for t in self.task_ids]
        if any(k != kwargs[0] for k in kwargs):  # pragma: no cover - a shipped-file mistake, caught by the tests
            raise RmdslError(f"the shipped tasks of {self.name} make {self.env_id} with different settings")
        return kwargs[0]

    @property
    def dim(self) -> int:
        """Position axes: 1 or 2."""
        return len(self.quantities.position)

    @functools.cached_property
    def position_columns(self) -> tuple[int, ...]:
        """The observation columns of the positions."""
        columns = self.quantities.position_columns(self.env_kwargs)
        if columns is None:  # pragma: no cover - the shipped tasks keep positions in the observation
            raise RmdslError(f"{self.env_id} made as the {self.name} tasks make it leaves the positions out of its observation")
        return columns

    @functools.cached_property
    def goal_box(self) -> tuple[tuple[float, float], ...]:
        """Per position axis, the range goals are drawn from (see the module docstring)."""
        regions: tuple = ()
        for t in self.task_ids:
            regions += proposition_regions(load_shipped(t).label_plan, self.quantities.position)
        box = bounding_box(regions, self.dim)
        if box is None:  # pragma: no cover - every shipped task has regions
            raise RmdslError(f"the shipped tasks of {self.name} have no regions to derive goals from")
        out = []
        for lo, hi in box:
            pad = GOAL_SPREAD * (hi - lo) + 1.0
            out.append((lo - pad, hi + pad))
        return tuple(out)


def _ids(prefix: str) -> tuple[str, ...]:
    return tuple(t for t in SHIPPED_TASKS if t.startswith(f"rmdsl/{prefix}-Task"))


#: The learner of the MuJoCo robots' skills (Half-Cheetah's measured one): wider networks, one
#: gradient step per step at SAC's usual rate, and five chained goals per physical episode.
_MUJOCO_LEARNER = (("net_arch", (256, 256)), ("batch_size", 256), ("gradient_steps", 1), ("learning_rate", 3e-4),
                   ("learning_starts", 5000), ("chain_goals", 5))

#: The domains, by name.
SKILL_DOMAINS: dict[str, SkillDomain] = {
    d.name: d for d in (
        SkillDomain("point1d", "rmdsl/PointMass1D-v0", _ids("Point1D"), 0.15, 200),
        SkillDomain("point2d", "rmdsl/PointMass2D-v0", _ids("Point2D"), 0.2, 200),
        # Measured (benchmarks/README.md, "Zero-shot tasks from one skill per domain"): with the point masses'
        # 64x64 network and two gradient steps per step the cheetah's skill never reached more than 4 of 10
        # goals by 113.7k steps; with this learner it reached 10 of 10 from 100k on and solved tasks 3-5
        # zero-shot; with five chained goals per episode too (and relabelled rewards fixed), 10 of 10 from
        # 70k on and tasks 2-5 zero-shot from 100k.
        SkillDomain("half_cheetah", "HalfCheetah-v5", _ids("HalfCheetah"), 0.3, 500, learner_defaults=_MUJOCO_LEARNER),
        # The fall of examples/tasks/ant_task1_upright.rm: with termination off (the shipped tasks) random
        # actions turn the ant onto its back within ~100 steps in most episodes, where it stays and learns
        # nothing; ending the episode there made Ant task 1 learnable (benchmarks/README.md). Its skill runs
        # end on a fall by default for the same reason. The fall is not priced by default: pricing it as the
        # upright tasks do (fall_reward -1000) left 85% of episodes ending in a fall and reached 0 of 10
        # evaluation goals at 100k, against 2 of 10 unpriced (seed 0, 2026-12-24, benchmarks/README.md).
        # Its learner is the cheetah's (by analogy: the point masses' settings were not stable on the
        # cheetah; measured on the Ant only as benchmarks/README.md says).
        SkillDomain("ant", "Ant-v5", _ids("Ant"), 0.25, 500,
                    learner_defaults=(*_MUJOCO_LEARNER, ("end_on_fall", True)),
                    fall_kwargs=(("terminate_when_unhealthy", True), ("healthy_z_range", (0.3, 10.0)))),
    )
}


def skill_domain(name: str) -> SkillDomain:
    """The domain called ``name``.

    Raises:
        RmdslError: No such domain (the message lists them).
    """
    try:
        return SKILL_DOMAINS[name]
    except KeyError:
        raise RmdslError(f"no skill domain {name!r}{did_you_mean(name, SKILL_DOMAINS, '; ')}; "
                         f"domains: {', '.join(SKILL_DOMAINS)}") from None
