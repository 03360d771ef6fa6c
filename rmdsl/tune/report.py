"""``rmc tune --report DIR``: the search as files: trials table, best settings, importances, history.

Writes, each file atomically:

* ``trials.csv`` and ``trials.md`` — a row per trial: state, value, steps,
  last evaluation, where it was pruned, its values;
* ``best.yaml`` — :mod:`rmdsl.tune.best`'s config file (once a trial is complete);
* ``history.png``/``.svg`` — the optimisation history;
* ``intermediate.png``/``.svg`` — every trial's reported values against steps;
* ``importances.png``/``.svg`` — Optuna's parameter importances (fANOVA over
  the complete trials; from two complete trials on);
* ``summary.md`` — all of it on one page.

The figures are drawn by :mod:`rmdsl.report.tuning_figures` from plain
numbers; needs the ``report`` extra (matplotlib).
"""

from __future__ import annotations

import csv
import io
import math
import warnings
from pathlib import Path

from rmdsl.errors import RmdslError
from rmdsl.fileio import write_text
from rmdsl.tune.best import best_config_text
from rmdsl.tune.optuna_study import Search
from rmdsl.tune.search import format_values
from rmdsl.tune.status import TrialRow, best_trial, trial_rows
from rmdsl.tune.tuning_file import Tuning

__all__ = ["importances", "write_report"]


def importances(search: Search) -> dict[str, float]:
    """Optuna's parameter importances over the complete trials (empty with fewer than two, or when it cannot tell)."""
    import optuna

    complete = [t for t in search.trials() if t.state == "complete"]
    if len(complete) < 2:
        return {}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            found = optuna.importance.get_param_importances(search.study)
    except (RuntimeError, ValueError):  # e.g. every trial has the same values
        return {}
    return {k: float(v) for k, v in found.items() if math.isfinite(v)}


def _cell(x: float | None) -> str:
    return "" if x is None or not math.isfinite(x) else f"{x:.6g}"


def _csv(tuning: Tuning, rows: list[TrialRow]) -> str:
    keys = [d.key for d in tuning.space]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["trial", "state", tuning.objective.name, "steps", "last_eval_step", "last_eval_return", "pruned_at",
                *keys, "error"])
    for r in rows:
        w.writerow([r.number, r.state, _cell(r.value), r.steps, r.last_step or "", _cell(r.last_return),
                    "" if r.pruned_at is None else r.pruned_at, *[r.values.get(k, "") for k in keys],
                    r.error.splitlines()[0] if r.error else ""])
    return buf.getvalue()


def _markdown(tuning: Tuning, rows: list[TrialRow]) -> str:
    keys = [d.key for d in tuning.space]
    head = ["trial", "state", tuning.objective.name, "steps", "last evaluation", "pruned at", *keys]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        last = f"{_cell(r.last_return)} at {r.last_step}" if r.last_return is not None else ""
        values = [format_values({k: r.values[k]}).split("=", 1)[1] if k in r.values else "" for k in keys]
        lines.append("| " + " | ".join([str(r.number), r.state, _cell(r.value), f"{r.steps}/{r.budget}", last,
                                         "" if r.pruned_at is None else str(r.pruned_at), *values]) + " |")
    return "\n".join(lines) + "\n"


def write_report(tuning: Tuning, search: Search, out: str | Path) -> list[Path]:
    """Writes the report into the folder ``out`` (see the module docstring); returns the files written.

    Raises:
        RmdslError: ``out`` is a file, or cannot be written.
        ModuleNotFoundError: matplotlib is missing (the CLI names the extra).
    """
    from rmdsl.report.figures import save_figure
    from rmdsl.report.tuning_figures import TrialPoint, plot_history, plot_importances, plot_intermediate

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise RmdslError(f"--report {out} is a file; give a folder")
    out.mkdir(parents=True, exist_ok=True)
    rows = trial_rows(tuning, search)
    written = [write_text(out / "trials.csv", _csv(tuning, rows)), write_text(out / "trials.md", _markdown(tuning, rows))]
    best = best_trial(search)
    if best is not None:
        written.append(write_text(out / "best.yaml", best_config_text(tuning, search)))
    infos = search.trials()
    points = [TrialPoint(t.number, t.state, t.value, sorted(t.intermediate), [t.intermediate[s] for s in sorted(t.intermediate)])
              for t in infos]
    label = f"{tuning.objective.name}: {tuning.objective.describe()}"
    short = tuning.objective.name
    figures = {
        "history": plot_history(points, maximize=tuning.objective.direction == "maximize", ylabel=short,
                                title=f"{tuning.name}: optimisation history"),
        "intermediate": plot_intermediate(points, ylabel=f"{short} so far", title=f"{tuning.name}: reported values"),
    }
    found = importances(search)
    if found:
        figures["importances"] = plot_importances(found, title=f"{tuning.name}: parameter importances")
    for stem, fig in figures.items():
        written.extend(save_figure(fig, out / stem))

    counts: dict[str, int] = {}
    for r in rows:
        counts[r.state] = counts.get(r.state, 0) + 1
    lines = [f"# Search {tuning.name}", "",
             f"Tuning file `{tuning.path}`; storage `{tuning.storage}`; {tuning.method} on "
             f"{', '.join(t.label for t in tuning.tasks)}, {tuning.steps} steps per run, seeds "
             f"{', '.join(str(s) for s in tuning.seeds)}; pruner {tuning.pruner.name}, sampler {tuning.sampler.name}.", "",
             f"Objective: **{label}** ({tuning.objective.direction}d).", "",
             f"Trials: {len(rows)} (" + ", ".join(f"{n} {s}" for s, n in sorted(counts.items())) + f"); {tuning.trials} wanted.",
             ""]
    if best is not None:
        lines += [f"**Best**: trial {best.number}, {short} {_cell(best.value)}: {format_values(best.values)} "
                  "(settings in [best.yaml](best.yaml)).", ""]
    confirmed = search.confirmed()
    if confirmed and confirmed.get("ranking"):
        lines += [f"Confirmed on the fresh seeds {', '.join(str(s) for s in confirmed['seeds'])}: "
                  + ", ".join(f"trial {n}: {_cell(v)}" for n, v in confirmed["ranking"]) + ".", ""]
    lines += ["![optimisation history](history.svg)", "", "![reported values](intermediate.svg)", ""]
    if found:
        lines += ["![parameter importances](importances.svg)", "", "| parameter | importance |", "|---|---|"]
        lines += [f"| {k} | {v:.3f} |" for k, v in found.items()] + [""]
    else:
        lines += ["Parameter importances need at least two complete trials with different values.", ""]
    lines += ["## Trials", "", _markdown(tuning, rows)]
    written.append(write_text(out / "summary.md", "\n".join(lines)))
    return written
