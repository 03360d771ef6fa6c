"""The configuration of a skill run (``rmc skills``): one goal-conditioned policy for a domain.

A skill run is an ordinary run directory (:mod:`rmdsl.runs.run_dir`:
``config.yaml``, checkpoints, resume, ``eval.csv``, ``episodes.csv``); only
its configuration differs from a task's, because it has no task: its
``config.yaml`` holds a :class:`SkillConfig`, marked by the key ``skill``
(the domain's name), which no :class:`~rmdsl.runs.config.TrainConfig` has.
Each key is declared once, as a field, with the same rules and the same one
coercion as the training configuration (:func:`rmdsl.runs.config.setting`,
:func:`rmdsl.runs.rules.check_value`).

The learner is SAC with hindsight relabelling of goals
(:mod:`rmdsl.learners.skills`); its settings mirror the training
configuration's. The defaults are measured on the point masses (README,
"New tasks without new training"): SB3's usual SAC + HER settings (a
256x256 network, rewards of 1000, one gradient step per step) reached 10 of
20 goals after 2000 steps (a 64x64 one 11 of 20, its deterministic policy
saturated in one direction for every goal); what made it learn within 2000
steps was 1000 random steps before learning, two gradient steps per step,
rewards scaled to ~10 for the learner, a progress reward and the goal offset
as an input.

A run stored before a key existed keeps the behaviour it was trained with
(:data:`LEGACY`), so that resuming or loading an older run does not change
its learner.
"""

from __future__ import annotations

import typing
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import yaml

from rmdsl.errors import RmdslError, did_you_mean
from rmdsl.runs.config import MAX_SEED, MAX_STEPS, MAX_TIME_LIMIT, rule_of, setting
from rmdsl.runs.rules import Rule, check_value, shown

__all__ = ["LEGACY", "SKILL_KEY", "SKILL_RULES", "SkillConfig", "is_skill_config", "make_skill_config"]

#: The key that marks a stored configuration as a skill run's.
SKILL_KEY = "skill"
#: Keys a resumed skill run may change.
RESUMABLE = ("total_steps", "progress", "keep_models")
#: The values of keys added after the first skill runs, as those runs were trained (applied under a stored config).
LEGACY = {"reward_scale": 1.0, "progress_reward": 0.0, "goal_offset": False, "chain_goals": 1, "end_on_fall": False,
          "fall_reward": 0.0}


@dataclass(frozen=True)
class SkillConfig:
    """Everything that defines a skill run.

    ``None`` means "the domain's": ``tolerance`` and ``max_episode_steps``
    (:class:`rmdsl.compiler.skill_domains.SkillDomain`).
    """

    skill: str = setting("", shown="a domain: point1d, point2d, half_cheetah or ant")
    total_steps: int = setting(100_000, low=1, high=MAX_STEPS)
    seed: int = setting(0, low=0, high=MAX_SEED)
    # the reward on reaching the goal; the tasks' completion reward, so the control cost stays small beside it
    success_reward: float = setting(1000.0, low=0.0, high=1e9, low_open=True)
    tolerance: float | None = setting(None, low=0.0, high=1e6, low_open=True, why="null: the domain's")
    max_episode_steps: int | None = setting(None, low=1, high=MAX_TIME_LIMIT, why="null: the domain's")
    # goals per physical episode: after reaching one, the next starts where the robot is (rmdsl.envs.goal_env)
    chain_goals: int = setting(1, low=1, high=1000)
    # the environment ends an episode when the robot falls (the domain's fall_kwargs; the Ant's default)
    end_on_fall: bool = setting(False)
    # the reward on a step the environment ends itself, the goal not reached (a fall): the price that keeps
    # falling from beating a policy that cannot reach goals yet (rmdsl.envs.goal_env; e.g. -1000 on the Ant)
    fall_reward: float = setting(0.0, low=-1e9, high=0.0)
    # the learner's rewards are the environment's times this: a critic fits values of ~10 within a few thousand
    # steps, values of ~1000 not (logged returns stay unscaled)
    reward_scale: float = setting(0.01, low=0.0, high=1e9, low_open=True)
    # reward per unit of distance closed towards the goal each step (rmdsl.envs.goal_env)
    progress_reward: float = setting(100.0, low=0.0, high=1e9)
    # the policy and critic also see desired - achieved goal (rmdsl.learners.skills.GoalOffsetExtractor)
    goal_offset: bool = setting(True)
    # hindsight relabelling: virtual goals per real one, drawn from the rest of the episode ("future")
    her_goals: int = setting(4, low=0, high=64)
    gamma: float = setting(0.98, low=0.0, high=1.0, low_open=True)
    learning_rate: float = setting(1e-3, low=0.0, high=1.0, low_open=True)
    batch_size: int = setting(128, low=1, high=MAX_STEPS)
    buffer_size: int = setting(1_000_000, low=1, high=MAX_STEPS)
    learning_starts: int = setting(1000, low=0, high=MAX_STEPS)
    tau: float = setting(0.005, low=0.0, high=1.0, low_open=True)
    gradient_steps: int = setting(2, low=1, high=1024)
    net_arch: list[int] = setting(factory=lambda: [64, 64], low=1, high=65_536, max_len=64)
    device: str = setting("cpu", choices=("cpu", "auto", "cuda"))
    torch_threads: int = setting(1, low=0, high=1024, why="0 keeps torch's own choice")
    checkpoint_every: int = setting(50_000, low=0, high=MAX_STEPS, why="0 never checkpoints before the end")
    # Keep every checkpoint's model under models/, so an earlier skill can still be used (rmc solve --step).
    keep_models: bool = setting(False)
    eval_every: int = setting(10_000, low=0, high=MAX_STEPS, why="0 never evaluates")
    eval_episodes: int = setting(10, low=1, high=10**6)
    log_every: int = setting(1000, low=1, high=MAX_STEPS)
    progress: bool = setting(True)

    def to_yaml(self) -> str:
        """The configuration as YAML text (``config.yaml``)."""
        return yaml.safe_dump({f.name: getattr(self, f.name) for f in fields(self)}, sort_keys=False)


_HINTS = typing.get_type_hints(SkillConfig)
#: The rule of every key, derived from :class:`SkillConfig`'s fields.
SKILL_RULES: Mapping[str, Rule] = {f.name: rule_of(_HINTS[f.name], f.metadata["rule"]) for f in fields(SkillConfig)}


def is_skill_config(stored: Mapping[str, Any]) -> bool:
    """Whether a stored ``config.yaml`` is a skill run's (it has the key ``skill``)."""
    return SKILL_KEY in stored


def make_skill_config(*layers: Mapping[str, Any], domain_defaults: bool = True) -> SkillConfig:
    """A validated skill configuration from layers applied in order (later wins), each value coerced once.

    Under the first layer lie the named domain's
    :attr:`~rmdsl.compiler.skill_domains.SkillDomain.learner_defaults`,
    unless ``domain_defaults`` is false: a stored run's configuration is
    read with it false, so that it never takes a default it was not trained
    with.

    Raises:
        RmdslError: An unknown key (naming the nearest), a value outside its
            rule, or an unknown domain.
    """
    from rmdsl.compiler.skill_domains import SKILL_DOMAINS, skill_domain

    names = [layer[SKILL_KEY] for layer in layers if SKILL_KEY in layer]
    if domain_defaults and names and isinstance(names[-1], str) and names[-1] in SKILL_DOMAINS:
        # The domain's own defaults lie under every given layer (a stored run names each key, so keeps its own).
        layers = (dict(SKILL_DOMAINS[names[-1]].learner_defaults), *layers)
    values: dict[str, Any] = {}
    for layer in layers:
        for key, value in layer.items():
            if key not in SKILL_RULES:
                raise RmdslError(f"unknown skill setting {shown(key)}{did_you_mean(str(key), SKILL_RULES, '; ')}")
            values[key] = check_value(value, SKILL_RULES[key], key)
    config = SkillConfig(**values)
    domain = skill_domain(config.skill)
    if config.end_on_fall and not domain.fall_kwargs:
        raise RmdslError(f"end_on_fall: the {domain.name} domain's robot cannot fall (its environment has no "
                         "setting that ends an episode on a fall); remove it")
    if config.fall_reward and not config.end_on_fall:
        raise RmdslError("fall_reward: it is paid when a fall ends the episode, which only end_on_fall makes it do; "
                         "set end_on_fall=true or remove fall_reward")
    episode = config.max_episode_steps or domain.max_episode_steps
    if config.learning_starts < episode:
        # Hindsight relabelling draws goals from finished episodes: SB3's HER buffer cannot sample before one ends.
        raise RmdslError(f"learning_starts = {config.learning_starts} is shorter than one skill episode "
                         f"(max_episode_steps = {episode}): hindsight relabelling needs a finished episode; "
                         f"use learning_starts >= {episode}")
    return config
