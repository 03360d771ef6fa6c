"""Finding and reading run directories for a report: what each run is and what it logged.

A run directory is recognised by its files, not by where it lies: a folder
with ``config.yaml`` and ``episodes.csv`` or ``task.rm`` (what ``rmc
train`` writes first; a run that has not finished an episode yet has no
``episodes.csv``). Its task and method labels come from its stored
configuration through :mod:`rmdsl.runs.names`, resolved by
:func:`rmdsl.runs.config.make_config` (so an HRM run whose ``algo`` is
``null`` is ``ddpg-hrm``, as training resolved it). Sweeps put runs at
``OUT/<task>/<method>/seed<k>``, but nothing here depends on that layout.

Reading is tolerant of runs still being written (a last line without its
newline is a row being appended: it is left out) and strict about damage
(a cell that is not a number, steps going backwards): that is an
:class:`~rmdsl.errors.RmdslError` naming the file and line.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rmdsl.errors import RmdslError
from rmdsl.runs.config import make_config
from rmdsl.runs.csv_log import check_log, log_records
from rmdsl.runs.names import run_method_label, task_label
from rmdsl.runs.run_dir import CONFIG, EPISODES, FINAL_MODEL, SOLVED, TASK, RunDir, last_evaluation, read_progress

__all__ = ["Episodes", "Run", "find_runs", "read_episodes", "read_run", "read_runs", "wall_clock_hours"]


@dataclass(frozen=True)
class Episodes:
    """The finished episodes of a run, in log order (rows marked ``interrupted`` left out).

    Attributes:
        step: The training step each episode ended at (non-decreasing).
        ret: Each episode's (unshaped) return.
        completions: Each episode's completions (NaN where the log has no such column).
        last_step: The step of the log's last row, interrupted ones included (0 for none).
        hours: Training wall-clock hours estimated from the log (see :func:`wall_clock_hours`),
            NaN when the log has no ``steps_per_s`` column.
    """

    step: np.ndarray
    ret: np.ndarray
    completions: np.ndarray
    last_step: int
    hours: float

    @staticmethod
    def empty() -> "Episodes":
        none = np.zeros(0)
        return Episodes(none.astype(np.int64), none, none, 0, 0.0)


@dataclass(frozen=True)
class Run:
    """One run directory, as a report sees it.

    Attributes:
        path: The run directory.
        task: Its task label (``half_cheetah_task1``).
        method: Its method label (``ddpg-crm``, ``ddpg-hrm-shaping``).
        seed: Its seed.
        total_steps: The steps it was configured for, or how far it got when
            that is further: a run resumed to train longer (``rmc train
            --resume --steps``, a sweep whose ``steps`` grew) keeps its first
            ``total_steps`` in ``config.yaml``.
        steps_done: How far it got: the latest of its last logged episode,
            its last evaluation and its newest complete checkpoint (a run
            kept without its checkpoints, such as the committed evidence
            under ``results/``, still says where it ended).
        episodes: What it logged.
        config: Its resolved configuration, as a plain mapping.
    """

    path: Path
    task: str
    method: str
    seed: int
    total_steps: int
    steps_done: int
    episodes: Episodes
    config: dict

    @property
    def complete(self) -> bool:
        """Whether the run reached its configured steps, or ``stop_when_solved`` ended it at a solved evaluation.

        The second is read from ``solved.json``, which copies of the run
        without models (the evidence under ``results/``) keep.
        """
        return self.steps_done >= self.total_steps or (bool(self.config.get("stop_when_solved"))
                                                      and (self.path / SOLVED).is_file())

    @property
    def finished_training(self) -> bool:
        """Whether ``rmc train`` saved its final model (it also does so at the end of a resumed run)."""
        return (self.path / FINAL_MODEL).is_file()


def find_runs(root: str | Path) -> list[Path]:
    """Every run directory at or under ``root``, sorted.

    Run directories are not searched inside, and hidden folders (a sweep's
    ``.sweep``) are skipped; links to folders are not followed.

    Raises:
        RmdslError: ``root`` is missing or not a folder.
    """
    root = Path(root)
    if not root.exists():
        raise RmdslError(f"{root}: no such folder")
    if not root.is_dir():
        raise RmdslError(f"{root} is not a folder of runs")
    found = []
    for here, dirs, files in os.walk(root, onerror=None):
        names = set(files)
        if CONFIG in names and (EPISODES in names or TASK in names):
            found.append(Path(here))
            dirs[:] = []  # checkpoints, tb: nothing of a run is another run
        else:
            dirs[:] = sorted(d for d in dirs if not d.startswith("."))
    return sorted(found)


def read_run(path: str | Path) -> Run:
    """Reads one run directory.

    Raises:
        RmdslError: Its ``config.yaml`` or ``episodes.csv`` is unreadable or
            damaged (the message names the file, and the line for the log).
    """
    run = RunDir(path)
    stored = run.read_config()
    try:
        config = make_config(stored)
    except RmdslError as exc:
        raise RmdslError(f"{run.path / CONFIG}: {exc}") from None
    episodes = read_episodes(run)
    evaluated, hours = last_evaluation(run.path)
    if math.isfinite(hours) and evaluated >= episodes.last_step:
        # The run's own clock (eval.csv's hours) beats the estimate from steps_per_s.
        episodes = dataclasses.replace(episodes, hours=hours)
    steps_done = read_progress(run).steps
    return Run(
        path=run.path,
        task=task_label(config.task, config.env_id),
        method=run_method_label(config),
        seed=config.seed,
        total_steps=max(config.total_steps, steps_done),
        steps_done=steps_done,
        episodes=episodes,
        config=config.to_dict(),
    )


def read_runs(root: str | Path) -> list[Run]:
    """Every run under ``root`` (see :func:`find_runs`), read.

    Raises:
        RmdslError: No run under ``root``, or a damaged one (see :func:`read_run`).
    """
    paths = find_runs(root)
    if not paths:
        raise RmdslError(f"{root}: no run directories in it (a run directory has {CONFIG} and {EPISODES})")
    return [read_run(p) for p in paths]


def read_episodes(run: RunDir) -> Episodes:
    """A run's ``episodes.csv`` (see :class:`Episodes`); empty when the run has not logged one.

    Raises:
        RmdslError: The file is not UTF-8 CSV, lacks ``step`` or ``return``,
            has a cell that is not a finite number, or its steps go backwards
            (naming the file and line).
    """
    path = run.path / EPISODES
    if not check_log(path):  # a log that is not a regular file is an error, never silently empty
        return Episodes.empty()
    try:
        return _parse_episodes(path)
    except (OSError, ValueError, csv.Error) as exc:  # ValueError: not UTF-8
        raise RmdslError(f"{path}: unreadable ({exc})") from None


class _Column:
    """A growing float64 column filled in blocks: a log of millions of rows costs 8 bytes a value, not a dict a row."""

    BLOCK = 1 << 16

    def __init__(self, dtype=np.float64) -> None:
        self.blocks: list[np.ndarray] = []
        self.current = np.empty(self.BLOCK, dtype=dtype)
        self.n = 0
        self.dtype = dtype

    def append(self, value) -> None:
        if self.n == self.BLOCK:
            self.blocks.append(self.current)
            self.current = np.empty(self.BLOCK, dtype=self.dtype)
            self.n = 0
        self.current[self.n] = value
        self.n += 1

    def array(self) -> np.ndarray:
        return np.concatenate([*self.blocks, self.current[: self.n]])


def _parse_episodes(path: Path) -> Episodes:
    """:func:`read_episodes`' reading, streamed row by row (see :class:`_Column`)."""
    with closing(log_records(path)) as records:
        header = next(records, None)
        if not header:
            return Episodes.empty()
        at = {name: i for i, name in enumerate(header)}
        for column in ("step", "return"):
            if column not in at:
                raise RmdslError(f"{path}:1: no {column!r} column (is this an episodes.csv written by rmc train?)")
        has_completions = "completions" in at
        has_speed = "steps_per_s" in at
        steps, rets, comps, speeds = _Column(np.int64), _Column(), _Column(), _Column()
        interrupted = _Column(bool)
        previous = 0
        for line, cells in enumerate(records, start=2):  # the header is line 1; cells of numbers hold no newlines
            previous = _parse_row(cells, at, path, line, previous, has_completions, has_speed,
                                  steps, rets, comps, interrupted, speeds)
    if steps.n == 0 and not steps.blocks:
        return Episodes.empty()
    step_arr = steps.array()
    cut = interrupted.array()
    finished = ~cut
    speed_arr = speeds.array()
    return Episodes(
        step=step_arr[finished],
        ret=rets.array()[finished],
        completions=comps.array()[finished],
        last_step=int(step_arr[-1]),
        hours=wall_clock_hours(step_arr, speed_arr, cut) if has_speed else math.nan,
    )


def _parse_row(cells, at, path, line, previous, has_completions, has_speed, steps, rets, comps, interrupted, speeds) -> int:
    """Appends one row's values to the columns; returns its step."""
    def cell(name: str) -> str | None:
        i = at.get(name)
        return cells[i] if i is not None and i < len(cells) else None

    step = _number(cell("step"), path, line, "step")
    if step != int(step) or step < 0:
        raise RmdslError(f"{path}:{line}: step {cell('step')!r} is not a step count")
    if step < previous:
        raise RmdslError(f"{path}:{line}: step {int(step)} comes after step {previous} (the log is out of order)")
    steps.append(int(step))
    rets.append(_number(cell("return"), path, line, "return"))
    comps.append(_number(cell("completions"), path, line, "completions") if has_completions else math.nan)
    interrupted.append(cell("interrupted") == "1")
    speeds.append(_number(cell("steps_per_s"), path, line, "steps_per_s") if has_speed else math.nan)
    return int(step)


def wall_clock_hours(step: np.ndarray, steps_per_s: np.ndarray, interrupted: np.ndarray) -> float:
    """Training hours estimated from the ``steps_per_s`` column of a log.

    Runs record no timestamps; each row records ``steps_per_s``, the average
    speed since the process started (or resumed). A process's time is
    therefore its steps divided by the speed in its last row. A resume starts
    a new process at a checkpoint; its ``interrupted`` rows carry that
    checkpoint's step and the old process's speed there, so they close the old
    process (the work it did after that checkpoint was redone and is not
    counted) and open the new one. A resume with no episode in progress
    leaves no mark; its processes are then counted as one, at the later one's
    speed.

    Args:
        step: Every row's step (interrupted rows included), in log order.
        steps_per_s: Every row's speed.
        interrupted: Which rows are interrupted ones.
    """
    hours = 0.0
    start = 0
    last: tuple[int, float] | None = None

    def close(end: int, speed: float) -> float:
        return (end - start) / speed / 3600.0 if speed > 0 and end > start else 0.0

    for s, v, cut in zip(step.tolist(), steps_per_s.tolist(), interrupted.tolist()):
        if cut:
            if s > start:
                hours += close(s, v)
                start = s
            last = None
        else:
            last = (s, v)
    if last is not None:
        hours += close(*last)
    return hours


def _number(text: str | None, path: Path, line: int, column: str) -> float:
    try:
        value = float(text)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise RmdslError(f"{path}:{line}: {column} {text!r} is not a number") from None
    if not math.isfinite(value):
        raise RmdslError(f"{path}:{line}: {column} is {text!r}, not a finite number")
    return value

