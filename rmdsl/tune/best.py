"""``rmc tune --best``: the best trial's settings as a config file that ``rmc train --config`` takes.

The file holds what the trial trained with, except what ``rmc train``'s
command line gives: the method label's keys (algo, method, backend and
shaping), the settings every trial kept (the method's preset, ``set``, the
method's ``set``) and the trial's values of the space; not the task, the
seed or the step budget (``rmc train TASK --config best.yaml --steps N``).
A comment header says where it came from: the search, the trial, its value
and, after ``--confirm``, the value on the fresh seeds.

The best trial is ``--confirm``'s first when a confirmation was made (a
single-seed winner is often luck), else the search's best complete trial.
"""

from __future__ import annotations

from typing import Any

import yaml

from rmdsl.errors import RmdslError
from rmdsl.runs.config import TrainConfig
from rmdsl.tune.optuna_study import Search, TrialInfo
from rmdsl.tune.status import best_trial
from rmdsl.tune.tuning_file import Tuning

__all__ = ["best_config", "best_config_text", "chosen_trial"]


def chosen_trial(search: Search) -> tuple[TrialInfo, float | None]:
    """The best trial, and its confirmed value when ``--confirm`` ranked it first (else ``None``).

    Raises:
        RmdslError: No trial is complete yet.
    """
    trials = {t.number: t for t in search.trials()}
    confirmed = search.confirmed()
    if confirmed and confirmed.get("ranking"):
        number, value = confirmed["ranking"][0]
        if number in trials:
            return trials[number], value
    best = best_trial(search)
    if best is None:
        raise RmdslError(f"no trial of the search {search.tuning.name!r} is complete yet: nothing is best")
    return best, None


def best_config(tuning: Tuning, values: dict[str, Any]) -> dict[str, Any]:
    """The config keys of a trial with ``values``, as the file writes them (see the module docstring)."""
    grid = dict(tuning.grid)
    defaults = TrainConfig()
    if not grid.get("shaping"):
        grid.pop("shaping", None)
        grid.pop("shaping_potential", None)
    elif grid.get("shaping_potential") == defaults.shaping_potential:
        grid.pop("shaping_potential")
    if grid.get("backend") == defaults.backend:
        grid.pop("backend")
    return {**grid, **tuning.fixed_settings(), **values}


def best_config_text(tuning: Tuning, search: Search) -> str:
    """The config file of the best trial (YAML with a comment header).

    Raises:
        RmdslError: No trial is complete yet.
    """
    trial, confirmed = chosen_trial(search)
    lines = [
        f"# The best settings of the search {tuning.name!r} ({tuning.path}), written by rmc tune --best.",
        f"# Trial {trial.number}: {tuning.objective.name} {trial.value:.6g} at {tuning.steps} steps on seeds "
        f"{', '.join(str(s) for s in tuning.seeds)} ({tuning.objective.describe()}).",
    ]
    record = search.confirmed()
    if confirmed is not None and record:
        lines.append(f"# Confirmed first on the fresh seeds {', '.join(str(s) for s in record['seeds'])}: "
                     f"{tuning.objective.name} {confirmed:.6g}.")
    task = tuning.tasks[0].config_task
    lines.append(f"#   rmc train {task} --config THIS_FILE --steps {tuning.steps}")
    body = yaml.safe_dump(best_config(tuning, trial.values), sort_keys=False, default_flow_style=None)
    return "\n".join(lines) + "\n" + body
