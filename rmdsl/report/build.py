"""``rmc report``'s work: read the runs under a folder, aggregate, and write figures and tables.

Everything that can be wrong with the inputs (no runs, a damaged log or
config, a bad reference CSV, matplotlib missing) fails before the first
output file is written, so a failed report never leaves half a report.

Outputs, in the output folder:

* ``TASK.png`` and ``TASK.svg``: per task, the learning-curve figure
  (:mod:`rmdsl.report.figures`);
* ``curves.csv``: every curve in the reference CSV's columns
  (:mod:`rmdsl.report.curves`), and with ``stat="iqm"`` also
  ``curves_iqm.csv`` (``task, method, step, seeds, iqm_return, iqm_low, iqm_high``);
* ``summary.md`` and ``summary.csv`` (:mod:`rmdsl.report.summary`).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rmdsl.errors import RmdslError
from rmdsl.fileio import write_text
from rmdsl.report.curves import (
    DEFAULT_WINDOW,
    Curve,
    default_grid_step,
    group_curves,
    merge_references,
    write_curves_csv,
)
from rmdsl.report.runs import Run, read_runs
from rmdsl.report.stats import DEFAULT_REPS
from rmdsl.report.summary import (
    Row,
    aggregate_rows,
    differing_settings,
    fmt,
    fmt_steps,
    summarise,
    summary_csv_text,
    summary_markdown,
)

__all__ = ["Report", "build_report", "STATS"]

STATS = ("mean", "iqm")


@dataclass
class Report:
    """What :func:`build_report` found and wrote."""

    out: Path
    runs: list[Run]
    curves: dict[str, dict[str, Curve]]
    rows: list[Row]
    incomplete: list[Run]
    notes: list[str]
    written: list[Path] = field(default_factory=list)
    figures: dict[str, object] = field(default_factory=dict)
    #: ``--stat iqm``: the tasks of the "all tasks" table and its rows (see :func:`rmdsl.report.summary.aggregate_rows`).
    aggregate: tuple[list[str], list] = ([], [])


def build_report(
    root: str | Path,
    out: str | Path | None = None,
    *,
    references: Sequence[str | Path] = (),
    stat: str = "mean",
    window: int = DEFAULT_WINDOW,
    grid_step: int | None = None,
    reps: int = DEFAULT_REPS,
    seed: int = 0,
) -> Report:
    """Reads every run under ``root`` and writes the report to ``out`` (default ``root/report``).

    Args:
        root: A folder holding run directories at any depth.
        out: The output folder (created if missing).
        references: Reference CSVs to overlay.
        stat: ``"mean"`` or ``"iqm"``: what the figures draw and the
            steps-to-threshold columns use.
        window: Episodes averaged per point.
        grid_step: Grid spacing (default: per task, see :func:`default_grid_step`).
        reps: Bootstrap replicates for the IQM intervals.
        seed: Seed of the bootstrap.

    Raises:
        RmdslError: See the module docstring.
        ModuleNotFoundError: matplotlib is not installed (the CLI names the extra).
    """
    if stat not in STATS:
        raise RmdslError(f"--stat must be one of {', '.join(STATS)}, not {stat!r}")
    root = Path(root)
    out = Path(out) if out is not None else root / "report"
    if out.exists() and not out.is_dir():
        raise RmdslError(f"-o {out} is a file; the report is a folder of files")
    from rmdsl.report import figures  # imports matplotlib: fail before writing anything

    runs = read_runs(root)
    reference = merge_references(references)
    curves = group_curves(runs, grid_step, window)
    if stat == "iqm":
        for methods in curves.values():
            for c in methods.values():
                c.add_iqm(reps=reps, seed=seed)
    rows = summarise(curves, stat=stat, window=window, reps=reps, seed=seed)
    incomplete = sorted((r for r in runs if not r.complete), key=lambda r: str(r.path))
    notes = _notes(runs, curves, reference)
    aggregate = aggregate_rows(curves, rows, reps=reps, seed=seed) if stat == "iqm" else ([], [])

    out.mkdir(parents=True, exist_ok=True)
    report = Report(out, runs, curves, rows, incomplete, notes, aggregate=aggregate)
    palette = figures.colours([m for t in curves.values() for m in t] + [m for t in reference.values() for m in t])
    embedded = {}
    for task, methods in curves.items():
        fig = figures.plot_task(task, methods, reference.get(task), stat=stat, window=window, palette=palette)
        report.figures[task] = fig
        report.written += figures.save_figure(fig, out / task)
        embedded[task] = f"{task}.png"
    ours = [c for t in sorted(curves) for _, c in sorted(curves[t].items())]
    report.written.append(write_curves_csv(out / "curves.csv", ours))
    if stat == "iqm":
        report.written.append(write_text(out / "curves_iqm.csv", _iqm_csv(ours)))
    report.written.append(write_text(out / "summary.csv", summary_csv_text(rows)))
    grid = {t: grid_step or default_grid_step(max(r.total_steps for r in runs if r.task == t)) for t in curves}
    text = summary_markdown(
        str(root), rows, stat=stat, window=window, grid=grid, figures=embedded, incomplete=incomplete, notes=notes,
        reference_lines=_reference_lines(rows, reference), aggregate=aggregate, reps=reps,
    )
    report.written.append(write_text(out / "summary.md", text))
    return report


def _notes(runs: Sequence[Run], curves: dict[str, dict[str, Curve]], reference: dict[str, dict[str, Curve]]) -> list[str]:
    notes = []
    for task, methods in curves.items():
        for method, c in methods.items():
            differ = differing_settings(c.runs)
            if differ:
                notes.append(f"{task} {method}: its runs differ in {', '.join(differ)} (grouped by task and method label only)")
            seeds = [r.seed for r in c.runs]
            twice = sorted({s for s in seeds if seeds.count(s) > 1})
            if twice:
                notes.append(f"{task} {method}: seed(s) {', '.join(map(str, twice))} appear in more than one run directory")
            for i, r in enumerate(c.runs):
                if not np.isnan(c.per_seed[i]).all():
                    continue
                notes.append(f"{r.path}: no finished episode at a grid step yet; left out of the curves")
    unmatched = sorted(set(reference) - set(curves))
    if unmatched:
        notes.append(f"reference tasks without runs here (not drawn): {', '.join(unmatched)}")
    return notes


def _reference_lines(rows: Sequence[Row], reference: dict[str, dict[str, Curve]]) -> list[str]:
    """Per task and reference method, the reference at our final step next to ours of the same label."""
    lines = []
    for task in sorted(reference):
        ours = {r.method: r for r in rows if r.task == task}
        if not ours:
            continue
        last = max((r.final_step for r in ours.values() if r.final_step is not None), default=None)
        if last is None:
            continue
        lines.append(
            f"{task}: each reference curve at our method's final step (the same label's; others at {last:,}), "
            "at the reference's last grid step at or before it:"
        )
        lines.append("")
        first = min(int(c.step[0]) for c in reference[task].values())
        if first > last:
            lines.append(f"- the reference starts at {first:,} steps: nothing to compare yet")
            lines.append("")
            continue
        for method, c in sorted(reference[task].items()):
            mine = ours.get(method)
            at = mine.final_step if mine is not None and mine.final_step is not None else last
            k = np.flatnonzero(c.step <= at)
            if not len(k):
                lines.append(f"- reference {method}: no point at or before {at:,}")
                continue
            j = int(k[-1])
            ours_text = (
                f"; ours {fmt(mine.final_mean)} [{fmt(mine.final_min)}, {fmt(mine.final_max)}] at {fmt_steps(mine.final_step)}"
                if mine is not None and mine.final_step is not None else ""
            )
            lines.append(
                f"- reference {method} at {int(c.step[j]):,}: {fmt(c.mean[j])} [{fmt(c.low[j])}, {fmt(c.high[j])}], "
                f"{int(c.seeds[j])} seeds{ours_text}"
            )
        lines.append("")
    return lines


def _iqm_csv(curves: Sequence[Curve]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(("task", "method", "step", "seeds", "iqm_return", "iqm_low", "iqm_high"))
    for c in curves:
        for j in range(len(c.step)):
            w.writerow([c.task, c.method, int(c.step[j]), int(c.seeds[j]), *(repr(round(float(v[j]), 4)) for v in (c.iqm, c.iqm_low, c.iqm_high))])
    return buf.getvalue()
