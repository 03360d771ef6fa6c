"""What a trial scores: its runs' deterministic evaluations (``eval.csv``) turned into one number.

Three objectives, each defined on the evaluations of one run up to a step
``s`` (so the same function gives the value a pruner compares at ``s`` and,
at the budget, the trial's value):

* ``final`` (maximised): the mean evaluation return of the last evaluation
  at or before ``s``; at the budget, the return the run ends with.
* ``auc`` (maximised): the area under the evaluation curve divided by its
  length, i.e. the mean of the evaluation returns at or before ``s``
  (evaluations come every ``eval_every`` steps, so each stands for an equal
  stretch of training). It rewards learning early, not only ending high.
* ``solved`` (minimised): the step of the first evaluation that meets the
  *solved* criterion; a run not solved by ``s`` scores twice its budget
  (worse than any solved run, and the same for all unsolved ones).

**Solved** is the criterion of ``benchmarks/time_to_solve.py`` (which lives
outside the package, so it is defined here; the numbers are the same): a
repeating task (a machine without terminal states) is solved by an
evaluation in which every episode completes at least ``completions`` (3)
cycles (``min_completions``); a terminating task by one in which at least
``success_share`` (80%) of the episodes end in the machine's success state
(``successes``).

A trial of several runs (tasks × seeds) scores the mean of its runs'
values. Everything here is plain data: no Optuna, no torch.

A run's value is **settled** (:meth:`Objective.settled`) when no later
evaluation can change it: when the run has finished, and for ``solved``
as soon as one evaluation is solved (later ones do not count). The search
stops a settled run at once (:mod:`rmdsl.tune.search`): training on would
cost steps and change nothing the search reads.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from rmdsl.runs.csv_log import check_log, log_dicts
from rmdsl.runs.run_dir import EVAL
from rmdsl.runs.solved import COMPLETIONS_GOAL, SUCCESS_SHARE, is_solved

__all__ = [
    "OBJECTIVES", "Evaluation", "Objective", "RunEvaluations", "read_evaluations",
    "trial_value",
]

OBJECTIVES = ("final", "auc", "solved")
#: An unsolved run's ``solved`` value, in multiples of its budget.
UNSOLVED_FACTOR = 2


@dataclass(frozen=True)
class Evaluation:
    """One row of a run's ``eval.csv``."""

    step: int
    mean_return: float
    min_completions: float
    successes: float


@dataclass(frozen=True)
class RunEvaluations:
    """What one run of a trial has evaluated so far.

    Attributes:
        evaluations: Its evaluations, in step order.
        budget: Its step budget (``total_steps``).
        finished: No later evaluation will come: it trained its whole budget, or
            the search stopped it because its value is settled.
        repeating: Its task has no terminal machine state (for ``solved``).
        episodes: Episodes per evaluation (``eval_episodes``, for ``solved``).
    """

    evaluations: tuple[Evaluation, ...]
    budget: int
    finished: bool
    repeating: bool = True
    episodes: int = 5


@dataclass(frozen=True)
class Objective:
    """An objective and its options (see the module docstring).

    Attributes:
        name: ``final``, ``auc`` or ``solved``.
        completions: ``solved`` on a repeating task: the cycles every episode must complete.
        success_share: ``solved`` on a terminating task: the share of episodes that must succeed.
    """

    name: str = "final"
    completions: int = COMPLETIONS_GOAL
    success_share: float = SUCCESS_SHARE

    @property
    def direction(self) -> str:
        """``maximize`` or ``minimize`` (Optuna's words)."""
        return "minimize" if self.name == "solved" else "maximize"

    def describe(self) -> str:
        """The objective in words, for tables and figures."""
        if self.name == "final":
            return "mean evaluation return at the budget"
        if self.name == "auc":
            return "mean evaluation return over training (area under the curve / its length)"
        return (f"steps to solved (every episode >= {self.completions} cycles, or >= {self.success_share:.0%} "
                f"of episodes succeed; unsolved: {UNSOLVED_FACTOR} x the budget)")

    @property
    def stops_training(self) -> bool:
        """Whether runs may train with ``stop_when_solved``: ``solved`` with the criterion training applies.

        Training stops on :mod:`rmdsl.runs.solved`'s own criterion; with other
        ``completions`` or ``success_share`` it would stop where this
        objective does not see the run solved (the search then stops a
        settled run through a stop request instead).
        """
        return self.name == "solved" and self.completions == COMPLETIONS_GOAL and self.success_share == SUCCESS_SHARE

    def is_solved(self, e: Evaluation, repeating: bool, episodes: int) -> bool:
        """The solved criterion for one evaluation of ``episodes`` episodes."""
        return is_solved(e.min_completions, e.successes, repeating, episodes, self.completions, self.success_share)

    def run_value(self, run: RunEvaluations, upto: int | None = None) -> float | None:
        """A run's value from its evaluations at or before ``upto`` (default: all); ``None`` without any."""
        evals = [e for e in run.evaluations if upto is None or e.step <= upto]
        if not evals:
            return None
        if self.name == "final":
            return evals[-1].mean_return
        if self.name == "auc":
            return sum(e.mean_return for e in evals) / len(evals)
        for e in evals:
            if self.is_solved(e, run.repeating, run.episodes):
                return float(e.step)
        return float(UNSOLVED_FACTOR * run.budget)

    def settled(self, run: RunEvaluations) -> bool:
        """Whether no later evaluation can change the run's value (see the module docstring)."""
        if run.finished:
            return True
        return self.name == "solved" and any(self.is_solved(e, run.repeating, run.episodes) for e in run.evaluations)

    def value_at(self, runs: Sequence[RunEvaluations], step: int) -> float | None:
        """A trial's value at ``step``: the mean over its runs, once every run has got that far.

        A run has got to ``step`` when it has evaluated at ``step`` or later,
        or has finished (a shorter budget, or stopped with its value settled:
        its last value counts).
        """
        values = []
        for run in runs:
            reached = bool(run.evaluations) and run.evaluations[-1].step >= step
            if not (reached or run.finished):
                return None
            value = self.run_value(run, step)
            if value is None:
                return None
            values.append(value)
        return sum(values) / len(values) if values else None


def trial_value(objective: Objective, runs: Sequence[RunEvaluations]) -> float | None:
    """A finished trial's value: the mean of its runs' values over all their evaluations (``None``: a run has none)."""
    values = [objective.run_value(r) for r in runs]
    if not values or any(v is None for v in values):
        return None
    return sum(values) / len(values)


def _cell(row: dict[str, str], key: str) -> float:
    try:
        value = float(row.get(key) or "nan")
    except ValueError:
        return math.nan
    return value


def read_evaluations(run_dir: Path) -> tuple[Evaluation, ...]:
    """A run's evaluations from its ``eval.csv`` (whole rows only; rows without a finite step or return left out)."""
    path = Path(run_dir) / EVAL
    if not check_log(path):
        return ()
    try:
        rows = log_dicts(path, errors="replace")
    except (OSError, ValueError, csv.Error):
        return ()
    out = []
    for r in rows:
        step, ret = _cell(r, "step"), _cell(r, "mean_return")
        if math.isfinite(step) and math.isfinite(ret) and step >= 0:
            out.append(Evaluation(int(step), ret, _cell(r, "min_completions"), _cell(r, "successes")))
    out.sort(key=lambda e: e.step)
    return tuple(out)
