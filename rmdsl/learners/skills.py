"""Training goal-conditioned skills (``rmc skills DOMAIN``): SAC with hindsight relabelling of goals.

The learner is stable-baselines3's SAC on the GoalEnv-style task of
:mod:`rmdsl.envs.goal_env`, with SB3's HER buffer (goals relabelled at
sample time with goals achieved later in the same episode, ``future``).
Deliberate departures from SB3's buffer (:class:`ReachHerBuffer`): a
relabelled transition that reaches its new goal is *terminal*, as the real
episode would have been; SB3 keeps the stored flag, which lets the critic
bootstrap past a goal the episode ends on. Relabelled rewards are computed
from the step's own control cost (kept as an array) and previous position
(SB3 passes ``compute_reward`` empty ``info`` dicts by default, which
dropped both terms until 2026-12-21). And the buffer scales every reward it
hands the learner by ``reward_scale`` (the environment's rewards, and so
the logged returns, stay as the tasks pay them).

The networks see, beside the observation and the goal, the goal's offset
``desired − achieved`` (:class:`GoalOffsetExtractor`): the one input the
way to the goal depends on, which an MLP would otherwise have to learn to
subtract. It is computed inside the network, so relabelled goals change it
as they change the goal.

The run is an ordinary run directory, written by the run layer
(:class:`rmdsl.runs.run_dir.RunDir`: ``config.yaml``, checkpoints with
manifests and replay buffers, resume, ``episodes.csv`` by
:class:`rmdsl.learners.callbacks.TrainingCallback`, ``eval.csv``). Its
``task.rm`` holds a comment only: a skill has no task.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

from rmdsl.compiler.skill_domains import SkillDomain, skill_domain
from rmdsl.envs.goal_env import REACH_REWARD_CONSTANT, GoalReachEnv
from rmdsl.errors import RmdslError
from rmdsl.learners.callbacks import TrainingCallback
from rmdsl.learners.subnormals import flushing_subnormals
from rmdsl.learners.training import TrainResult, evaluation_row, graceful_interrupt
from rmdsl.runs import checkpoint_manifest
from rmdsl.runs.checkpoint_manifest import CheckpointDamaged
from rmdsl.runs.run_dir import EPISODES, EVAL, RunDir
from rmdsl.runs.skill_config import LEGACY, RESUMABLE, SkillConfig, is_skill_config, make_skill_config

__all__ = ["GoalOffsetExtractor", "ReachHerBuffer", "Skill", "evaluate_skill", "load_skill", "make_goal_env",
           "train_skill"]


class GoalOffsetExtractor(BaseFeaturesExtractor):
    """The observation, the goal and ``desired − achieved``, concatenated (see the module docstring)."""

    def __init__(self, observation_space) -> None:
        width = observation_space["observation"].shape[0] + 2 * observation_space["desired_goal"].shape[0]
        super().__init__(observation_space, width)

    def forward(self, observations: dict) -> th.Tensor:
        goal = observations["desired_goal"]
        return th.cat([observations["observation"], goal, goal - observations["achieved_goal"]], dim=1)


class ReachHerBuffer(HerReplayBuffer):
    """SB3's HER buffer whose relabelled transitions get the whole step reward and end where they should.

    A relabelled transition is *terminal* where it reaches its new goal or
    where the environment itself ended the episode (a fall), as the real
    episode would have been; SB3 keeps the stored flag. Its reward is the
    environment's formula (:meth:`rmdsl.envs.goal_env.GoalReachEnv.reward_of`)
    with the step's own control cost, which this buffer keeps as an array,
    and its previous position, the stored observation's: SB3 hands ``compute_reward`` empty ``info``
    dicts unless it deep-copies every step's (``copy_info_dict``, slow and
    large), so relabelled rewards had neither term. Every reward the learner
    samples is scaled by ``reward_scale``.

    A buffer pickled before the array existed (a run started before
    2026-12-21) keeps relabelling as it was trained: success only, no control cost and
    no progress term.

    Args:
        *args: SB3's.
        reward_scale: What every reward the learner samples is multiplied by.
        **kwargs: SB3's.
    """

    reward_scale = 1.0  # what a buffer pickled before the scale existed reads
    step_ctrl: np.ndarray | None = None  # what a buffer pickled before the array existed reads

    def __init__(self, *args, reward_scale: float = 1.0, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.reward_scale = float(reward_scale)
        self.step_ctrl = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)
        self.env_terminated = np.zeros((self.buffer_size, self.n_envs), dtype=bool)

    def add(self, obs, next_obs, action, reward, done, infos) -> None:
        if self.step_ctrl is not None:
            for e, info in enumerate(infos):
                self.step_ctrl[self.pos, e] = info.get("reward_ctrl", 0.0)
                self.env_terminated[self.pos, e] = info.get("env_terminated", False)
        super().add(obs, next_obs, action, reward * self.reward_scale, done, infos)

    def _sample_goals(self, batch_indices, env_indices):
        goals = super()._sample_goals(batch_indices, env_indices)
        self._relabelled = goals  # the goals of the virtual samples being built (read just below)
        return goals

    def _get_virtual_samples(self, batch_indices, env_indices, env=None):
        samples = super()._get_virtual_samples(batch_indices, env_indices, env)
        achieved = self.next_observations["achieved_goal"][batch_indices, env_indices]
        reached = np.asarray(self.env.env_method("compute_terminated", achieved, self._relabelled, None, indices=[0])[0])
        if self.step_ctrl is None:
            rewards = samples.rewards
        else:
            reached = reached | self.env_terminated[batch_indices, env_indices]
            # The position before the step is the stored observation's (the env's previous_achieved_goal).
            before = self.observations["achieved_goal"][batch_indices, env_indices]
            rewards = self.env.env_method("reward_of", achieved, self._relabelled,
                                          self.step_ctrl[batch_indices, env_indices], before,
                                          self.env_terminated[batch_indices, env_indices], indices=[0])[0]
            rewards = self.to_torch(np.asarray(rewards, dtype=np.float32).reshape(-1, 1))
        return samples._replace(dones=self.to_torch(np.asarray(reached, dtype=np.float32).reshape(-1, 1)),
                                rewards=rewards * self.reward_scale)


def make_goal_env(config: SkillConfig, render_mode: str | None = None) -> GoalReachEnv:
    """The goal-reaching environment of a skill configuration (the domain's tolerance and time limit unless set)."""
    domain = skill_domain(config.skill)
    return GoalReachEnv(
        domain,
        config.tolerance if config.tolerance is not None else domain.tolerance,
        config.success_reward,
        config.max_episode_steps or domain.max_episode_steps,
        render_mode=render_mode,
        progress_reward=config.progress_reward,
        chain_goals=config.chain_goals,
        end_on_fall=config.end_on_fall,
        fall_reward=config.fall_reward,
    )


def _build(config: SkillConfig, env) -> SAC:
    # Fused Adam: one kernel per parameter group instead of a Python loop over tensors, about 9% off each
    # update at these sizes (benchmarks/fused_adam.py). A stored run is loaded with the kwargs it was saved with.
    policy_kwargs: dict = {"net_arch": list(config.net_arch), "optimizer_kwargs": {"fused": True}}
    if config.goal_offset:
        policy_kwargs["features_extractor_class"] = GoalOffsetExtractor
    return SAC(
        "MultiInputPolicy", env,
        replay_buffer_class=ReachHerBuffer,
        replay_buffer_kwargs={"n_sampled_goal": config.her_goals, "goal_selection_strategy": "future",
                              "reward_scale": config.reward_scale},
        learning_rate=config.learning_rate, buffer_size=config.buffer_size, learning_starts=config.learning_starts,
        batch_size=config.batch_size, tau=config.tau, gamma=config.gamma, gradient_steps=config.gradient_steps,
        policy_kwargs=policy_kwargs, seed=config.seed, device=config.device, verbose=0,
    )


def evaluate_skill(model, env: GoalReachEnv, episodes: int, seed: int) -> dict:
    """Deterministic episodes towards goals drawn from the domain's box (seeded): returns, successes, distances.

    The keys of :func:`rmdsl.learners.training.evaluate` (a completion is a
    success), and ``mean_final_distance``: how far from its goal each
    episode ended.
    """
    returns, reached, distances = [], [], []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        total, done, success = 0.0, False, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            success = bool(info["is_success"])
            done = terminated or truncated
        returns.append(total)
        reached.append(success)
        distances.append(float(np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"])))
    return {**evaluation_row(returns, [int(r) for r in reached], sum(reached)),
            "mean_final_distance": round(float(np.mean(distances)), 4)}


def _task_text(config: SkillConfig) -> str:
    return (f"# rmc skills: a goal-conditioned skill for the domain {config.skill}; it has no task.\n"
            f"# Use it with: rmc solve TASK --skills RUN\n")


@flushing_subnormals()
def train_skill(config: SkillConfig | None, out: str | Path, resume: bool = False,
                total_steps: int | None = None, progress: bool | None = None,
                keep_models: bool | None = None) -> TrainResult:
    """Trains (or resumes, with ``config`` ``None``) the skill run in ``out``.

    Args:
        config: The configuration of a new run (``None`` to resume).
        out: The run directory.
        resume: Continue from the newest intact checkpoint in ``out``.
        total_steps: On resume, a larger budget (``None`` keeps it).
        progress: On resume, show the progress bar or not.
        keep_models: On resume, keep every checkpoint's model from now on (or stop keeping them).

    Raises:
        RmdslError: An existing run without ``resume``, nothing to resume,
            a run directory that is not a skill run's, or another process
            training it.
    """
    rundir = RunDir(out)
    if resume:
        stored = rundir.read_config()
        if not is_skill_config(stored):
            raise RmdslError(f"{rundir.path} is a task's run, not a skill run; resume it with rmc train --resume {rundir.path}")
        changes = {k: v for k, v in (("total_steps", total_steps), ("progress", progress), ("keep_models", keep_models))
                   if v is not None}
        config = make_skill_config(LEGACY, stored, changes, domain_defaults=False)
        if config.total_steps < int(stored["total_steps"]):
            raise RmdslError(f"{rundir.path} trains to {stored['total_steps']} steps; a resume may train longer, not shorter")
    assert config is not None
    with rundir.writing():
        return _train(config, rundir, resume, stored_steps=int(stored["total_steps"]) if resume else None,
                      stored_keep=bool(stored.get("keep_models", False)) if resume else False)


def _train(config: SkillConfig, rundir: RunDir, resume: bool, stored_steps: int | None,
           stored_keep: bool = False) -> TrainResult:
    if config.torch_threads:
        th.set_num_threads(config.torch_threads)
    env = Monitor(make_goal_env(config))
    episodes_done, hours = 0, 0.0
    if resume:
        model, state = _restore(rundir, env, config.device)
        rundir.extend(config.to_yaml(), config.total_steps, stored_steps)
        if config.keep_models != stored_keep:
            rundir.record_config(config.to_yaml())
        if config.keep_models:
            rundir.keep_model(rundir.latest_checkpoint())  # the one resumed from
        episodes_done, hours = state["episodes"], state["hours"]
        rundir.truncate_log(EPISODES, state["step"], max_episode=episodes_done)
        rundir.truncate_log(EVAL, state["step"])
    else:
        rundir.create(config.to_yaml(), _task_text(config), config.seed)
        model = _build(config, env)
    if model.num_timesteps >= config.total_steps:
        rundir.save_final(model)
        env.close()
        return TrainResult(rundir.path, model.num_timesteps, episodes_done, False)
    model.set_logger(configure(str(rundir.path / "tb"), ["tensorboard"]))
    eval_env = make_goal_env(config)
    callback = TrainingCallback(
        rundir, 2, REACH_REWARD_CONSTANT, config.total_steps, config.checkpoint_every, config.eval_every,
        lambda m: evaluate_skill(m, eval_env, config.eval_episodes, config.seed + 10_000),
        config.progress, episodes_done, config.log_every, hours, keep_models=config.keep_models,
    )
    interrupted = False
    with graceful_interrupt(callback, "rmc skills"):
        try:
            model.learn(total_timesteps=config.total_steps - model.num_timesteps, callback=callback,
                        reset_num_timesteps=not resume, log_interval=None)
        except KeyboardInterrupt:
            interrupted = True
    rundir.save_checkpoint(model, model.num_timesteps, callback.checkpoint_state(), keep_model=config.keep_models)
    if not interrupted:
        rundir.save_final(model)
    env.close()
    eval_env.close()
    return TrainResult(rundir.path, model.num_timesteps, callback.episodes, interrupted)


def _restore(rundir: RunDir, env, device: str) -> tuple[SAC, dict]:
    """The model (with its replay buffer, on ``device``) and ``state.json`` of the newest checkpoint that verifies and loads."""
    problems = []
    for ckpt in rundir.checkpoint_dirs():
        try:
            checkpoint_manifest.verify(ckpt)
            state = rundir.read_state(ckpt)
            try:
                model = SAC.load(ckpt / "model.zip", env=env, device=device)
                model.load_replay_buffer(ckpt / "replay_buffer.pkl")
            except Exception as exc:  # bad bytes fail in zipfile, torch, pickle or SB3 with many types
                raise CheckpointDamaged(ckpt, [("model.zip", f"cannot be loaded ({type(exc).__name__}: {exc})")]) from exc
        except CheckpointDamaged as exc:
            problems.append(str(exc))
            print(f"rmc skills: checkpoint {ckpt.name} is damaged: {exc}", file=sys.stderr)
            continue
        print(f"rmc skills: resuming from checkpoint {ckpt.name} (step {state['step']})", file=sys.stderr)
        rundir.point_latest(ckpt)
        return model, state
    if not problems:
        raise RmdslError(f"{rundir.path} has no complete checkpoint to resume from")
    raise RmdslError(f"{rundir.path}: every checkpoint is damaged, nothing to resume from:\n  " + "\n  ".join(problems))


class Skill:
    """A trained skill, loaded for use: ``predict(skill observation) -> action``.

    Attributes:
        config: The run's configuration.
        domain: Its domain.
        tolerance: How near its goals count as reached.
        model: The SAC model.
    """

    def __init__(self, config: SkillConfig, model) -> None:
        self.config = config
        self.domain: SkillDomain = skill_domain(config.skill)
        self.tolerance = config.tolerance if config.tolerance is not None else self.domain.tolerance
        self.model = model

    def predict(self, obs: dict, deterministic: bool = True) -> np.ndarray:
        return self.model.predict(obs, deterministic=deterministic)[0]


def load_skill(path: str | Path, step: int | None = None) -> Skill:
    """The skill stored in a run directory: its final model, else its newest intact checkpoint's.

    Args:
        path: A skill run.
        step: Use the model of this step instead (a checkpoint's, or one
            that ``keep_models`` kept).

    Raises:
        RmdslError: Not a run directory, a task's run (not a skill's), or no usable model (at ``step``).
    """
    rundir = RunDir(path)
    stored = rundir.read_config()
    if not is_skill_config(stored):
        raise RmdslError(f"{rundir.path} is a task's run, not a skill run (made by rmc skills DOMAIN)")
    config = replace(make_skill_config(LEGACY, stored, domain_defaults=False), progress=False)
    problems = []
    for model_path in rundir.models_to_try(step):
        try:
            rundir.verify_model(model_path)
            # SB3 insists on an env for a model saved with a HER buffer, though only the policy is used.
            return Skill(config, SAC.load(model_path, env=make_goal_env(config), device=config.device))
        except CheckpointDamaged as exc:
            problems.append(str(exc))
        except Exception as exc:  # noqa: BLE001 - bad bytes fail in zipfile, torch or SB3 with many types
            problems.append(f"{model_path}: cannot be loaded ({type(exc).__name__}: {exc})")
    raise RmdslError(f"{rundir.path}: no usable model:\n  " + "\n  ".join(problems))
