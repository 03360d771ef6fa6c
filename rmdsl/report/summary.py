"""The report's tables: per task and method, final return, speed of learning, cost; as Markdown and CSV.

Definitions (each also stated in ``summary.md``):

* **final step**: the last grid point that every seed with data reached
  (for a finished group, the runs' configured steps); **final return**: the
  curve there, across those seeds: mean, min, max, and the IQM with its 95%
  stratified-bootstrap interval (:mod:`rmdsl.report.stats`).
* **steps to 50% / 90%**: the first grid step, among the points every seed
  reached, at which the method's curve (the mean, or with ``--stat iqm`` the
  IQM) reaches that fraction of the best method's final return on the task
  (best among our methods, by the same statistic). Undefined when the best
  final return is not positive (a fraction of a negative return is no
  target); empty when never reached.
* **wall-clock hours**: per run, the hours it recorded at its last
  evaluation (``eval.csv``), else estimated from ``episodes.csv``'s
  ``steps_per_s`` column (:func:`rmdsl.report.runs.wall_clock_hours`); the
  mean across the group's runs.
* **completions per episode**: per seed, the mean completions over the
  final window of episodes at the final step; then the mean across seeds.
* **all tasks** (``--stat iqm``, two or more tasks): per method present on
  every such task, the IQM of the seeds' final returns, each divided by the
  best method's final return on its task (tasks whose best is positive),
  with the interval from the stratified bootstrap (runs resampled within
  each task).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from rmdsl.report.curves import Curve, final_window_mean
from rmdsl.report.runs import Run
from rmdsl.report.stats import DEFAULT_REPS, iqm, stratified_bootstrap_ci
from rmdsl.runs.config import unread_settings

__all__ = ["Row", "aggregate_rows", "differing_settings", "summarise", "summary_csv_text", "summary_markdown"]

FRACTIONS = (0.5, 0.9)
#: Settings that may differ between the seeds of one method without mixing results.
RUN_ONLY_SETTINGS = frozenset({
    "seed", "total_steps", "progress", "device", "torch_threads", "checkpoint_every", "eval_every", "eval_episodes", "log_every",
    "stop_when_solved", "keep_models",
})


@dataclass
class Row:
    """One line of the summary (NaN / ``None``: not defined, see the module docstring)."""

    task: str
    method: str
    runs: int
    seeds: int
    incomplete: int
    final_step: int | None
    final_mean: float
    final_min: float
    final_max: float
    final_iqm: float
    final_iqm_low: float
    final_iqm_high: float
    steps_to_50: int | None
    steps_to_90: int | None
    hours: float
    completions_per_episode: float


def _final_index(c: Curve) -> int | None:
    idx = np.flatnonzero(c.common)
    return int(idx[-1]) if len(idx) else None


def summarise(
    curves: Mapping[str, Mapping[str, Curve]],
    *,
    stat: str = "mean",
    window: int = 100,
    reps: int = DEFAULT_REPS,
    seed: int = 0,
) -> list[Row]:
    """The summary rows, by task then method."""
    rows = []
    for task in sorted(curves):
        methods = curves[task]
        finals: dict[str, float] = {}
        base: dict[str, dict] = {}
        for method in sorted(methods):
            c = methods[method]
            j = _final_index(c)
            runs: list[Run] = c.runs
            entry = dict(
                task=task, method=method, runs=len(runs), seeds=0, incomplete=sum(not r.complete for r in runs),
                final_step=None, final_mean=math.nan, final_min=math.nan, final_max=math.nan,
                final_iqm=math.nan, final_iqm_low=math.nan, final_iqm_high=math.nan,
                hours=_mean([r.episodes.hours for r in runs]), completions_per_episode=math.nan,
            )
            if j is not None:
                values = c.per_seed[:, j]
                used = ~np.isnan(values)
                final = values[used]
                point, lo, hi = stratified_bootstrap_ci([final], iqm, reps=reps, seed=seed)
                step = int(c.step[j])
                entry.update(
                    seeds=int(used.sum()), final_step=step, final_mean=float(final.mean()), final_min=float(final.min()),
                    final_max=float(final.max()), final_iqm=float(point), final_iqm_low=float(lo), final_iqm_high=float(hi),
                    completions_per_episode=_mean([
                        final_window_mean(r.episodes.completions, r.episodes, step, window) for r, u in zip(runs, used) if u
                    ]),
                )
                finals[method] = entry["final_iqm"] if stat == "iqm" else entry["final_mean"]
            base[method] = entry
        best = max(finals.values(), default=math.nan)
        for method in sorted(methods):
            c = methods[method]
            entry = base[method]
            for frac in FRACTIONS:
                entry[f"steps_to_{round(frac * 100)}"] = _steps_to(c, stat, frac * best) if best > 0 else None
            rows.append(Row(**entry))
    return rows


def _steps_to(c: Curve, stat: str, target: float) -> int | None:
    centre = c.stat(stat)[0]
    hit = np.flatnonzero(c.common & (centre >= target))
    return int(c.step[hit[0]]) if len(hit) else None


def _mean(xs: Sequence[float]) -> float:
    xs = [x for x in xs if not math.isnan(x)]
    return float(np.mean(xs)) if xs else math.nan


@dataclass
class AggregateRow:
    """A method over tasks: IQM of normalised final returns, with its stratified-bootstrap interval."""

    method: str
    tasks: int
    runs: int
    iqm: float
    low: float
    high: float


def aggregate_rows(
    curves: Mapping[str, Mapping[str, Curve]], rows: Sequence[Row], *, reps: int = DEFAULT_REPS, seed: int = 0
) -> tuple[list[str], list[AggregateRow]]:
    """The "all tasks" table (module docstring): the tasks used and one row per method on all of them."""
    best: dict[str, float] = {}
    for r in rows:
        if r.final_step is not None:
            best[r.task] = max(best.get(r.task, -math.inf), r.final_iqm)
    tasks = sorted(t for t, b in best.items() if b > 0)
    if len(tasks) < 2:
        return tasks, []
    methods = set.intersection(*(set(m for m, c in curves[t].items() if _final_index(c) is not None) for t in tasks))
    out = []
    for method in sorted(methods):
        scores = []
        for t in tasks:
            c = curves[t][method]
            values = c.per_seed[:, _final_index(c)]
            scores.append(values[~np.isnan(values)] / best[t])
        point, lo, hi = stratified_bootstrap_ci(scores, iqm, reps=reps, seed=seed)
        out.append(AggregateRow(method, len(tasks), sum(len(s) for s in scores), float(point), float(lo), float(hi)))
    return tasks, out


def differing_settings(runs: Sequence[Run]) -> list[str]:
    """The settings that differ between runs grouped as one method.

    Left out: :data:`RUN_ONLY_SETTINGS` and the keys none of the runs' learners
    reads (:func:`rmdsl.runs.config.unread_settings`: an HRM key that changed
    its default between two CRM runs changed nothing they learned).
    """
    unread = frozenset.intersection(*[unread_settings(str(r.config.get("algo")), str(r.config.get("method")))
                                      for r in runs]) if runs else frozenset()
    keys = sorted({k for r in runs for k in r.config} - RUN_ONLY_SETTINGS - unread)
    return [k for k in keys if len({repr(r.config.get(k)) for r in runs}) > 1]


# -- output ---------------------------------------------------------------------


def summary_csv_text(rows: Sequence[Row]) -> str:
    """The rows as CSV (empty cells where a value is not defined)."""
    buf = io.StringIO()
    names = list(Row.__dataclass_fields__)
    writer = csv.DictWriter(buf, fieldnames=names, lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: _csv_cell(v) for k, v in asdict(r).items()})
    return buf.getvalue()


def _csv_cell(v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if isinstance(v, float):
        return repr(float(f"{v:.6g}"))  # significant digits: hours of a short run are 0.00x
    return str(v)


def fmt(x: float | None) -> str:
    """A number for people: 4 significant digits, ``—`` when undefined."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    return f"{x:.4g}" if abs(x) < 1e5 else f"{x:,.0f}"


def fmt_steps(s: int | None) -> str:
    return "—" if s is None else f"{s:,}"


def summary_markdown(
    root: str,
    rows: Sequence[Row],
    *,
    stat: str,
    window: int,
    grid: Mapping[str, int],
    figures: Mapping[str, str],
    incomplete: Sequence[Run],
    notes: Sequence[str],
    reference_lines: Sequence[str] = (),
    aggregate: tuple[list[str], list[AggregateRow]] = ([], []),
    reps: int = DEFAULT_REPS,
) -> str:
    """``summary.md``: the tables, definitions, incomplete runs, notes and the embedded figures."""
    word = "IQM" if stat == "iqm" else "mean"
    out = [f"# Report: {root}", ""]
    out.append(
        f"Curves: per seed, at every grid step, the mean return of the last {window} finished episodes "
        f"(episodes cut short by a resume excluded); across seeds: mean with the min–max band, "
        f"IQM with a 95% stratified-bootstrap interval ({reps} replicates). "
        f"A grid point uses the seeds that reached it (`seeds` in curves.csv)."
    )
    out.append("")
    out.append(
        f"Final: the last grid step every seed with data reached. Steps to 50% / 90%: first grid step (reached by every seed) "
        f"where the {word} curve reaches that fraction of the best method's final {word} on the task (— : never, or the best "
        f"final return is not positive). Hours: wall-clock training time per run (mean over runs): "
        f"the hours the run recorded at its last evaluation (eval.csv), else from episodes.csv's steps_per_s. "
        "Completions: per episode, over the final window."
    )
    out.append("")
    for task in sorted({r.task for r in rows}):
        out.append(f"## {task}")
        out.append("")
        out.append(f"grid: every {grid[task]:,} steps")
        out.append("")
        out.append("| method | seeds | final step | final mean [min, max] | final IQM [95% CI] | steps to 50% | steps to 90% | hours/run | completions/episode |")
        out.append("|---|---|---|---|---|---|---|---|---|")
        for r in rows:
            if r.task != task:
                continue
            seeds = f"{r.seeds}" + (f" of {r.runs}" if r.seeds != r.runs else "") + (f" ({r.incomplete} incomplete)" if r.incomplete else "")
            out.append(
                f"| {r.method} | {seeds} | {fmt_steps(r.final_step)} | {fmt(r.final_mean)} [{fmt(r.final_min)}, {fmt(r.final_max)}] "
                f"| {fmt(r.final_iqm)} [{fmt(r.final_iqm_low)}, {fmt(r.final_iqm_high)}] | {fmt_steps(r.steps_to_50)} "
                f"| {fmt_steps(r.steps_to_90)} | {fmt(r.hours)} | {fmt(r.completions_per_episode)} |"
            )
        out.append("")
        if task in figures:
            out.append(f"![{task}]({figures[task]})")
            out.append("")
    tasks, agg = aggregate
    if agg:
        out.append("## All tasks")
        out.append("")
        out.append(
            f"IQM of the seeds' final returns, each divided by the best method's final IQM on its task, over {', '.join(tasks)}; "
            "95% interval from the stratified bootstrap (runs resampled within each task)."
        )
        out.append("")
        out.append("| method | tasks | runs | normalised IQM [95% CI] |")
        out.append("|---|---|---|---|")
        for a in agg:
            out.append(f"| {a.method} | {a.tasks} | {a.runs} | {a.iqm:.3f} [{a.low:.3f}, {a.high:.3f}] |")
        out.append("")
    if reference_lines:
        out.append("## Reference")
        out.append("")
        out.extend(reference_lines)
        out.append("")
    if incomplete:
        out.append(f"## Incomplete: {len(incomplete)} run{'s' if len(incomplete) != 1 else ''}")
        out.append("")
        out.append("Their curves stop where their logs do.")
        out.append("")
        for r in incomplete:
            out.append(f"- `{r.path}` ({r.task}, {r.method}, seed {r.seed}): {r.steps_done:,} of {r.total_steps:,} steps")
        out.append("")
    if notes:
        out.append("## Notes")
        out.append("")
        out.extend(f"- {n}" for n in notes)
        out.append("")
    return "\n".join(out)
