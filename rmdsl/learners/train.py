"""Training runs: start, checkpoint, resume, stop cleanly on Ctrl-C."""

from __future__ import annotations

import contextlib
import json
import signal
import sys
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from stable_baselines3.common.logger import configure

from rmdsl.errors import RmdslError
from rmdsl.learners.callbacks import TrainingCallback
from rmdsl.learners.config import TrainConfig, make_config
from rmdsl.learners.factory import build, build_env, load_model
from rmdsl.learners.run_dir import EPISODES, EVAL, RunDir


@dataclass
class TrainResult:
    """How a training run ended."""

    run_dir: Path
    steps: int
    episodes: int
    interrupted: bool


def evaluate(model, env, episodes: int, seed: int | None = None) -> dict:
    """Deterministic evaluation episodes: mean/min/max return and completions.

    Returns are the machine's unshaped rewards. Episodes are independent:
    the first step of each tells the model so (``episode_start``), which
    makes a stateful controller (HRM's running option) start afresh.
    """
    returns, completions = [], []
    const = _constant_table(env)
    for k in range(episodes):
        obs, _ = env.reset(seed=None if seed is None else seed + k)
        done = False
        total, count = 0.0, 0
        start = True
        while not done:
            action, _ = model.predict(obs, episode_start=np.array([start]), deterministic=True)
            start = False
            obs, _, terminated, truncated, info = env.step(action)
            total += info["rm_reward"]
            if const[info["rm_state"], info["rm_valuation"]] > 0:
                count += 1
            done = terminated or truncated
        returns.append(total)
        completions.append(count)
    return {
        "mean_return": float(np.mean(returns)),
        "min_return": float(np.min(returns)),
        "max_return": float(np.max(returns)),
        "mean_completions": float(np.mean(completions)),
    }


def _constant_table(env) -> np.ndarray:
    inner = env
    while not hasattr(inner, "tables"):
        inner = inner.env
    return inner.tables.reward_constant


@contextlib.contextmanager
def _graceful_interrupt(callback: TrainingCallback):
    """First Ctrl-C: stop at the end of the current rollout (a consistent state); second: abort."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        if callback.stop_requested:
            raise KeyboardInterrupt
        callback.stop_requested = True
        print("\nrmc train: stopping after this step to save a checkpoint (Ctrl-C again to abort)", file=sys.stderr)

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def train(config: TrainConfig, out: str | Path, resume: bool = False) -> TrainResult:
    """Trains (or resumes) a run in ``out``.

    Args:
        config: The resolved configuration (ignored when resuming: the run's
            stored configuration is used, except ``total_steps``).
        out: The run directory.
        resume: Continue from the last checkpoint in ``out``.

    Raises:
        RmdslError: Bad configuration, an existing run without ``resume``, or
            nothing to resume.
    """
    run = RunDir(out)
    episodes_done = 0
    if resume:
        stored = run.read_config()
        # Only the step budget and the progress bar may change on resume.
        stored["total_steps"] = config.total_steps
        stored["progress"] = config.progress
        config = make_config(stored)
    setup = build(config, tensorboard_log=None)
    task = setup.task
    if not resume:
        run.create(config.to_yaml(), task.source, config.seed)
    model = setup.model
    if resume:
        ckpt = run.latest_checkpoint()
        if ckpt is None:
            raise RmdslError(f"{run.path} has no complete checkpoint to resume from")
        model = load_model(config, ckpt / "model.zip", setup.env, task)
        if (ckpt / "replay_buffer.pkl").exists() and hasattr(model, "load_replay_buffer"):
            model.load_replay_buffer(ckpt / "replay_buffer.pkl")
            reset = getattr(model.replay_buffer, "reset_episode_links", None)
            if reset is not None:
                reset()
        state = json.loads((ckpt / "state.json").read_text(encoding="utf-8"))
        episodes_done = int(state.get("episodes", 0))
        step = int(state["step"])
        # Rows logged after the checkpoint describe work that is being redone.
        run.truncate_log(EPISODES, step)
        run.truncate_log(EVAL, step)
        if step >= config.total_steps:
            return TrainResult(run.path, step, episodes_done, False)
    model.set_logger(configure(str(run.path / "tb"), ["tensorboard"]))
    eval_env = build_env(config, task, shaped=False)

    def do_eval(m) -> dict:
        return evaluate(m, eval_env, config.eval_episodes, seed=config.seed + 10_000)

    callback = TrainingCallback(
        run,
        task.machine.num_states,
        task.machine.tables.reward_constant,
        config.total_steps,
        config.checkpoint_every,
        config.eval_every,
        do_eval,
        config.progress,
        episodes_done,
        config.log_every,
    )
    remaining = config.total_steps - model.num_timesteps
    interrupted = False
    with _graceful_interrupt(callback):
        try:
            model.learn(total_timesteps=remaining, callback=callback, reset_num_timesteps=not resume, log_interval=None)
        except KeyboardInterrupt:
            interrupted = True
    # Final (or interrupted) state: always leave a checkpoint behind.
    run.save_checkpoint(model, model.num_timesteps, {"episodes": callback.episodes})
    if not interrupted:
        model.save(run.path / "final_model.zip")
    setup.env.close()
    eval_env.close()
    return TrainResult(run.path, model.num_timesteps, callback.episodes, interrupted)
