"""``rmc tune --status``: every trial's state, values, last evaluation and where it was pruned.

Read from the storage (states, values, intermediate values, who runs a
trial) and the trials' run directories (how far each run got, its last
evaluation), so it works from any shell while a search runs, after it ended
or was killed. A trial is

* ``complete`` — told its value (with the ``solved`` objective its runs
  stop at their first solved evaluation, so ``steps`` can be under the budget);
* ``pruned`` — stopped by the pruner (``pruned at`` says at which step);
* ``failed`` — a run failed (the reason is shown);
* ``running`` — a driver that is alive runs it;
* ``interrupted`` — left running by a driver that stopped (Ctrl-C, killed):
  the next ``rmc tune`` resumes it;
* ``waiting`` — enqueued, not started.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rmdsl.sweep.status import run_facts
from rmdsl.tune.objective import read_evaluations
from rmdsl.tune.optuna_study import CONFIRMED, RUNNING, Search, TrialInfo
from rmdsl.tune.search import format_values
from rmdsl.tune.tuning_file import Tuning

__all__ = ["INTERRUPTED", "TrialRow", "format_status", "trial_rows"]

INTERRUPTED = "interrupted"


@dataclass(frozen=True)
class TrialRow:
    """One trial as ``--status`` shows it.

    Attributes:
        number: The trial.
        state: See the module docstring.
        values: Its config values.
        value: Its objective value (complete), or its last intermediate one.
        steps: The fewest steps any of its runs reached.
        budget: The most steps a run of it trains.
        last_step: The step of its last evaluation that every run has (0: none).
        last_return: The mean evaluation return there (over its runs), or ``None``.
        pruned_at: The step it was pruned at, or ``None``.
        error: Why it failed.
    """

    number: int
    state: str
    values: dict
    value: float | None
    steps: int
    budget: int
    last_step: int
    last_return: float | None
    pruned_at: int | None
    error: str


def trial_rows(tuning: Tuning, search: Search) -> list[TrialRow]:
    """A row per trial, by number."""
    layout = tuning.layout
    rows = []
    for info in search.trials():
        state = INTERRUPTED if info.state == RUNNING and info.owner_gone() else info.state
        value = info.value
        if value is None and info.intermediate:
            value = info.intermediate[max(info.intermediate)]
        prefix = layout.trial_prefix(info.number)
        run_dirs = [layout.run_dir(f"{prefix}/{t.label}/seed{s}") for t in tuning.tasks for s in tuning.seeds]
        steps = min((run_facts(d).steps for d in run_dirs), default=0)
        evals = [read_evaluations(d) for d in run_dirs]
        last_step = min((e[-1].step if e else 0 for e in evals), default=0)
        returns = [[x for x in e if x.step <= last_step][-1].mean_return for e in evals if e and last_step]
        last_return = sum(returns) / len(returns) if returns and len(returns) == len(evals) else None
        rows.append(TrialRow(info.number, state, info.values, value, steps, max(t.steps for t in tuning.tasks),
                             last_step if last_return is not None else 0, last_return, info.pruned_at, info.error))
    return rows


def _number(x: float | None) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.6g}"


def format_status(tuning: Tuning, search: Search, rows: list[TrialRow] | None = None) -> str:
    """The status table, then counts, the best trial, failures and --confirm's ranking."""
    rows = trial_rows(tuning, search) if rows is None else rows
    header = ("trial", "state", "steps", "last evaluation", tuning.objective.name, "pruned at", "values")
    body = [
        (
            str(r.number),
            r.state,
            f"{r.steps}/{r.budget}",
            f"{_number(r.last_return)} at {r.last_step}" if r.last_return is not None else "-",
            _number(r.value),
            "-" if r.pruned_at is None else str(r.pruned_at),
            format_values(r.values),
        )
        for r in rows
    ]
    widths = [max(len(str(x)) for x in col) for col in zip(header, *body)]
    right = {0, 2, 3, 4, 5}

    def line(cells) -> str:
        return "  ".join(str(c).rjust(w) if i in right else str(c).ljust(w) for i, (c, w) in enumerate(zip(cells, widths))).rstrip()

    out = [f"search {tuning.name!r} ({tuning.storage}): {tuning.objective.describe()}, {tuning.objective.direction}d",
           line(header)] + [line(b) for b in body]
    counts: dict[str, int] = {}
    for r in rows:
        counts[r.state] = counts.get(r.state, 0) + 1
    finished = counts.get("complete", 0) + counts.get("pruned", 0)
    out.append(f"{len(rows)} trials ({finished} of {tuning.trials} finished): "
               + (", ".join(f"{n} {s}" for s, n in sorted(counts.items())) or "none yet"))
    best = best_trial(search)
    if best is not None:
        out.append(f"best: trial {best.number}, {tuning.objective.name} {_number(best.value)}: {format_values(best.values)}")
    for r in rows:
        if r.state == "failed":
            out.append(f"failed trial {r.number}: {r.error.splitlines()[0] if r.error else 'see its logs'}")
    confirmed = search.study.user_attrs.get(CONFIRMED)
    if isinstance(confirmed, dict) and confirmed.get("ranking"):
        seeds = ", ".join(str(s) for s in confirmed.get("seeds", []))
        out.append(f"confirmed on seeds {seeds}: " + ", ".join(
            f"trial {n} {_number(v)}" for n, v in confirmed["ranking"]))
    return "\n".join(out)


def best_trial(search: Search) -> TrialInfo | None:
    """The complete trial with the best value (``None`` before any)."""
    complete = [t for t in search.trials() if t.state == "complete" and t.value is not None]
    if not complete:
        return None
    sign = -1.0 if search.tuning.objective.direction == "maximize" else 1.0
    return min(complete, key=lambda t: (sign * t.value, t.number))
