"""Learning curves in the study's format, optionally against published reference curves.

Trains (or resumes) one run per method and seed, then summarises each run the
way the reference data was made: at every point of a step grid, the mean
return of the last 100 finished episodes; then mean, min and max across
seeds. Writes ``curves.csv`` (columns as ``reference/ddpg_crm_halfcheetah.csv``:
task, method, step, seeds, mean_return, min_return, max_return) and
``curves.png`` (mean line, band from the lowest to the highest seed).

The study's setup is 3M steps and 4 seeds per configuration (many hours per
run on a CPU); a smoke run on the toy domain takes minutes::

    python benchmarks/learning_curves.py --task rmdsl/Point1D-Task1-v0 \\
        --methods sac-crm,sac-cross --seeds 2 --steps 6000 --out runs/curves-toy
    python benchmarks/learning_curves.py --task rmdsl/HalfCheetah-Task1-v0 \\
        --methods ddpg-crm,ddpg-cross --reference ../shared/reference/ddpg_crm_halfcheetah.csv \\
        --reference-task half_cheetah_task1

Needs matplotlib for the plot (``pip install matplotlib``); without it only
the CSV is written.
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections import deque
from pathlib import Path

import numpy as np

from rmdsl.learners import make_config, train
from rmdsl.learners.run_dir import RunDir


def curve(run: Path, grid: np.ndarray, window: int = 100) -> np.ndarray:
    """Mean return of the last ``window`` finished episodes at each grid step (NaN before the first)."""
    rows = RunDir(run).read_rows("episodes.csv")
    out = np.full(len(grid), np.nan)
    recent: deque[float] = deque(maxlen=window)
    i = 0
    for g, step in enumerate(grid):
        while i < len(rows) and int(rows[i]["step"]) <= step:
            if rows[i].get("interrupted", "0") != "1":  # episodes cut short by a resume are not finished ones
                recent.append(float(rows[i]["return"]))
            i += 1
        if recent:
            out[g] = float(np.mean(recent))
    return out


def read_reference(path: Path, task: str) -> dict[str, list[tuple[int, float, float, float]]]:
    """Reference curves by method: (step, mean, min, max)."""
    out: dict[str, list[tuple[int, float, float, float]]] = {}
    with path.open(newline="") as f:
        for r in csv.DictReader(f):
            if r["task"] == task:
                out.setdefault(r["method"], []).append(
                    (int(r["step"]), float(r["mean_return"]), float(r["min_return"]), float(r["max_return"]))
                )
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", required=True, help="task file or rmdsl id")
    p.add_argument("--methods", default="sac-crm,sac-cross", help="comma-separated ALGO-METHOD pairs")
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--steps", type=float, default=3e6)
    p.add_argument("--points", type=int, default=30, help="points on the step grid")
    p.add_argument("--out", default="runs/curves")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config overrides for every run")
    p.add_argument("--reference", help="reference CSV to draw and compare with")
    p.add_argument("--reference-task", help="task name in the reference CSV")
    args = p.parse_args()

    from rmdsl.learners.config import parse_set

    steps = int(args.steps)
    out = Path(args.out)
    overrides = parse_set(args.set)
    grid = np.linspace(steps / args.points, steps, args.points).astype(int)
    rows = []
    curves: dict[str, np.ndarray] = {}
    for pair in args.methods.split(","):
        algo, method = pair.strip().split("-", 1)
        per_seed = []
        for seed in range(args.seeds):
            run = out / f"{pair}-{seed}"
            config = make_config({"task": args.task, "algo": algo, "method": method, "seed": seed, "total_steps": steps, "progress": False}, overrides)
            done = (run / "final_model.zip").exists()
            if not done:
                train(config, run, resume=RunDir(run).latest_checkpoint() is not None)
            per_seed.append(curve(run, grid))
        data = np.vstack(per_seed)
        curves[pair] = data
        for g, step in enumerate(grid):
            col = data[:, g]
            if np.isnan(col).all():
                continue
            rows.append({
                "task": args.task, "method": pair, "step": int(step), "seeds": int(np.sum(~np.isnan(col))),
                "mean_return": round(float(np.nanmean(col)), 1), "min_return": round(float(np.nanmin(col)), 1),
                "max_return": round(float(np.nanmax(col)), 1),
            })
    out.mkdir(parents=True, exist_ok=True)
    with (out / "curves.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print(f"wrote {out / 'curves.csv'}")
    reference = read_reference(Path(args.reference), args.reference_task) if args.reference else {}
    for method, pts in reference.items():
        landmarks = {s: m for s, m, _, _ in pts}
        shown = [(s, landmarks[s]) for s in (150_000, 300_000, 1_000_000, 3_000_000) if s in landmarks]
        print(f"reference {method}: " + ", ".join(f"{m:.0f} at {s}" for s, m in shown))
    for pair, data in curves.items():
        last = data[:, -1]
        print(f"{pair}: mean {np.nanmean(last):.1f} (min {np.nanmin(last):.1f}, max {np.nanmax(last):.1f}) at {steps} steps")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib not installed: no plot (pip install matplotlib)")
        return 0
    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=120)
    for pair, data in curves.items():
        with np.errstate(all="ignore"):
            mean, lo, hi = np.nanmean(data, 0), np.nanmin(data, 0), np.nanmax(data, 0)
        line = ax.plot(grid, mean, label=f"{pair} ({args.seeds} seeds)")[0]
        ax.fill_between(grid, lo, hi, color=line.get_color(), alpha=0.2)
    for method, pts in reference.items():
        s, m, lo, hi = (np.array(v) for v in zip(*pts))
        keep = s <= steps
        if not keep.any():
            continue
        line = ax.plot(s[keep], m[keep], linestyle="--", label=f"reference {method}")[0]
        ax.fill_between(s[keep], lo[keep], hi[keep], color=line.get_color(), alpha=0.1)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("mean return (last 100 episodes)")
    ax.set_title(args.task)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "curves.png")
    print(f"wrote {out / 'curves.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
