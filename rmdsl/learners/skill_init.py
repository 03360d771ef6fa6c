"""Seeding a CRM run from a skill run (``rmc train TASK --init-from-skills RUN``).

The skill of ``RUN`` (``rmc skills``), composed by the task's machine
(:class:`rmdsl.learners.composed.ComposedPolicy`), already completes the
task; seeding hands that to the run, once, when it is created:

1. **Demonstrations.** ``init_episodes`` episodes of the composed policy in
   the run's own training environment, episode ``k`` reset with seed
   ``seed + DEMO_SEED_OFFSET + k``. Each real step goes into the run's
   replay buffer through its ``add`` (so CRM expands it over every machine
   state at sample time, as any other step) with the action as the learner
   stores its own (:meth:`~stable_baselines3.common.policies.BasePolicy.scale_action`).
   The demonstrations *are* the run's first steps: ``num_timesteps``, the
   progress bar, ``episodes.csv`` (one row per episode) and the checkpoints
   count them, so a run's step count is every environment step it took in
   the task (the skill run's own steps are not counted: they are shared by
   every task of the domain).
2. **Behaviour cloning.** The actor is fitted, by mean squared error on its
   deterministic action, to the composed actions in the observations the
   demonstrations visited (the machine-state one-hot included), for
   ``init_bc_steps`` Adam steps of :data:`~rmdsl.learners.demo_cloning.BC_BATCH`
   samples at :data:`~rmdsl.learners.demo_cloning.BC_LEARNING_RATE`; a
   deterministic actor's target network is then set to it. SAC and TQC are
   cloned by the mean of their squashed Gaussian. With ``init_bc_keep_steps``
   the cloning goes on, fading, while the run fine-tunes
   (:mod:`rmdsl.learners.demo_cloning`; the demonstrations are then kept in
   the run directory).
3. **Critics** (optional, ``init_critic_steps``): the learner's own update on
   the buffer, with the actor's parameters frozen, so that the critics learn
   the cloned policy's values before the actor follows them.

A deterministic evaluation then records what the seeded policy does (a row
of ``eval.csv`` at the seeded step, when the run evaluates at all), a
checkpoint holds the seeded model and buffer, and last :data:`SEEDED`
is written atomically: a run whose seeding did not finish has no such file,
and :func:`check_seeded` refuses to resume it (its checkpoints, if any,
would resume as if seeded). A resumed run is never seeded again.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rmdsl.errors import RmdslError
from rmdsl.fileio import write_text_atomic
from rmdsl.learners.callbacks import EpisodeTracker, episode_row
from rmdsl.learners.composed import ComposedPolicy, check_domain
from rmdsl.learners.demo_cloning import DEMONSTRATIONS, ActorCloner, KeepCloning, read_demonstrations, \
    write_demonstrations
from rmdsl.learners.resolved_run import ResolvedRun
from rmdsl.runs.run_dir import EPISODES, EVAL, RunDir

__all__ = ["DEMO_SEED_OFFSET", "SEEDED", "Seeding", "check_seeded", "keep_cloning", "load_seed_skill", "seed_run"]

#: The file that says a run's seeding finished (its contents: :meth:`Seeding.record`).
SEEDED = "seeded.json"
#: Demonstration episodes are seeded apart from training (SB3's seed) and evaluation (``seed + 10000``).
DEMO_SEED_OFFSET = 20_000


@dataclass
class Seeding:
    """What seeding did (and :data:`SEEDED`'s contents).

    Attributes:
        skills: The skill run, as configured.
        episodes: Demonstration episodes.
        steps: Their steps (the run's first ``steps`` steps).
        completions: Completions per demonstration episode.
        successes: Demonstration episodes that ended in the success state.
        bc_steps: Behaviour-cloning steps.
        bc_loss: The last behaviour-cloning batch's mean squared error (``None`` without cloning).
        critic_steps: Critic-only gradient steps.
        evaluation: The seeded policy's deterministic evaluation (:func:`rmdsl.learners.training.evaluate`).
        hours: Wall-clock hours the seeding took.
    """

    skills: str
    episodes: int
    steps: int
    completions: list[int]
    successes: int
    bc_steps: int
    bc_loss: float | None
    critic_steps: int
    evaluation: dict
    hours: float

    def record(self) -> str:
        """The JSON text of :data:`SEEDED`."""
        return json.dumps(self.__dict__, indent=1) + "\n"


def load_seed_skill(run: ResolvedRun):
    """The skill of ``run.config.init_from_skills``, checked against the run's task.

    Raises:
        RmdslError: No run there, not a skill run, no usable model, or a
            skill of another environment (or of one made with other settings).
    """
    from rmdsl.learners.skills import load_skill

    path = run.config.init_from_skills
    try:
        skill = load_skill(path)
    except RmdslError as exc:
        raise RmdslError(f"init_from_skills: {exc}") from None
    check_seed_skill(run, skill)
    return skill


def check_seed_skill(run: ResolvedRun, skill) -> None:
    """Fails unless ``skill`` (with its ``domain``) drives the run's task, on its environment.

    Raises:
        RmdslError: Another environment or other settings, or a task the skill
            cannot be composed into (naming the edge).
    """
    check_domain(run.task, run.env_id, skill.domain, run.config.task)
    ComposedPolicy(skill, run.task, skill.domain)  # the planner refuses what it cannot compose, before any file exists


def check_seeded(rundir: RunDir) -> None:
    """Fails when a run made with ``init_from_skills`` did not finish its seeding (see the module docstring).

    Raises:
        RmdslError: No :data:`SEEDED` in the run.
    """
    if not (rundir.path / SEEDED).is_file():
        raise RmdslError(f"{rundir.path} was to be seeded from skills (init_from_skills) but its seeding did not "
                         f"finish (no {SEEDED}): resuming would train an unseeded run as if seeded; start the run "
                         "again in a new --out")


def seed_run(run: ResolvedRun, model, env, rundir: RunDir, skill, evaluate) -> Seeding:
    """Seeds a new run's model (module docstring, steps 1-3) and evaluates it; checkpoints and records nothing.

    Args:
        run: The run.
        model: Its freshly built learner (logger set), with an empty CRM replay buffer.
        env: Its training environment (the one the model's vectorised env wraps).
        rundir: The run directory (``episodes.csv`` and ``eval.csv`` rows are written).
        skill: The skill (:func:`load_seed_skill`), or anything with ``predict``,
            ``tolerance`` and ``domain``.
        evaluate: ``evaluate(model) -> dict``, the run's own evaluation.
    """
    config, task = run.config, run.task
    t0 = time.perf_counter()
    policy = ComposedPolicy(skill, task, skill.domain)
    num_states = task.machine.num_states
    tracker = EpisodeTracker(1, num_states, task.machine.tables.reward_constant)
    observations, actions, completions, successes = [], [], [], 0
    accepting = task.machine.terminal & task.machine.accepting
    for k in range(config.init_episodes):
        obs, _ = env.reset(seed=config.seed + DEMO_SEED_OFFSET + k)
        start, done = True, False
        while not done:
            action, _ = policy.predict(obs, episode_start=np.array([start]), deterministic=True)
            start = False
            next_obs, reward, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            stored = model.policy.scale_action(np.asarray(action, dtype=np.float32))
            model.replay_buffer.add(obs[None], next_obs[None], stored[None], np.array([reward]), np.array([done]),
                                    [info])
            observations.append(obs)
            actions.append(stored)
            model.num_timesteps += 1
            for ep in tracker.update([info], [done]):
                rate = model.num_timesteps / max(time.perf_counter() - t0, 1e-9)
                rundir.append_row(EPISODES, episode_row(model.num_timesteps, k + 1, ep, rate, num_states, False))
                completions.append(ep["completions"])
            obs = next_obs
        successes += info["rm_next_state"] in accepting
    if config.init_bc_keep_steps:
        write_demonstrations(rundir.path, np.asarray(observations), np.asarray(actions))
    bc_loss = clone_actor(model, config.algo, np.asarray(observations), np.asarray(actions), config.init_bc_steps)
    if config.init_critic_steps:
        train_critics(model, config.init_critic_steps)
    stats = evaluate(model)
    hours = (time.perf_counter() - t0) / 3600.0
    if config.eval_every:
        rundir.append_row(EVAL, {"step": model.num_timesteps, **stats, "hours": round(hours, 6)})
    return Seeding(str(config.init_from_skills), config.init_episodes, model.num_timesteps, completions, int(successes),
                   config.init_bc_steps, bc_loss, config.init_critic_steps, stats, hours)


def clone_actor(model, algo: str, observations: np.ndarray, actions: np.ndarray, steps: int) -> float | None:
    """Fits the actor to ``actions`` (scaled) in ``observations`` by MSE (module docstring, step 2); the last loss.

    The learner's random state is left as it was (the batches are drawn from
    a generator of their own, seeded by the data's size), so seeding does
    not shift the training that follows it by a draw.
    """
    if steps == 0:
        return None
    cloner = ActorCloner(model, algo, observations, actions)
    draws = np.random.default_rng(len(observations))
    model.actor.set_training_mode(True)
    loss = None
    for _ in range(steps):
        loss = cloner.step(draws)
    model.actor.set_training_mode(False)
    target_actor = getattr(model, "actor_target", None)
    if target_actor is not None:  # TD3, DDPG: their target policy is the cloned one too
        target_actor.load_state_dict(model.actor.state_dict())
    return loss


def keep_cloning(run: ResolvedRun, model, rundir: RunDir) -> KeepCloning | None:
    """The callback that keeps cloning while a seeded run fine-tunes (``init_bc_keep_steps``), or ``None``.

    Reads the seeded step from :data:`SEEDED` and the demonstrations from
    the run directory, so it serves a resumed run as a new one; ``None``
    without reading them once the window is over.

    Raises:
        RmdslError: A file of the seeding is missing or damaged, or of another run's shapes.
    """
    config = run.config
    if config.init_from_skills is None or not config.init_bc_keep_steps:
        return None
    try:
        start = int(json.loads((rundir.path / SEEDED).read_text())["steps"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise RmdslError(f"{rundir.path / SEEDED}: cannot read the seeded step ({exc})") from None
    if model.num_timesteps >= start + config.init_bc_keep_steps:
        return None  # the window is over: the demonstrations are no longer needed
    observations, actions = read_demonstrations(rundir.path)
    want = (model.observation_space.shape[0], model.action_space.shape[0])
    if (observations.shape[1], actions.shape[1]) != want:
        raise RmdslError(f"{rundir.path / DEMONSTRATIONS}: demonstrations of {observations.shape[1]}-wide observations "
                         f"and {actions.shape[1]}-wide actions, but the run's are {want[0]} and {want[1]} wide "
                         "(the file of another run?)")
    cloner = ActorCloner(model, config.algo, observations, actions)
    return KeepCloning(cloner, start, config.init_bc_keep_steps, config.gradient_steps)


def train_critics(model, steps: int) -> None:
    """``steps`` of the learner's own update (``model.train``) with the actor's parameters frozen (step 3).

    The actor's loss still flows into the critics' graph but changes no actor
    parameter (its optimiser skips parameters without gradients); the
    target actor of TD3 and DDPG is Polyak-averaged towards the same actor.
    """
    frozen = [p for p in model.actor.parameters() if p.requires_grad]
    for p in frozen:
        p.requires_grad_(False)
    try:
        model.train(gradient_steps=steps, batch_size=model.batch_size)
    finally:
        for p in frozen:
            p.requires_grad_(True)


def write_seeded(rundir: RunDir, seeding: Seeding) -> Path:
    """Writes :data:`SEEDED` atomically (after the seeded checkpoint: the last act of seeding)."""
    path = rundir.path / SEEDED
    write_text_atomic(path, seeding.record())
    return path


def say(seeding: Seeding, solved: bool, total_steps: int) -> None:
    """One line on stderr: what seeding did and what the seeded policy does.

    A second line when the demonstrations took the run's whole budget
    (``total_steps``) or more: the run ends after them, with their steps
    (they are not cut short: an episode is demonstrated whole).
    """
    ev = seeding.evaluation
    loss = "" if seeding.bc_loss is None else f", behaviour-cloned {seeding.bc_steps} steps (MSE {seeding.bc_loss:.2g})"
    critics = f", critics {seeding.critic_steps} steps" if seeding.critic_steps else ""
    print(f"rmc train: seeded from skills {seeding.skills}: {seeding.episodes} episodes ({seeding.steps} steps, "
          f"{sum(seeding.completions)} completions, {seeding.successes} successes){loss}{critics}; at step "
          f"{seeding.steps} the policy returns {ev['mean_return']:.1f} (min {ev['min_completions']} completions, "
          f"{ev['successes']} successes): solved {'yes' if solved else 'no'}", file=sys.stderr)
    if seeding.steps >= total_steps:
        print(f"rmc train: the demonstrations took {seeding.steps} steps, the run's whole budget ({total_steps}): it "
              f"ends after them; to train after them, give more --steps than {seeding.steps} (or fewer "
              "init_episodes)", file=sys.stderr)
