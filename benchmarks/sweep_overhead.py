"""``rmc sweep``'s throughput with 2 workers vs 1, and its own overhead per run, measured in one run.

The toy study (``examples/studies/toy.yaml``: 8 runs of SAC-CRM and the
cross-product SAC on two point-mass tasks, real learning) is made twice in
fresh directories, first with one local worker, then with two, with a step
budget per run of ``--steps`` (default 1500, so a full run takes a few
minutes on 2 idle cores).

* **Aggregate throughput**: all steps of all runs / the sweep's wall-clock
  time, start-up of the workers included. Goal: 2 workers >= 1.7x 1 worker
  on a 2-core machine.
* **Overhead per run**: (the sweep's wall-clock time - the sum of the time
  the runs spent in ``rmdsl.learners.training``) / runs, for the 1-worker sweep,
  where the two add up on one core. It holds everything that is not
  training: planning, spawning the worker and importing torch there once,
  handing jobs over, logs, heartbeats, the state file. Goal: < 1 s.

The machine must be otherwise idle for the ratio to mean anything: with
other jobs on the cores, a second worker gets less than a core.

Usage: ``python benchmarks/sweep_overhead.py [--steps N]``. Exit status 1
when a goal is missed.
"""

from __future__ import annotations

import argparse
import io
import os
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
TOY = ROOT / "examples" / "studies" / "toy.yaml"
RATIO_GOAL = 1.7
OVERHEAD_GOAL = 1.0


def measure(steps: int, workers: int, folder: Path) -> dict:
    """Makes the toy study with ``workers`` workers; returns its figures."""
    from rmdsl.sweep import load_study, run_sweep

    data = yaml.safe_load(TOY.read_text(encoding="utf-8"))
    data.update(steps=steps, out=str(folder / f"runs-{workers}"))
    # The copy lives in a temporary folder: task files are named from the toy study's folder.
    data["tasks"] = [t if t.startswith("rmdsl/") else str((TOY.parent / t).resolve()) for t in data["tasks"]]
    path = folder / f"toy-{workers}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    study = load_study(path)
    log = io.StringIO()
    t0 = time.perf_counter()
    result = run_sweep(study, workers=workers, live=False, stream=log)
    wall = time.perf_counter() - t0
    if result.failed or len(result.done) != len(study.runs):
        print(log.getvalue(), file=sys.stderr)
        raise SystemExit(f"the {workers}-worker sweep did not finish every run")
    total = steps * len(study.runs)
    return {
        "workers": workers,
        "runs": len(study.runs),
        "wall": wall,
        "train": result.train_seconds,
        "steps_per_s": total / wall,
        # Worker-seconds not spent training, per run (1 worker: the sweep's own time).
        "overhead_per_run": (wall * workers - result.train_seconds) / len(study.runs),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1500, help="steps per run (default 1500)")
    args = parser.parse_args(argv)
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    with tempfile.TemporaryDirectory(prefix="rmc-sweep-bench-") as tmp:
        one = measure(args.steps, 1, Path(tmp))
        two = measure(args.steps, 2, Path(tmp))
    if load is not None:
        after = os.getloadavg()
        print(f"{os.cpu_count()} cores; load average {load[0]:.2f} before, {after[0]:.2f} after "
              "(an idle machine is near 0 before; the sweeps themselves add up to 2)")
    for m in (one, two):
        print(f"{m['workers']} worker(s): {m['runs']} runs x {args.steps} steps in {m['wall']:.1f} s "
              f"(training {m['train']:.1f} s summed over runs): {m['steps_per_s']:.1f} steps/s; "
              f"worker time not training {m['overhead_per_run']:.2f} s per run")
    ratio = two["steps_per_s"] / one["steps_per_s"]
    ok_ratio = ratio >= RATIO_GOAL
    ok_overhead = one["overhead_per_run"] < OVERHEAD_GOAL
    print(f"throughput 2 workers / 1 worker: {ratio:.2f}x (goal >= {RATIO_GOAL}x): {'PASS' if ok_ratio else 'FAIL'}")
    print(f"sweep overhead per run (1 worker): {one['overhead_per_run']:.2f} s (goal < {OVERHEAD_GOAL} s): "
          f"{'PASS' if ok_overhead else 'FAIL'}")
    return 0 if ok_ratio and ok_overhead else 1


if __name__ == "__main__":  # the workers are spawned: they import this file, and must not rerun it
    sys.exit(main())
