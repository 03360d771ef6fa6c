"""Time to a solved task: steps and wall-clock hours until each benchmark task is solved, per learner and seed.

The runs are a study's (``--study``, default ``examples/studies/eight-tasks.yaml``:
the eight tasks x SBX CrossQ-CRM, SAC-CRM and HRM-DDPG x 2 seeds, 400k steps on
Half-Cheetah and 1M on the Ant, a deterministic evaluation of 5 episodes
every 10k steps). This script makes or continues them with ``rmc sweep``
(resumable: rerun it to go on) and then reads each run's ``eval.csv``, which
records the evaluation's returns, completions, successes and the wall-clock
hours the run had trained by then (over all its processes; work redone
after a resume is counted once).

**Solved**, per kind of task (read from the compiled machine):

* *repeating* tasks (no terminal state: Half-Cheetah 1-2, Ant 1-2): the
  first evaluation in which every episode completes at least 3 cycles
  (``min_completions >= 3``); its mean return is reported with it;
* *terminating* tasks (Half-Cheetah 3-5, Ant 3): the first evaluation in
  which at least 4 of 5 episodes (80%) end in the machine's success state
  (terminal and accepting: ``successes``).

Reported per run: the steps reached, steps and hours to solved (and the
return there), how many of the evaluations from that one on also meet the
criterion (*held*: whether it stayed solved), the evaluation return at
100k, 150k and 300k steps, and the best evaluation return with its step. For Half-Cheetah task 1 also the first
evaluation with return >= 8000, the study's claim for SAC-CRM at 150k steps,
and the reference DDPG-CRM training return (``--reference``, the original
code's 20 published seeds) at the same steps.

Usage::

    python benchmarks/time_to_solve.py                    # make/continue every run (2 at a time), then the table
    python benchmarks/time_to_solve.py --only '*/sbx-crossq-crm/seed0'   # part of the grid (rmc sweep --only)
    python benchmarks/time_to_solve.py --table            # only the table of the runs on disk
    python benchmarks/time_to_solve.py --table --runs results/eight-tasks   # the committed evidence
    python benchmarks/time_to_solve.py --table --collect results/eight-tasks   # commit-sized copies + report

``--collect DIR`` copies every run's small files (``config.yaml``,
``task.rm``, ``versions.yaml``, ``episodes.csv``, ``eval.csv`` and
``solved.json`` where ``stop_when_solved`` ended the run; never models,
buffers or TensorBoard logs; :mod:`rmdsl.report.evidence`, which keeps a
committed copy that got further) to ``DIR/<task>/<method>/seed<k>/``,
writes this table to ``DIR/time_to_solve.md`` and runs ``rmc report DIR -o
DIR/report``; ``tests/test_results.py`` checks that both equal what the
committed runs give. Exit status: that of ``rmc sweep`` (1: a run failed,
130: interrupted), else 0.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # run from a checkout without installing

from rmdsl.compiler.task import load_task  # noqa: E402
from rmdsl.errors import RmdslError  # noqa: E402
from rmdsl.fileio import write_text_atomic  # noqa: E402
from rmdsl.runs.run_dir import EVAL, TASK, RunDir  # noqa: E402
from rmdsl.runs.solved import is_solved as criterion  # noqa: E402
from rmdsl.report.curves import read_reference  # noqa: E402
from rmdsl.report.evidence import collect  # noqa: E402
from rmdsl.report.runs import find_runs, read_run  # noqa: E402
from rmdsl.sweep.study import load_study  # noqa: E402

DEFAULT_STUDY = ROOT / "examples" / "studies" / "eight-tasks.yaml"
DEFAULT_REFERENCE = ROOT / "examples" / "reference" / "ddpg_crm_halfcheetah.csv"
REFERENCE_TASK, REFERENCE_METHOD = "half_cheetah_task1", "ddpg-crm"
RETURN_GOAL = 8000.0
DEFAULT_MILESTONES = (100_000, 150_000, 300_000)


@dataclass(frozen=True)
class Evaluation:
    """One ``eval.csv`` row."""

    step: int
    mean_return: float
    min_completions: float
    successes: float
    hours: float


@dataclass(frozen=True)
class Outcome:
    """What one run reached."""

    task: str
    method: str
    seed: int
    repeating: bool
    budget: int
    steps_done: int
    solved: Evaluation | None
    held: tuple[int, int]  # evaluations from the first solved one on: (solved, all); (0, 0) when never solved
    return_goal: Evaluation | None
    at: dict[int, float]
    best: Evaluation | None
    milestones: tuple[int, ...] = DEFAULT_MILESTONES

    @property
    def name(self) -> str:
        return f"{self.task}/{self.method}/seed{self.seed}"


def _cell(row: dict[str, str], key: str) -> float:
    try:
        return float(row.get(key) or "nan")
    except ValueError:
        return math.nan


def read_evaluations(run: Path) -> list[Evaluation]:
    """A run's evaluations, in step order (rows without a step are left out)."""
    rows = RunDir(run).read_rows(EVAL)
    out = []
    for r in rows:
        step = _cell(r, "step")
        if math.isfinite(step):
            out.append(Evaluation(int(step), _cell(r, "mean_return"), _cell(r, "min_completions"), _cell(r, "successes"),
                                  _cell(r, "hours")))
    return sorted(out, key=lambda e: e.step)


def is_solved(e: Evaluation, repeating: bool, episodes: int) -> bool:
    """The solved criterion of the module docstring for one evaluation of ``episodes`` episodes."""
    return criterion(e.min_completions, e.successes, repeating, episodes)


def outcome(path: Path, milestones: tuple[int, ...] = DEFAULT_MILESTONES) -> Outcome:
    """What the run at ``path`` reached (see the module docstring)."""
    run = read_run(path)
    repeating = not load_task(path / TASK).machine.terminal
    evals = read_evaluations(path)
    episodes = int(run.config.get("eval_episodes", 5))
    flags = [is_solved(e, repeating, episodes) for e in evals]
    first = flags.index(True) if True in flags else len(flags)
    solved = evals[first] if first < len(evals) else None
    held = (sum(flags[first:]), len(flags) - first)
    goal = next((e for e in evals if e.mean_return >= RETURN_GOAL), None) if run.task == REFERENCE_TASK else None
    at = {e.step: e.mean_return for e in evals if e.step in milestones}
    best = max(evals, key=lambda e: e.mean_return, default=None)
    return Outcome(run.task, run.method, run.seed, repeating, run.total_steps, run.steps_done, solved, held, goal, at,
                   best, milestones)


def outcomes(root: Path, tasks: set[str] | None, methods: set[str] | None,
             milestones: tuple[int, ...] = DEFAULT_MILESTONES) -> list[Outcome]:
    """Every run under ``root`` whose task and method are selected, in task, method, seed order."""
    found = [outcome(p, milestones) for p in find_runs(root)] if root.is_dir() else []
    keep = [o for o in found if (tasks is None or o.task in tasks) and (methods is None or o.method in methods)]
    return sorted(keep, key=lambda o: (o.task, o.method, o.seed))


def reference_curve(path: Path, milestones: tuple[int, ...] = DEFAULT_MILESTONES) -> dict[int, float]:
    """The reference DDPG-CRM mean training return at the milestones (empty, with a note, when unreadable)."""
    try:
        curve = read_reference(path)[REFERENCE_TASK][REFERENCE_METHOD]
    except (RmdslError, KeyError) as exc:
        print(f"reference: not used ({exc})", file=sys.stderr)
        return {}
    return {int(s): float(m) for s, m in zip(curve.step, curve.mean) if int(s) in milestones}


def _k(step: int) -> str:
    return f"{step // 1000}k" if step % 1000 == 0 else f"{step / 1000:.1f}k"


def _reached(e: Evaluation | None, done: int) -> str:
    if e is None:
        return f"not by {_k(done)}"
    hours = "?" if math.isnan(e.hours) else f"{e.hours:.2f} h"
    return f"{_k(e.step)} / {hours} ({e.mean_return:.0f})"


def table(found: list[Outcome], reference: dict[int, float], milestones: tuple[int, ...] = DEFAULT_MILESTONES) -> str:
    """The markdown table of the module docstring."""
    MILESTONES = milestones  # noqa: N806
    heads = " | ".join(f"eval @{_k(s)}" for s in MILESTONES)
    lines = [
        "Solved: repeating tasks, every deterministic evaluation episode completes >= 3 cycles; terminating tasks, "
        ">= 4 of 5 episodes end in the success state. Cells: steps / wall-clock hours trained (mean evaluation "
        "return there). Held: of the evaluations from the first solved one on, how many are solved too.",
        "",
        f"| run | kind | steps reached / budget | solved | held | {heads} | best eval |",
        "| --- | --- | --- | --- | --- | " + " | ".join("---" for _ in MILESTONES) + " | --- |",
    ]
    for o in found:
        best = "-" if o.best is None else f"{o.best.mean_return:.0f} @{_k(o.best.step)}"
        cells = " | ".join(f"{o.at[s]:.0f}" if s in o.at else "-" for s in MILESTONES)
        kind = "repeating" if o.repeating else "terminating"
        held = "-" if o.solved is None else f"{o.held[0]} of {o.held[1]}"
        lines.append(f"| {o.name} | {kind} | {_k(o.steps_done)} / {_k(o.budget)} | {_reached(o.solved, o.steps_done)} "
                     f"| {held} | {cells} | {best} |")
    hc1 = [o for o in found if o.task == REFERENCE_TASK]
    if hc1:
        lines += ["", f"Half-Cheetah task 1: first evaluation with mean return >= {RETURN_GOAL:.0f} (the study's claim "
                  "for SAC-CRM: about 8000 at 150k steps), and the return at the milestones beside the reference "
                  "DDPG-CRM (training return, mean of 20 seeds):", "",
                  f"| run | return >= {RETURN_GOAL:.0f} | " + " | ".join(_k(s) for s in MILESTONES) + " |",
                  "| --- | --- | " + " | ".join("---" for _ in MILESTONES) + " |"]
        if reference:
            lines.append("| reference DDPG-CRM (train) | - | " +
                         " | ".join(f"{reference[s]:.0f}" if s in reference else "-" for s in MILESTONES) + " |")
        for o in hc1:
            cells = " | ".join(f"{o.at[s]:.0f}" if s in o.at else "-" for s in MILESTONES)
            lines.append(f"| {o.name} (eval) | {_reached(o.return_goal, o.steps_done)} | {cells} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--study", type=Path, default=DEFAULT_STUDY, help="the study file of the runs (default: eight-tasks.yaml)")
    parser.add_argument("--runs", type=Path, default=None, help="the folder of the runs (default: the study's out)")
    parser.add_argument("--task", default="all", help="comma-separated task labels, or all (default)")
    parser.add_argument("--learners", default="all", help="comma-separated method labels (e.g. sbx-crossq-crm), or all")
    parser.add_argument("--only", action="append", help="passed to rmc sweep --only (repeatable): make only these runs")
    parser.add_argument("--workers", type=int, default=2, help="runs at a time (default: 2, one per core)")
    parser.add_argument("--reference", type=Path, default=DEFAULT_REFERENCE, help="reference CSV of HC task 1")
    parser.add_argument("--table", action="store_true", help="only print the table of the runs on disk")
    parser.add_argument("--milestones", default=",".join(str(m) for m in DEFAULT_MILESTONES),
                        help="comma-separated steps of the evaluation-return columns (default: 100000,150000,300000)")
    parser.add_argument("--collect", type=Path, default=None, metavar="DIR",
                        help="copy each run's small files to DIR, write DIR/time_to_solve.md and DIR/report")
    args = parser.parse_args()
    study = load_study(args.study)
    root = args.runs or study.out
    code = 0
    if not args.table:
        cmd = [sys.executable, "-m", "rmdsl", "sweep", str(args.study), "--workers", str(args.workers), "--no-progress",
               "--out", str(root)]
        for pattern in args.only or []:
            cmd += ["--only", pattern]
        env = dict(os.environ, OMP_NUM_THREADS="1",
                   XLA_FLAGS=os.environ.get("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"))
        code = subprocess.call(cmd, env=env)
    tasks = None if args.task == "all" else {t.strip() for t in args.task.split(",") if t.strip()}
    methods = None if args.learners == "all" else {m.strip() for m in args.learners.split(",") if m.strip()}
    milestones = tuple(int(float(m)) for m in args.milestones.split(",") if m.strip())
    found = outcomes(root, tasks, methods, milestones)
    text = table(found, reference_curve(args.reference, milestones), milestones)
    print(text, end="")
    if args.collect is not None:
        dest = args.collect
        copied = collect(root, dest)
        head = f"<!-- python benchmarks/time_to_solve.py --table --runs {dest} --milestones {args.milestones} -->\n"
        write_text_atomic(dest / "time_to_solve.md",
                          head + table(outcomes(dest, tasks, methods, milestones), reference_curve(args.reference, milestones), milestones))
        report = subprocess.call([sys.executable, "-m", "rmdsl", "report", str(dest), "-o", str(dest / "report")])
        print(f"collected {len(copied)} runs into {dest} (rmc report exit {report})", file=sys.stderr)
        code = code or report
    return code


if __name__ == "__main__":
    sys.exit(main())
