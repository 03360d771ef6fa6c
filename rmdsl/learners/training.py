"""Training runs: start, checkpoint, resume, stop cleanly on Ctrl-C.

Resume uses the newest checkpoint that is intact: one whose files match its
manifest (see :mod:`rmdsl.runs.checkpoint_manifest`) and load. Newer
damaged ones are reported (which file, and why) and set aside as
``damaged-step-...``; when no checkpoint is intact, resume fails with an
:class:`~rmdsl.errors.RmdslError` listing every damaged file. Checkpoints
written before manifests existed are unverified: they are tried, and a
failure to load one counts as damage like a manifest mismatch.

With ``stop_when_solved`` a run ends at the end of the rollout whose
evaluation first meets the solved criterion (:mod:`rmdsl.runs.solved`):
its last checkpoint and final model are then at that step, below the
budget, ``solved.json`` records the step, and it is done (a sweep skips
it). Resumed with the setting on, a run whose logged evaluations are
solved already ends at once (its final model is the one it has then,
which is later than the solved step if it trained on without the
setting); resumed with it off, it trains on to its budget.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from stable_baselines3.common.logger import configure

from rmdsl.errors import RmdslError
from rmdsl.learners.callbacks import SolvedStop, TrainingCallback
from rmdsl.runs.config import TrainConfig
from rmdsl.learners.factory import build, build_env, load_model
from rmdsl.learners.obs_normalization import ObsNormalizationCallback
from rmdsl.runs import checkpoint_manifest
from rmdsl.runs.checkpoint_manifest import CheckpointDamaged
from rmdsl.learners.resolved_run import ResolvedRun
from rmdsl.runs.stored import RESUMABLE_KEYS, another_run, resumable_values, stored_differences
from rmdsl.learners.subnormals import flushing_subnormals
from rmdsl.runs.csv_log import log_dicts
from rmdsl.runs.run_dir import EPISODES, EVAL, RunDir
from rmdsl.runs.solved import is_solved


@dataclass
class TrainResult:
    """How a training run ended."""

    run_dir: Path
    steps: int
    episodes: int
    interrupted: bool
    #: With ``stop_when_solved``: the step of the solved evaluation training stopped at (``None``: not solved).
    solved_at: int | None = None


def evaluate(model, env, episodes: int, seed: int | None = None, visits=None) -> dict:
    """Deterministic evaluation episodes: mean/min/max return, completions and successes.

    ``successes`` counts the episodes that ended in a terminal accepting
    machine state (a terminating task done; never for a repeating task);
    ``min_completions`` is the fewest completions (rewards with a positive
    constant) of any episode.

    Returns are the machine's unshaped rewards. Episodes are independent:
    the first step of each tells the model so (``episode_start``), which
    makes a stateful controller (HRM's running option) start afresh.
    ``visits``, a :class:`rmdsl.learners.visits.VisitCounter`, counts every
    episode's machine states and arrows.
    """
    returns, completions, successes = [], [], 0
    const = _constant_table(env)
    accepting_end = _accepting_terminal(env)
    for k in range(episodes):
        obs, reset_info = env.reset(seed=None if seed is None else seed + k)
        if visits is not None:
            visits.start(reset_info["rm_state"])
        done = False
        total, count = 0.0, 0
        start = True
        while not done:
            action, _ = model.predict(obs, episode_start=np.array([start]), deterministic=True)
            start = False
            obs, _, terminated, truncated, info = env.step(action)
            total += info["rm_reward"]
            if visits is not None:
                visits.step(info["rm_state"], info["rm_next_state"])
            if const[info["rm_state"], info["rm_valuation"]] > 0:
                count += 1
            done = terminated or truncated
        successes += bool(accepting_end[info["rm_next_state"]])
        returns.append(total)
        completions.append(count)
    return evaluation_row(returns, completions, successes)


def evaluation_row(returns: list[float], completions: list[int], successes: int) -> dict:
    """The summary of evaluation episodes that ``eval.csv`` records (one owner of its keys)."""
    return {
        "mean_return": float(np.mean(returns)),
        "min_return": float(np.min(returns)),
        "max_return": float(np.max(returns)),
        "mean_completions": float(np.mean(completions)),
        "min_completions": int(np.min(completions)),
        "successes": int(successes),
    }


def _machine_env(env):
    inner = env
    while not hasattr(inner, "tables"):
        inner = inner.env
    return inner


def _constant_table(env) -> np.ndarray:
    return _machine_env(env).tables.reward_constant


def _accepting_terminal(env) -> np.ndarray:
    """``bool [num_states]``: the states where a terminating task is done, its specification satisfied."""
    machine = _machine_env(env).machine
    ends = np.zeros(machine.num_states, dtype=bool)
    ends[sorted(machine.terminal & machine.accepting)] = True
    return ends


@contextlib.contextmanager
def graceful_interrupt(callback: TrainingCallback, command: str = "rmc train"):
    """First Ctrl-C: stop at the end of the current rollout (a consistent state); second: abort.

    Args:
        callback: The training callback whose ``stop_requested`` ends the loop.
        command: The command named in the message (``rmc skills`` trains through here too).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        if callback.stop_requested:
            raise KeyboardInterrupt
        callback.stop_requested = True
        print(f"\n{command}: stopping after this step to save a checkpoint (Ctrl-C again to abort)", file=sys.stderr)

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@flushing_subnormals()
def train(run: ResolvedRun | TrainConfig, out: str | Path, resume: bool = False, skill=None) -> TrainResult:
    """Trains (or resumes) a run in ``out``, with subnormal floats flushed to zero meanwhile.

    The flush (:mod:`rmdsl.learners.subnormals`) keeps critics whose L2
    leaves subnormal weights fast; the caller's float mode is restored on
    return.

    Args:
        run: The resolved run (:class:`ResolvedRun`), or a configuration to
            resolve. When resuming, the run is the one stored in ``out``
            (:meth:`ResolvedRun.stored`): a configuration then only gives
            the new values of :data:`RESUMABLE_KEYS`, and a resolved run
            must agree with the stored one in every other setting (one read
            from ``out`` is the stored one: nothing is compared). A resumed
            run's model is the checkpoint's, loaded; none is built.
        out: The run directory.
        resume: Continue from the last checkpoint in ``out``.
        skill: For a new run with ``init_from_skills``, the skill to seed it
            with instead of the one stored there (anything with ``predict``,
            ``tolerance`` and ``domain``, such as a scripted controller); see
            :mod:`rmdsl.learners.skill_init`. A resumed run is never seeded.

    Raises:
        RmdslError: Bad configuration, an existing run without ``resume``, a
            resolved run that is not the stored one, nothing to resume (no
            checkpoint, or every one damaged: the message names each damaged
            file and why), or another process training the same run (its
            writer lock, :meth:`RunDir.writer_lock`, names it).
    """
    rundir = RunDir(out)
    if resume and not rundir.path.is_dir():
        return _train(run, rundir, resume, skill)  # nothing to lock: it fails with the stored run's message
    with rundir.writing():
        return _train(run, rundir, resume, skill)


def _train(run: ResolvedRun | TrainConfig, rundir: RunDir, resume: bool, skill=None) -> TrainResult:
    """:func:`train`'s body, with the run's writer lock held."""
    out = rundir.path
    episodes_done = 0
    if isinstance(run, TrainConfig):
        changes = {k: getattr(run, k) for k in RESUMABLE_KEYS}
        run = ResolvedRun.stored(out, **changes) if resume else ResolvedRun.resolve(run)
    elif resume and not run.is_stored_in(out):
        _check_is_stored(run, rundir)
    # Imported here: seeding composes skills (rmdsl.learners.composed), which evaluate with this module.
    from rmdsl.learners import skill_init

    config, task = run.config, run.task
    repeating = not task.machine.terminal

    def solved(stats: dict) -> bool:
        return is_solved(stats["min_completions"], stats["successes"], repeating, config.eval_episodes)

    seeding = config.init_from_skills is not None and not resume
    if seeding:  # checked before the run directory exists, so that a bad skill run leaves nothing behind
        if skill is None:
            skill = skill_init.load_seed_skill(run)
        else:
            skill_init.check_seed_skill(run, skill)
    elif resume and config.init_from_skills is not None:
        skill_init.check_seeded(rundir)
    # A resume loads the checkpoint's model (_restore): building one here would only be thrown away.
    setup = build(run, tensorboard_log=None, with_model=not resume)
    if not resume:
        rundir.create(config.to_yaml(), task.source, config.seed)
    model = setup.model
    in_progress: list[dict] = []
    hours_done = 0.0
    cloning = None
    if resume:
        model, state = _restore(rundir, run, setup)
        try:  # before the run directory changes: a resume that cannot go on leaves it as it was
            cloning = skill_init.keep_cloning(run, model, rundir)
        except RmdslError:
            setup.env.close()
            raise
        # The stored values of the settings a resume may change (read once, where the run was resolved from).
        stored = run.stored_resumable if run.is_stored_in(out) else resumable_values(rundir.read_config())
        if not config.stop_when_solved:
            rundir.forget_solved()  # also after a kill between the config's rewrite and solved.json's removal
        rundir.extend(config.to_yaml(), config.total_steps, stored["total_steps"])
        if config.stop_when_solved != stored["stop_when_solved"]:
            rundir.set_stop_when_solved(config.to_yaml(), config.stop_when_solved)
        if config.keep_models != stored["keep_models"]:
            rundir.record_config(config.to_yaml())
        if config.keep_models:
            rundir.keep_model(rundir.latest_checkpoint())  # the one resumed from (_restore pointed LATEST at it)
        episodes_done = state["episodes"]
        step = state["step"]
        # Rows logged after the checkpoint describe work that is being redone.
        rundir.truncate_log(EPISODES, step, max_episode=episodes_done)
        rundir.truncate_log(EVAL, step)
        solved_at = _first_solved(rundir, solved) if config.stop_when_solved else None
        if step >= config.total_steps or solved_at is not None:
            # Nothing to train, but a stop after the last checkpoint (Ctrl-C on the last step, a kill)
            # left no final model, or the one of a shorter earlier target: the final model is this one.
            if solved_at is not None:
                rundir.mark_solved(solved_at)
            rundir.save_final(model)
            setup.env.close()
            return TrainResult(rundir.path, step, episodes_done, False, solved_at)
        in_progress = state["in_progress"]
        hours_done = state["hours"]
    model.set_logger(configure(str(rundir.path / "tb"), ["tensorboard"]))
    eval_env = build_env(run, shaped=False)

    def do_eval(m) -> dict:
        return evaluate(m, eval_env, config.eval_episodes, seed=config.seed + 10_000)

    if seeding:
        seeded = skill_init.seed_run(run, model, setup.env, rundir, skill, do_eval)
        ev = seeded.evaluation
        skill_init.say(seeded, solved(ev), config.total_steps)
        episodes_done, hours_done = seeded.episodes, seeded.hours
        rundir.save_checkpoint(model, model.num_timesteps, {"episodes": episodes_done, "in_progress": [],
                                                            "hours": hours_done}, keep_model=config.keep_models)
        skill_init.write_seeded(rundir, seeded)  # last: the run is seeded once this file exists
        cloning = skill_init.keep_cloning(run, model, rundir)

    callback = TrainingCallback(
        rundir,
        task.machine.num_states,
        task.machine.tables.reward_constant,
        config.total_steps,
        config.checkpoint_every,
        config.eval_every,
        do_eval,
        config.progress,
        episodes_done,
        config.log_every,
        hours_done,
        solved if config.stop_when_solved else None,
        keep_models=config.keep_models,
    )
    # The environment restarts now: the episodes running at the checkpoint end here.
    callback.log_interrupted(in_progress, model.num_timesteps)
    remaining = config.total_steps - model.num_timesteps
    if config.stop_when_solved and seeding:
        callback.solved_at = _first_solved(rundir, solved)  # the seeded policy's evaluation may solve the task
        if callback.solved_at is not None:
            remaining = 0
    interrupted = False
    with graceful_interrupt(callback):
        try:
            callbacks = [callback, ObsNormalizationCallback()] if config.normalize_obs else [callback]
            if cloning is not None:
                callbacks.append(cloning)
            if remaining > 0:  # a seeded run's demonstrations may already have taken every step
                # A seeded run's demonstrations are its first steps: learning continues their count.
                model.learn(total_timesteps=remaining, callback=callbacks, reset_num_timesteps=not (resume or seeding),
                            log_interval=None)
        except KeyboardInterrupt:
            interrupted = True
        except SolvedStop:
            pass  # callback.solved_at says where: the run is done
    # Final (or interrupted) state: always leave a checkpoint behind.
    rundir.save_checkpoint(model, model.num_timesteps, callback.checkpoint_state(), keep_model=config.keep_models)
    if not interrupted:
        if callback.solved_at is not None:
            rundir.mark_solved(callback.solved_at)
        rundir.save_final(model)
    setup.env.close()
    eval_env.close()
    return TrainResult(rundir.path, model.num_timesteps, callback.episodes, interrupted, callback.solved_at)


def _first_solved(rundir: RunDir, solved) -> int | None:
    """The step of the first evaluation in the run's ``eval.csv`` that ``solved`` accepts (``None``: none)."""
    path = rundir.path / EVAL
    if not path.is_file():
        return None
    for row in log_dicts(path):
        try:
            stats = {"min_completions": float(row["min_completions"]), "successes": float(row["successes"])}
            step = int(float(row["step"]))
        except (KeyError, TypeError, ValueError):
            continue  # a row cut short by a kill says nothing
        if solved(stats):
            return step
    return None


def _check_is_stored(run: ResolvedRun, rundir: RunDir) -> None:
    """Fails unless ``run`` is the run stored in ``rundir`` (never mixed results)."""
    found = stored_differences(rundir.path, run.config, run.task.source)
    if found:
        raise another_run(rundir.path, found)


def _restore(run: RunDir, resolved: ResolvedRun, setup) -> tuple[object, dict]:
    """The model and ``state.json`` of the newest intact checkpoint (see the module docstring).

    Reports each damaged checkpoint and the one used on stderr, sets the
    damaged ones aside and points ``LATEST`` at the one used.

    Raises:
        RmdslError: No checkpoint, or none intact (naming every problem).
    """
    candidates = run.checkpoint_dirs()
    if not candidates:
        raise RmdslError(f"{run.path} has no complete checkpoint to resume from")
    damaged: list[CheckpointDamaged] = []
    for ckpt in candidates:
        try:
            verified = checkpoint_manifest.verify(ckpt)
            state = run.read_state(ckpt)
            model = _load_checkpoint(resolved, setup, ckpt, state, verified)
        except CheckpointDamaged as exc:
            damaged.append(exc)
            _say(f"checkpoint {ckpt.name} is damaged: {exc}")
            continue
        for exc in damaged:
            _say(f"set aside damaged checkpoint {exc.checkpoint.name} as {run.set_aside(exc.checkpoint).name}")
        note = "" if verified else " (written before checkpoint manifests: unverified, but it loaded)"
        _say(f"resuming from checkpoint {ckpt.name} (step {state['step']}){note}")
        run.point_latest(ckpt)
        return model, state
    details = "\n".join(f"  {exc}" for exc in damaged)
    raise RmdslError(f"{run.path}: every checkpoint is damaged, nothing to resume from:\n{details}")


def _load_checkpoint(run: ResolvedRun, setup, ckpt: Path, state: dict, verified: bool):
    """Loads a checkpoint's model (and replay buffer) onto the run's env.

    Raises:
        CheckpointDamaged: A file cannot be loaded or does not agree with
            ``state.json``.
    """
    def failure(name: str, exc: BaseException) -> CheckpointDamaged:
        # The loaders (zipfile, torch, pickle, SB3) fail on bad bytes with many
        # exception types, hence the broad catches below; the message keeps
        # the type and text. A verified file that fails to load was saved by
        # an incompatible version (or rmdsl has a bug): say so.
        why = f"cannot be loaded ({type(exc).__name__}: {exc})"
        if verified:
            why += "; it matches its manifest, so it was probably written by another version of rmdsl or its libraries"
        return CheckpointDamaged(ckpt, [(name, why)])

    try:
        model = load_model(run, ckpt / "model.zip", setup.env)
    except Exception as exc:
        raise failure("model.zip", exc) from exc
    if model.num_timesteps != state["step"]:
        raise CheckpointDamaged(ckpt, [("model.zip", f"holds step {model.num_timesteps}, state.json says {state['step']}")])
    if getattr(model, "replay_buffer", None) is not None and hasattr(model, "load_replay_buffer"):
        # Off-policy learners always save their buffer; resuming without it
        # would silently restart learning from an empty one.
        buffer = ckpt / "replay_buffer.pkl"
        if not buffer.is_file():
            raise CheckpointDamaged(ckpt, [(buffer.name, "missing")])
        try:
            model.load_replay_buffer(buffer)
        except Exception as exc:
            raise failure(buffer.name, exc) from exc
        reset = getattr(model.replay_buffer, "reset_episode_links", None)
        if reset is not None:
            reset()
    return model


def _say(message: str) -> None:
    print(f"rmc train: {message}", file=sys.stderr)
