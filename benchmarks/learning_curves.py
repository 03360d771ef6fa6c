"""Learning curves in the study's format, optionally against published reference curves.

Trains (or resumes) one run per method and seed, then reports them with
``rmc report``'s implementation (:func:`rmdsl.report.build.build_report`, the
one aggregation of the project): at every point of a step grid, per seed the
mean return of the last 100 finished episodes; then mean, min and max across
seeds. Writes ``OUT/report/``: ``curves.csv`` (the columns of
``reference/ddpg_crm_halfcheetah.csv``), the task's figure (PNG, SVG) and
``summary.md``/``summary.csv``; prints the reference's landmarks and each
method's final figures.

Task and method names are the shared labels (:mod:`rmdsl.runs.names`),
so ``rmdsl/HalfCheetah-Task1-v0`` meets the reference's
``half_cheetah_task1`` without being told.

The study's setup is 3M steps and 4 seeds per configuration (many hours per
run on a CPU); a smoke run on the toy domain takes minutes::

    python benchmarks/learning_curves.py --task rmdsl/Point1D-Task1-v0 \\
        --methods sac-crm,sac-cross --seeds 2 --steps 6000 --out runs/curves-toy
    python benchmarks/learning_curves.py --task rmdsl/HalfCheetah-Task1-v0 \\
        --methods ddpg-crm,ddpg-cross --reference examples/reference/ddpg_crm_halfcheetah.csv

Needs matplotlib (``pip install "rmdsl[report]"``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rmdsl.learners import make_config, train
from rmdsl.runs.config import parse_set
from rmdsl.runs.names import parse_method, run_method_label, task_label
from rmdsl.runs.run_dir import RunDir
from rmdsl.report.build import build_report
from rmdsl.report.curves import read_reference

LANDMARKS = (150_000, 300_000, 1_000_000, 3_000_000)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", required=True, help="task file or rmdsl id")
    p.add_argument("--methods", default="sac-crm,sac-cross", help="comma-separated method labels (ALGO-METHOD[-shaping])")
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--steps", type=float, default=3e6)
    p.add_argument("--points", type=int, default=30, help="points on the step grid")
    p.add_argument("--out", default="runs/curves")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config overrides for every run")
    p.add_argument("--reference", help="reference CSV to draw and compare with")
    args = p.parse_args()

    steps = int(args.steps)
    out = Path(args.out)
    overrides = parse_set(args.set)
    for label in args.methods.split(","):
        spec = parse_method(label)
        for seed in range(args.seeds):
            config = make_config({"task": args.task, **spec.settings(), "seed": seed, "total_steps": steps, "progress": False}, overrides)
            # the label of what runs: --set may change the backend or shaping the method label said
            run = out / f"{run_method_label(config)}-{seed}"
            if not (run / "final_model.zip").exists():
                train(config, run, resume=RunDir(run).latest_checkpoint() is not None)
    report = build_report(
        out, out / "report", references=[args.reference] if args.reference else [], grid_step=max(1, steps // args.points)
    )
    print(f"wrote {', '.join(str(p) for p in report.written)}")
    task = task_label(args.task)
    if args.reference:
        for method, c in sorted(read_reference(args.reference).get(task, {}).items()):
            landmarks = dict(zip(c.step.tolist(), c.mean.tolist()))
            shown = [(s, landmarks[s]) for s in LANDMARKS if s in landmarks]
            print(f"reference {method}: " + ", ".join(f"{m:.0f} at {s}" for s, m in shown))
    for r in report.rows:
        print(f"{r.method}: mean {r.final_mean:.1f} (min {r.final_min:.1f}, max {r.final_max:.1f}) at {r.final_step} steps, {r.seeds} seeds")
    return 0


if __name__ == "__main__":
    sys.exit(main())
