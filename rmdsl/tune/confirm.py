"""``rmc tune --confirm K``: the top trials again on K fresh seeds, ranked by that.

A trial that wins on one or two seeds is often lucky. ``--confirm K``
trains each of the ``top`` best complete trials once more on the seeds
after the search's own (``max(seeds) + 1 ...``, never used by any trial),
with the same settings and budget, and ranks the trials by the objective
over those seeds alone. The runs are an ordinary ``rmc sweep`` grid in
``OUT/confirm`` (:func:`rmdsl.sweep.runner.run_sweep`): ``OUT/confirm/<n>/<task>/seed<k>``,
resumable the same way (Ctrl-C checkpoints, rerunning continues; finished
runs are kept, so a larger K or ``top`` trains only the new runs). The
ranking is stored with the study and used by ``--best``. With the
``solved`` objective (and the default criterion) each run stops at its
first solved evaluation (``stop_when_solved``), as the search's own runs do.
"""

from __future__ import annotations

from dataclasses import dataclass

from rmdsl.errors import RmdslError
from rmdsl.sweep.runner import SweepResult, run_sweep
from rmdsl.sweep.study import Study
from rmdsl.tune.objective import RunEvaluations, read_evaluations, trial_value
from rmdsl.tune.optuna_study import Search
from rmdsl.tune.tuning_file import Tuning

__all__ = ["Confirmation", "confirm_seeds", "format_confirmation", "run_confirm", "top_trials"]


@dataclass(frozen=True)
class Confirmation:
    """What ``--confirm`` found.

    Attributes:
        seeds: The fresh seeds.
        ranking: ``(trial, value on the fresh seeds, value in the search)``, best first.
        sweep: How the confirmation runs went.
    """

    seeds: tuple[int, ...]
    ranking: tuple[tuple[int, float, float], ...]
    sweep: SweepResult


def confirm_seeds(tuning: Tuning, k: int) -> tuple[int, ...]:
    """``k`` seeds no trial trained on: the ones after the search's largest."""
    start = max(tuning.seeds) + 1
    return tuple(range(start, start + k))


def top_trials(search: Search, top: int) -> list:
    """The ``top`` best complete trials, best first.

    Raises:
        RmdslError: No trial is complete yet.
    """
    complete = [t for t in search.trials() if t.state == "complete" and t.value is not None]
    if not complete:
        raise RmdslError(f"no trial of the search {search.tuning.name!r} is complete yet: nothing to confirm")
    sign = -1.0 if search.tuning.objective.direction == "maximize" else 1.0
    return sorted(complete, key=lambda t: (sign * t.value, t.number))[:top]


def run_confirm(tuning: Tuning, search: Search, k: int, top: int, *, backend: str = "local", workers: int | None = None,
                address: str | None = None, gpus_per_run: float | None = None, cpus: tuple[int, ...] | None = None,
                stream=None) -> Confirmation:
    """Trains the ``top`` best trials on ``k`` fresh seeds and ranks them (see the module docstring).

    Raises:
        RmdslError: No complete trial, or existing confirmation runs made with other settings.
    """
    seeds = confirm_seeds(tuning, k)
    trials = top_trials(search, top)
    # The solved objective reads nothing after a run's first solved evaluation: training on would cost steps only.
    stops = tuning.objective.stops_training
    runs = tuple(r for t in trials for r in tuning.runs(str(t.number), t.values, seeds, stop_when_solved=stops))
    study = Study(tuning.path, f"{tuning.name}-confirm", tuning.layout.confirm, tuning.retries, runs, tuning.text)
    result = run_sweep(study, backend=backend, workers=workers, address=address, gpus_per_run=gpus_per_run,
                       cpus=cpus, stream=stream, live=False)
    ranking = []
    if not (result.interrupted or result.failed or result.pending):
        for t in trials:
            evaluations = [RunEvaluations(read_evaluations(study.out / r.id), r.total_steps, True,
                                          next(x.repeating for x in tuning.tasks if x.label == r.task_label),
                                          r.config.eval_episodes)
                           for r in runs if r.id.startswith(f"{t.number}/")]
            value = trial_value(tuning.objective, evaluations)
            if value is not None:
                ranking.append((t.number, value, t.value))
        sign = -1.0 if tuning.objective.direction == "maximize" else 1.0
        ranking.sort(key=lambda x: (sign * x[1], x[0]))
        search.record_confirmed({"seeds": list(seeds), "ranking": [[n, v] for n, v, _ in ranking]})
    return Confirmation(seeds, tuple(ranking), result)


def format_confirmation(tuning: Tuning, c: Confirmation) -> str:
    """The ranking as a table: trial, value on the fresh seeds, value in the search."""
    name = tuning.objective.name
    lines = [f"confirmed on seeds {', '.join(str(s) for s in c.seeds)} ({tuning.objective.describe()}):",
             f"{'rank':>4}  {'trial':>5}  {name + ' (fresh seeds)':>24}  {name + ' (search)':>18}"]
    for i, (number, value, searched) in enumerate(c.ranking, 1):
        lines.append(f"{i:>4}  {number:>5}  {value:>24.6g}  {searched:>18.6g}")
    return "\n".join(lines)
