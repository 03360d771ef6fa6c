"""``rmc report``: figures and tables of the runs under a folder (a sweep, or any run directories)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rmdsl.cli.argtypes import nonempty


def register(sub) -> None:
    """Adds the ``report`` subcommand."""
    p = sub.add_parser(
        "report",
        help="learning-curve figures and summary tables of the runs under a folder",
        description=(
            "Find every run directory under DIR (any layout), group the runs by task and method from their stored "
            "configurations, and write per-task learning-curve figures (PNG, SVG), summary.md, summary.csv and "
            "curves.csv (the reference CSV's columns). Curves: per seed, at every grid step, the mean return of the "
            "last --window finished episodes; across seeds the mean with the min-max band, or (--stat iqm) the "
            "interquartile mean with a 95% stratified-bootstrap interval. Runs still going are reported as incomplete."
        ),
    )
    p.add_argument("dir", type=nonempty, metavar="DIR", help="a folder holding run directories (e.g. a sweep's out folder)")
    p.add_argument("--reference", type=nonempty, action="append", default=[], metavar="CSV",
                   help="reference curves to draw dashed (task,method,step,seeds,mean_return,min_return,max_return); repeatable")
    p.add_argument("--stat", choices=("mean", "iqm"), default="mean",
                   help="what the figures draw and steps-to-threshold use: mean with min-max band (default), or IQM with 95%% CI")
    p.add_argument("-o", "--out", type=nonempty, metavar="OUTDIR", help="output folder (default: DIR/report)")
    p.add_argument("--window", default="100", help="finished episodes averaged per point, 1 to 1e6 (default: 100)")
    p.add_argument("--grid", metavar="STEP", help="grid spacing in steps (default: per task, 1/2/5 x 10^k with at most 300 points)")
    p.add_argument("--reps", default="2000", help="bootstrap replicates for the IQM intervals, 100 to 100000 (default: 2000)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from rmdsl.runs.config import MAX_STEPS
    from rmdsl.runs.rules import Rule, check_value

    window = check_value(args.window, Rule("int", low=1, high=10**6), "--window")
    grid = None if args.grid is None else check_value(args.grid, Rule("int", low=1, high=MAX_STEPS), "--grid")
    reps = check_value(args.reps, Rule("int", low=100, high=100_000), "--reps")
    from rmdsl.report.build import build_report

    report = build_report(
        Path(args.dir), Path(args.out) if args.out else None, references=args.reference,
        stat=args.stat, window=window, grid_step=grid, reps=reps,
    )
    tasks = sorted(report.curves)
    methods = sorted({m for t in report.curves.values() for m in t})
    print(f"rmc report: {len(report.runs)} runs, {len(tasks)} task(s), {len(methods)} method(s) -> {report.out}")
    for r in report.rows:
        final = "no data yet" if r.final_step is None else f"final {r.final_mean:.4g} (min {r.final_min:.4g}, max {r.final_max:.4g}) at {r.final_step:,}"
        print(f"  {r.task} {r.method}: {r.seeds} seed(s), {final}")
    if report.incomplete:
        print(f"incomplete: {len(report.incomplete)} run(s)")
        for r in report.incomplete:
            print(f"  {r.path}: {r.steps_done:,} of {r.total_steps:,} steps")
    for n in report.notes:
        print(f"note: {n}", file=sys.stderr)
    print(f"wrote {len(report.written)} files, see {report.out / 'summary.md'}")
    return 0
