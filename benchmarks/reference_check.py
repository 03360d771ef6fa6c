"""The original code's recipes against its published learning curves.

Trains (or resumes) Half-Cheetah task 1 with the ``original-ddpg-crm`` preset
and Half-Cheetah task 5 with ``original-ddpg-hrm``, for a few seeds each, and
prints, at 10k to 300k steps (the issue asks for 150k, 200k, 250k, 300k), next to the reference's mean and
min–max band across its 20 seeds (``reference/ddpg_crm_halfcheetah.csv``):

* the **training** return as the reference measured it: per seed, the mean
  return of the last 100 finished training episodes (episodes cut short by a
  resume are left out);
* the **evaluation** return: the mean of the deterministic evaluation
  episodes run at that step (``eval.csv``).

Goal: every seed inside the reference band from 200k steps on (training
return, the reference's own measure). A training return is marked ``in``,
``ABV`` (above the best reference seed) or ``BLW`` (below the worst). Each run is an ordinary ``rmc train``
run directory, so the script is resumable: rerun it and it continues what it
finds (``--report`` only reads). Runs go in parallel, ``--jobs`` at a time,
each with one torch thread::

    nohup python benchmarks/reference_check.py --jobs 2 > runs/reference-check.log 2>&1 &
    python benchmarks/reference_check.py --report
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rmdsl.cli import EXIT_INTERRUPTED
from rmdsl.runs.names import parse_method
from rmdsl.report.curves import read_reference, seed_curve
from rmdsl.report.runs import read_run

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_REFERENCE = ROOT / "examples" / "reference" / "ddpg_crm_halfcheetah.csv"

#: (task file, preset, task name and method in the reference CSV)
CHECKS = [
    ("tasks/half_cheetah/task1.rm", "original-ddpg-crm", "half_cheetah_task1", "ddpg-crm"),
    ("tasks/half_cheetah/task5.rm", "original-ddpg-hrm", "half_cheetah_task5", "hrm-ddpg"),
]
LANDMARKS = (10_000, 20_000, 50_000, 100_000, 150_000, 200_000, 250_000, 300_000)
GOAL_FROM = 200_000


def _rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@dataclass
class Seed:
    """What one seed's run directory holds, read once (``rmc report``'s reader)."""

    steps_done: int
    #: Landmark -> training return: per seed, the mean of the last 100 finished episodes (the reference's measure).
    train: dict[int, float]
    #: Landmark -> mean return of the deterministic evaluation logged there (``eval.csv``).
    eval: dict[int, float]


def read_seed(run: Path, window: int = 100) -> Seed:
    """The run at ``run`` at the landmarks; empty before it has started."""
    if not (run / "config.yaml").exists():
        return Seed(0, {}, {})
    found = read_run(run)
    curve = seed_curve(found.episodes, found.steps_done, np.array(LANDMARKS), window)
    train = {step: float(v) for step, v in zip(LANDMARKS, curve.tolist()) if not math.isnan(v)}
    evals = {int(r["step"]): float(r["mean_return"]) for r in _rows(run / "eval.csv")}
    return Seed(found.steps_done, train, {step: evals[step] for step in LANDMARKS if step in evals})


def reference(path: Path) -> dict[tuple[str, str, int], tuple[float, float, float]]:
    """(task, method label, step) -> (mean, min, max) across the reference seeds (``rmc report``'s reader)."""
    out = {}
    for task, methods in read_reference(path).items():
        for method, c in methods.items():
            for s, m, lo, hi in zip(c.step.tolist(), c.mean.tolist(), c.low.tolist(), c.high.tolist()):
                out[task, method, s] = (m, lo, hi)
    return out


#: Set when a run was interrupted (Ctrl-C, exit 130): the runs not started yet are skipped.
STOP = threading.Event()


def run_one(task: str, preset: str, seed: int, steps: int, run: Path) -> int:
    """Trains or resumes one run to ``steps``; returns the exit code of ``rmc train``."""
    if (run / "final_model.zip").exists():
        return 0
    if STOP.is_set():
        return EXIT_INTERRUPTED
    rmc = [sys.executable, "-m", "rmdsl", "train"]
    if (run / "checkpoints").exists() and any((run / "checkpoints").glob("step-*")):
        cmd = [*rmc, "--resume", str(run)]
    else:
        if run.exists():  # started but stopped before its first checkpoint: nothing to resume, keep it aside
            run.rename(run.with_name(f"{run.name}.no-checkpoint-{time.strftime('%Y%m%d-%H%M%S')}"))
        cmd = [
            *rmc, task, "--preset", preset, "--seed", str(seed), "--steps", str(steps), "--out", str(run),
            "--no-progress", "--set", "eval_every=50000", "--set", "checkpoint_every=25000",
            "--set", "eval_episodes=5", "--set", "torch_threads=1",
        ]
    run.parent.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    with (run.parent / f"{run.name}.log").open("a") as log:
        log.write(f"\n$ {' '.join(cmd)}   # {time.strftime('%Y-%m-%d %H:%M:%S')}\n")
        log.flush()
        code = subprocess.call(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, env=env)
    if code == EXIT_INTERRUPTED:
        STOP.set()
    return code


def report(out: Path, seeds: int, ref_path: Path) -> bool:
    """Prints the comparison table; returns whether no finished landmark misses the goal (one without a reference cannot)."""
    ref = reference(ref_path) if ref_path.exists() else {}
    if not ref:
        print(f"reference {ref_path} not found: printing our figures only")
    ok = True
    complete = True
    unchecked = False  # a landmark of the goal without a reference band
    for _, preset, ref_task, ref_method in CHECKS:
        print(f"\n{preset} on {ref_task} (reference: {ref_method}, 20 seeds)")
        print(f"{'step':>8} | {'ref mean':>8} {'ref min':>8} {'ref max':>8} | " + " | ".join(f"seed{s} train   eval " for s in range(seeds)))
        runs = [read_seed(out / preset / f"seed{s}") for s in range(seeds)]
        for step in LANDMARKS:
            mean, lo, hi = ref.get((ref_task, parse_method(ref_method).label, step), (float("nan"),) * 3)
            cells = []
            for seed in runs:
                tr, ev = seed.train.get(step), seed.eval.get(step)
                inside = tr is not None and lo <= tr <= hi
                if step >= GOAL_FROM:
                    if tr is None:
                        complete = False
                    elif math.isnan(lo):
                        unchecked = True
                    elif not inside:
                        ok = False
                if tr is None or math.isnan(lo):  # no return yet, or no reference band at this step
                    mark = ""
                else:
                    mark = " in " if inside else (" ABV" if tr > hi else " BLW")
                cells.append(f"{'—' if tr is None else f'{tr:7.0f}'}{mark:4} {'—' if ev is None else f'{ev:6.0f}'}")
            print(f"{step:>8} | {mean:8.0f} {lo:8.0f} {hi:8.0f} | " + " | ".join(cells))
        for s, seed in enumerate(runs):
            print(f"  seed{s}: {seed.steps_done} steps done")
    verdict = "FAIL" if not ok else ("INCOMPLETE" if not complete else ("NO REFERENCE" if unchecked else "PASS"))
    print(f"\ngoal: every seed's training return inside the reference band from {GOAL_FROM} steps on: {verdict}")
    return ok


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--steps", type=int, default=300_000)
    p.add_argument("--jobs", type=int, default=2, help="runs trained at once (one per core)")
    p.add_argument("--out", default=str(ROOT / "runs" / "reference-check"))
    p.add_argument("--reference", default=str(DEFAULT_REFERENCE))
    p.add_argument("--report", action="store_true", help="only print the comparison of what is there")
    args = p.parse_args()
    out = Path(args.out)
    if not args.report:
        jobs = [
            (task, preset, seed, args.steps, out / preset / f"seed{seed}")
            for seed in range(args.seeds)
            for task, preset, _, _ in CHECKS
        ]
        with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            codes = list(pool.map(lambda j: run_one(*j), jobs))
        for job, code in zip(jobs, codes):
            if code:
                print(f"{job[4]}: rmc train exited {code} (see {job[4]}.log)")
    return 0 if report(out, args.seeds, Path(args.reference)) else 1


if __name__ == "__main__":
    sys.exit(main())
