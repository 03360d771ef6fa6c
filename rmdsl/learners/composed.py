"""A task solved by composing a domain's skill along the compiled machine (``rmc solve``), with no training.

:class:`ComposedPolicy` acts in a task's reward-machine environment as a
trained model does (``predict(obs, episode_start, deterministic)``, so that
:func:`rmdsl.learners.training.evaluate` and
:func:`rmdsl.learners.evaluation.record_video` take it): it reads the machine
state from the observation's one-hot columns and the robot's position from
the environment part's position columns; whenever the machine state changes
(and at each episode's start) it asks the planner
(:class:`rmdsl.learners.skill_plan.SkillPlanner`) for the next goal, and the
skill for an action towards it. In a terminal state, or with no region to
reach, the goal is where the robot is (the skill holds still).

The margin inside a region is twice the skill's tolerance: a skill that
ends within its tolerance of the goal is then inside the region.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rmdsl.compiler.regions import proposition_regions
from rmdsl.compiler.skill_domains import SkillDomain
from rmdsl.compiler.task_data import Task
from rmdsl.envs.goal_env import skill_observation
from rmdsl.errors import RmdslError
from rmdsl.learners.resolved_run import ResolvedRun
from rmdsl.learners.skill_plan import SkillPlanner
from rmdsl.learners.training import evaluate
from rmdsl.learners.visits import VisitCounter
from rmdsl.runs.config import make_config

__all__ = ["ComposedPolicy", "MARGIN_FACTOR", "check_domain", "solve"]

#: The goal's depth inside its region, in skill tolerances.
MARGIN_FACTOR = 2.0


def check_domain(task: Task, env_id: str | None, domain: SkillDomain, name: str) -> None:
    """Fails unless the task runs on the skill's environment, made as the skill's was.

    Settings that only decide when the environment ends an episode (the
    domain's :attr:`~rmdsl.compiler.skill_domains.SkillDomain.termination_keys`:
    the Ant's fall) may differ: they change no observation.

    Raises:
        RmdslError: Another environment or other settings (naming both).
    """
    target = env_id or task.env_id
    if target != domain.env_id:
        raise RmdslError(f"{name} runs on {target}; the skill was trained on {domain.env_id} (domain {domain.name})")
    kwargs = dict(task.env_kwargs)

    def observed(settings: dict) -> dict:
        return {k: v for k, v in settings.items() if k not in domain.termination_keys}

    if observed(kwargs) != observed(domain.env_kwargs):
        raise RmdslError(f"{name} makes {target} with {kwargs}; the skill's observations come from {domain.env_kwargs}")


class ComposedPolicy:
    """The skill driven by the planner (see the module docstring).

    Args:
        skill: Anything with ``predict(skill observation dict, deterministic) -> action``
            and ``tolerance``, such as :class:`rmdsl.learners.skills.Skill`
            (or a scripted controller).
        task: The compiled task.
        domain: The skill's domain (its position quantities and columns).
    """

    def __init__(self, skill, task: Task, domain: SkillDomain) -> None:
        self.skill = skill
        self.num_states = task.machine.num_states
        self.columns = domain.position_columns
        regions = proposition_regions(task.label_plan, domain.quantities.position)
        self.planner = SkillPlanner(task.machine, regions, MARGIN_FACTOR * skill.tolerance)
        self._state: int | None = None
        self._goal: np.ndarray | None = None
        #: The goals handed to the skill in the current episode, with the machine state they were chosen in.
        self.goals: list[tuple[int, np.ndarray]] = []

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        obs = np.asarray(obs, dtype=np.float32)
        env_obs, onehot = obs[: -self.num_states], obs[-self.num_states:]
        u = int(np.argmax(onehot))
        position = env_obs[list(self.columns)].astype(np.float64)
        if (episode_start is not None and bool(np.asarray(episode_start).any())) or u != self._state:
            if episode_start is not None and bool(np.asarray(episode_start).any()):
                self.goals = []
            choice = self.planner.choose(u, position)
            self._goal = position if choice is None else choice.goal
            self._state = u
            self.goals.append((u, self._goal))
        action = self.skill.predict(skill_observation(env_obs, self.columns, self._goal), deterministic=True)
        return np.asarray(action), None


def solve(task_name: str | Path, skill, domain: SkillDomain, episodes: int, seed: int,
          video: str | None = None, trace: str | None = None) -> dict:
    """Evaluates a task zero-shot with a skill: :func:`rmdsl.learners.training.evaluate`'s report.

    The report also holds ``visits`` (:class:`rmdsl.render.dot.Visits`: how
    often the episodes entered each machine state and took each arrow), which
    says where a composed policy spends its time, and so where it stalls,
    and ``state_labels`` (state index -> the name diagrams give it).

    Args:
        task_name: A task file or registered id.
        skill: The skill (see :class:`ComposedPolicy`).
        domain: Its domain.
        episodes: Deterministic episodes.
        seed: The first episode's seed.
        video: Record the first episode to this MP4 file.
        trace: Draw the machine with the visits to this diagram file (as ``rmc eval --trace``).

    Raises:
        RmdslError: The task does not run on the skill's domain, or cannot be
            composed (naming the edge).
        SourceError: Problems in the task file.
    """
    run = ResolvedRun.resolve(make_config({"task": str(task_name), "progress": False}))
    check_domain(run.task, run.env_id, domain, str(task_name))
    policy = ComposedPolicy(skill, run.task, domain)
    env = run.make_env()
    counter = VisitCounter()
    try:
        report = evaluate(policy, env, episodes, seed=seed, visits=counter)
    finally:
        env.close()
    report["repeating"] = not run.task.machine.terminal
    report["visits"] = counter.visits()
    report["state_labels"] = {u: run.task.machine.state_label(u) for u in range(run.task.machine.num_states)}
    if trace:
        from rmdsl.render import graphviz_render

        graphviz_render.render(run.task.machine, trace, visits=report["visits"])
    if video:
        from rmdsl.learners.video import record_video  # rendering, only when a video is asked for

        record_video(run, policy, video, seed)
    return report
