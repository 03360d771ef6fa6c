"""Training callbacks: episode logs, progress bar, checkpoints and evaluations."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from rmdsl.runs.run_dir import EPISODES, EVAL, RunDir


class EpisodeTracker:
    """Accumulates machine-level episode statistics from wrapper infos.

    Returns are the *unshaped* machine rewards (``info["rm_reward"]``);
    completions count steps with a positive constant reward (e.g. the 1000s).
    """

    def __init__(self, n_envs: int, num_states: int, reward_constant: np.ndarray) -> None:
        self.const = reward_constant
        self.num_states = num_states
        self.ret = np.zeros(n_envs)
        self.length = np.zeros(n_envs, dtype=np.int64)
        self.completions = np.zeros(n_envs, dtype=np.int64)
        self.visits = np.zeros((n_envs, num_states), dtype=np.int64)

    def update(self, infos, dones) -> list[dict]:
        """Consumes one vectorised step; returns the episodes that ended."""
        finished = []
        for i, info in enumerate(infos):
            if "rm_reward" not in info:
                continue
            self.ret[i] += info["rm_reward"]
            self.length[i] += 1
            if self.const[info["rm_state"], info["rm_valuation"]] > 0:
                self.completions[i] += 1
            self.visits[i, info["rm_next_state"]] += 1
            if dones[i]:
                finished.append(
                    {
                        "return": float(self.ret[i]),
                        "length": int(self.length[i]),
                        "completions": int(self.completions[i]),
                        "terminated": not info.get("TimeLimit.truncated", False),
                        "visits": self.visits[i].copy(),
                    }
                )
                self.ret[i] = 0.0
                self.length[i] = 0
                self.completions[i] = 0
                self.visits[i] = 0
        return finished

    def in_progress(self, steps_per_s: float) -> list[dict]:
        """The episodes running now, as JSON-ready dicts (for a checkpoint's ``state.json``).

        Only environments that have taken a step in their current episode
        count; ``steps_per_s`` is recorded for the row the episode gets if
        it is cut short by a resume.
        """
        return [
            {
                "return": float(self.ret[i]),
                "length": int(self.length[i]),
                "completions": int(self.completions[i]),
                "visits": [int(v) for v in self.visits[i]],
                "steps_per_s": float(steps_per_s),
            }
            for i in range(len(self.length))
            if self.length[i] > 0
        ]


def episode_row(step: int, episode: int, ep: dict, steps_per_s: float, num_states: int, interrupted: bool) -> dict:
    """One ``episodes.csv`` row (see :mod:`rmdsl.runs.run_dir` for the columns).

    Args:
        step: The training step the row is logged at.
        episode: The episode's number (1-based, over the whole run).
        ep: ``return``, ``length``, ``completions``, ``visits`` and, for a
            finished episode, ``terminated``.
        steps_per_s: Training speed when the episode ended.
        num_states: Machine states (one ``visits_u*`` column each).
        interrupted: The run stopped during the episode and resumed with a
            new one (the row holds the steps up to the checkpoint).
    """
    row = {
        "step": step,
        "episode": episode,
        "return": round(ep["return"], 4),
        "length": ep["length"],
        "completions": ep["completions"],
        "terminated": int(bool(ep.get("terminated", False)) and not interrupted),
        "interrupted": int(interrupted),
        "steps_per_s": round(steps_per_s, 2),
    }
    for u in range(num_states):
        row[f"visits_u{u}"] = int(ep["visits"][u])
    return row


class SolvedStop(Exception):
    """Raised by :class:`TrainingCallback` at the end of a rollout after a solved evaluation (``stop_when_solved``).

    Raised where a Ctrl-C stops training, so the model, its replay buffer
    and the step count agree when the caller saves the final checkpoint.

    Attributes:
        step: The step of the solved evaluation.
    """

    def __init__(self, step: int) -> None:
        super().__init__(f"solved at step {step}")
        self.step = step


class TrainingCallback(BaseCallback):
    """Logs episodes (CSV + TensorBoard), shows progress, checkpoints and evaluates.

    Args:
        run: The run directory.
        num_states: Machine states (for the visit-count columns).
        reward_constant: The machine's constant-reward table (for completions).
        total_steps: Target number of environment steps (for the progress bar).
        checkpoint_every: Steps between checkpoints (0: never).
        eval_every: Steps between evaluations (0: never).
        evaluate: Called with the model; returns evaluation statistics.
        progress: Show a progress bar.
        episodes_done: Episodes logged before (when resuming).
        solved: With ``stop_when_solved``: whether an evaluation's statistics
            meet the solved criterion; training then ends at the end of that
            rollout (:class:`SolvedStop`). ``None``: train the whole budget.
        keep_models: Keep every checkpoint's model (:meth:`RunDir.save_checkpoint`).
    """

    def __init__(
        self,
        run: RunDir,
        num_states: int,
        reward_constant: np.ndarray,
        total_steps: int,
        checkpoint_every: int,
        eval_every: int,
        evaluate: Callable[[object], dict] | None,
        progress: bool,
        episodes_done: int = 0,
        log_every: int = 1000,
        hours_done: float = 0.0,
        solved: Callable[[dict], bool] | None = None,
        keep_models: bool = False,
    ) -> None:
        super().__init__()
        self.run = run
        self.num_states = num_states
        self.reward_constant = reward_constant
        self.total_steps = total_steps
        self.checkpoint_every = checkpoint_every
        self.eval_every = eval_every
        self.evaluate = evaluate
        self.progress = progress
        self.episodes = episodes_done
        self.log_every = log_every
        #: Wall-clock hours trained before this process (by the processes that wrote earlier checkpoints).
        self.hours_done = hours_done
        self.tracker: EpisodeTracker | None = None
        self.bar = None
        self.last_return: float | None = None
        self._t0 = 0.0
        self._step0 = 0
        self._next_ckpt = 0
        self._next_eval = 0
        self._next_log = 0
        #: Set by the Ctrl-C handler; honoured at the next consistent point.
        self.stop_requested = False
        self.solved = solved
        self.keep_models = keep_models
        #: The step of the evaluation that met ``solved`` (then training stops at the end of the rollout).
        self.solved_at: int | None = None

    def _on_training_start(self) -> None:
        n_envs = self.training_env.num_envs
        self.tracker = EpisodeTracker(n_envs, self.num_states, self.reward_constant)
        self._t0 = time.perf_counter()
        self._step0 = self.num_timesteps
        if self.checkpoint_every:
            self._next_ckpt = (self.num_timesteps // self.checkpoint_every + 1) * self.checkpoint_every
        if self.eval_every:
            self._next_eval = (self.num_timesteps // self.eval_every + 1) * self.eval_every
        self._next_log = self.num_timesteps + self.log_every
        if self.progress:
            from tqdm import tqdm

            self.bar = tqdm(total=self.total_steps, initial=self.num_timesteps, unit="step", dynamic_ncols=True, smoothing=0.05)

    def hours(self) -> float:
        """Wall-clock hours this run has trained, its earlier processes included.

        Work lost after the checkpoint a resume started from is not counted
        (it is redone, and counted then); evaluations are counted.
        """
        return self.hours_done + (time.perf_counter() - self._t0) / 3600.0

    def steps_per_second(self) -> float:
        dt = time.perf_counter() - self._t0
        return (self.num_timesteps - self._step0) / dt if dt > 0 else 0.0

    def _on_step(self) -> bool:
        infos = self.locals.get("infos", [])
        dones = self.locals.get("dones", np.zeros(len(infos), dtype=bool))
        for ep in self.tracker.update(infos, dones):
            self.episodes += 1
            self.last_return = ep["return"]
            row = episode_row(self.num_timesteps, self.episodes, ep, self.steps_per_second(), self.num_states, False)
            self.run.append_row(EPISODES, row)
            self.logger.record("rm/episode_return", ep["return"])
            self.logger.record("rm/completions", ep["completions"])
            for u in range(self.num_states):
                self.logger.record(f"rm/visits_u{u}", int(ep["visits"][u]))
        if self.bar is not None:
            self.bar.n = self.num_timesteps
            post = {"steps/s": f"{self.steps_per_second():.0f}"}
            if self.last_return is not None:
                post["ep_return"] = f"{self.last_return:.1f}"
            self.bar.set_postfix(post, refresh=False)
            self.bar.update(0)
        if self.num_timesteps >= self._next_log:
            self.logger.record("time/steps_per_s", self.steps_per_second())
            # SB3 dumps only with log_interval; write TensorBoard here instead.
            self.logger.dump(self.num_timesteps)
            self._next_log = self.num_timesteps + self.log_every
        return True

    def _on_rollout_end(self) -> None:
        # At the end of a rollout every collected transition is in the replay
        # buffer, so a checkpoint here holds exactly num_timesteps transitions.
        if self.eval_every and self.evaluate is not None and self.num_timesteps >= self._next_eval:
            self.run_evaluation()
            while self._next_eval <= self.num_timesteps:
                self._next_eval += self.eval_every
        if self.checkpoint_every and self.num_timesteps >= self._next_ckpt:
            self.checkpoint()
            while self._next_ckpt <= self.num_timesteps:
                self._next_ckpt += self.checkpoint_every
        # Solved first: a stop asked for at the same time (the tuner settling the run) would leave it unfinished.
        if self.solved_at is not None:
            raise SolvedStop(self.solved_at)
        if self.stop_requested:
            raise KeyboardInterrupt

    def run_evaluation(self) -> dict:
        stats = self.evaluate(self.model)
        row = {"step": self.num_timesteps, **stats, "hours": round(self.hours(), 6)}
        self.run.append_row(EVAL, row)
        for k, v in stats.items():
            self.logger.record(f"eval/{k}", v)
        if self.solved is not None and self.solved_at is None and self.solved(stats):
            self.solved_at = self.num_timesteps
        return stats

    def checkpoint_state(self) -> dict:
        """What a checkpoint's ``state.json`` records besides the step."""
        running = self.tracker.in_progress(self.steps_per_second()) if self.tracker is not None else []
        return {"episodes": self.episodes, "in_progress": running, "hours": self.hours()}

    def checkpoint(self) -> None:
        self.run.save_checkpoint(self.model, self.num_timesteps, self.checkpoint_state(), keep_model=self.keep_models)

    def log_interrupted(self, in_progress: list[dict], step: int) -> None:
        """Logs the episodes a resume cuts short (running at the checkpoint at ``step``).

        Called before training continues: the environment restarts, so these
        episodes never finish; logging them as ``interrupted`` rows keeps
        every step in exactly one row of ``episodes.csv``.
        """
        for ep in in_progress:
            self.episodes += 1
            row = episode_row(step, self.episodes, ep, ep["steps_per_s"], self.num_states, True)
            self.run.append_row(EPISODES, row)

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.n = self.num_timesteps
            self.bar.refresh()
            self.bar.close()
