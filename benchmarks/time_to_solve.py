"""Time to a solved task: steps and wall-clock hours until Half-Cheetah task 1 is solved, per learner.

For each learner and seed, a CRM run of ``rmdsl/HalfCheetah-Task1-v0`` with
a budget of ``--steps`` (400k) environment steps, evaluated every
``--eval-every`` (10k) steps with ``--eval-episodes`` (5) deterministic
episodes (``eval.csv``).
Reported per run:

* steps and hours to the first evaluation with >= 3 completions per
  episode (three round trips), and to the first with mean return >= 8000
  (the original DDPG-CRM's level after 3M steps);
* the evaluation return at 100k/150k/200k/300k/400k steps, and the training
  return measured as the reference data is (mean of the last 100 finished
  episodes, ``rmdsl.report``), beside the reference DDPG-CRM curve
  (``--reference``, the original code's published runs, 20 seeds). The study
  claims SAC-CRM reaches about 8000 in 150k steps: the 150k column says how
  close each learner comes.

Learners (``--learners``, default ``sb3-sac,sbx-sac,sbx-crossq``): SB3 SAC-CRM
and SBX SAC-CRM with today's defaults (batch 100·n = 200, 2x256), and one of
CrossQ-CRM/TQC-CRM. CrossQ is the default third: on the toy task it solved in
about 3k steps where TQC needed about 4k (tests/test_tqc_crossq.py), it makes
one update per step without target networks, and SBX runs it on JAX; it
uses CrossQ's own learning rate (1e-3). ``sbx-tqc``, ``sb3-crossq`` and
``sb3-tqc`` can be named instead or as well.

Resumable: runs live in ``OUT/<learner>-seed<k>/`` (rmdsl run directories);
a run that exists is continued with ``rmc train --resume`` up to the budget
(a larger ``--steps`` trains it further), a finished one is only reported.
Wall-clock time is measured by this script: it stamps each new row of a
run's ``eval.csv`` with the hours the run has trained so far (polling every
2 s) in ``OUT/<learner>-seed<k>.timing.csv``; a resumed run adds to the
hours it had at the checkpoint it resumed from (work lost after that
checkpoint is not counted). Hours include evaluation and process start.

``--jobs N`` runs N runs at a time (one per core; each uses one torch thread,
JAX its own pool). ``--table`` only prints the table of what is on disk.

Usage: ``python benchmarks/time_to_solve.py --out runs/time_to_solve [--jobs 2]``;
a smoke run: ``--steps 3000 --eval-every 1000 --out /tmp/tts``.
Exit status 1 when a run failed, 130 when one was interrupted (the others still queued are not started).
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rmdsl.cli import EXIT_INTERRUPTED
from rmdsl.errors import RmdslError
from rmdsl.fileio import write_text_atomic
from rmdsl.learners.run_dir import RunDir
from rmdsl.report.curves import read_reference, seed_curve
from rmdsl.report.runs import read_episodes

TASK = "rmdsl/HalfCheetah-Task1-v0"
REFERENCE_TASK, REFERENCE_METHOD = "half_cheetah_task1", "ddpg-crm"
DEFAULT_REFERENCE = Path(__file__).resolve().parents[1] / "examples" / "reference" / "ddpg_crm_halfcheetah.csv"
COMPLETIONS_GOAL = 3
RETURN_GOAL = 8000.0
MILESTONES = (100_000, 150_000, 200_000, 300_000, 400_000)
POLL_S = 2.0

#: Learner label -> the settings of its runs (everything else: rmdsl's defaults for CRM).
LEARNERS: dict[str, dict] = {
    "sb3-sac": {"algo": "sac", "backend": "sb3"},
    "sbx-sac": {"algo": "sac", "backend": "sbx"},
    "sbx-crossq": {"algo": "crossq", "backend": "sbx", "learning_rate": 1e-3},
    "sb3-crossq": {"algo": "crossq", "backend": "sb3", "learning_rate": 1e-3},
    "sbx-tqc": {"algo": "tqc", "backend": "sbx"},
    "sb3-tqc": {"algo": "tqc", "backend": "sb3"},
}
DEFAULT_LEARNERS = "sb3-sac,sbx-sac,sbx-crossq"


@dataclass
class Job:
    """One run: a learner and a seed, its directory and its timing file."""

    learner: str
    seed: int
    out: Path

    @property
    def name(self) -> str:
        return f"{self.learner}-seed{self.seed}"

    @property
    def run_dir(self) -> Path:
        return self.out / self.name

    @property
    def timing_path(self) -> Path:
        return self.out / f"{self.name}.timing.csv"

    @property
    def log_path(self) -> Path:
        return self.out / f"{self.name}.log"


# -- timing -------------------------------------------------------------------
def read_timing(path: Path) -> dict[int, float]:
    """``{step: hours trained}`` of a timing file (empty when there is none)."""
    if not path.is_file():
        return {}
    rows = csv.DictReader(io.StringIO(path.read_text(encoding="utf-8")))
    return {int(r["step"]): float(r["hours"]) for r in rows}


def write_timing(path: Path, timing: dict[int, float]) -> None:
    text = "step,hours\n" + "".join(f"{s},{h:.6f}\n" for s, h in sorted(timing.items()))
    write_text_atomic(path, text)


def checkpoint_step(run: RunDir) -> int:
    """The step of the newest complete checkpoint (what a resume starts from), or 0."""
    ckpt = run.latest_checkpoint()
    return int(ckpt.name.split("-")[1]) if ckpt is not None else 0


def eval_steps(run: RunDir) -> list[int]:
    return [int(float(r["step"])) for r in run.read_rows("eval.csv")]


# -- running ------------------------------------------------------------------
def command(job: Job, steps: int, eval_every: int, checkpoint_every: int, eval_episodes: int = 5) -> list[str] | None:
    """The ``rmc train`` command that brings ``job`` to ``steps``, or ``None`` when it is there already."""
    base = [sys.executable, "-m", "rmdsl", "train"]
    run = RunDir(job.run_dir)
    if (job.run_dir / "config.yaml").exists():
        if checkpoint_step(run) >= steps:
            return None
        return [*base, "--resume", str(job.run_dir), "--steps", str(steps), "--no-progress"]
    settings = {**LEARNERS[job.learner], "eval_every": eval_every, "checkpoint_every": checkpoint_every,
                "eval_episodes": eval_episodes}
    algo = settings.pop("algo")
    sets = [x for k, v in settings.items() for x in ("--set", f"{k}={v}")]
    return [*base, TASK, "--algo", algo, "--method", "crm", "--seed", str(job.seed), "--steps", str(steps),
            "--out", str(job.run_dir), "--no-progress", *sets]


class Running:
    """A started ``rmc train`` process and the bookkeeping of its wall-clock time."""

    def __init__(self, job: Job, cmd: list[str]) -> None:
        self.job = job
        run = RunDir(job.run_dir)
        start_step = checkpoint_step(run) if (job.run_dir / "config.yaml").exists() else 0
        # The hours at the resumed checkpoint (its evaluation was stamped); later rows are redone.
        self.timing = {s: h for s, h in read_timing(job.timing_path).items() if s <= start_step}
        self.base_hours = self.timing.get(start_step, 0.0)
        self.seen = {s for s in eval_steps(run) if s <= start_step}
        job.out.mkdir(parents=True, exist_ok=True)
        self.log = job.log_path.open("a", encoding="utf-8")
        self.log.write(f"\n$ {' '.join(cmd)}\n")
        self.log.flush()
        env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
        self.t0 = time.monotonic()
        # Its own session: a Ctrl-C at the terminal reaches this script only, which
        # passes on exactly one SIGINT (a second one would abort the run unsaved).
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        write_timing(job.timing_path, self.timing)

    def hours(self) -> float:
        return self.base_hours + (time.monotonic() - self.t0) / 3600.0

    def stamp(self) -> None:
        """Gives each evaluation logged since the last look the hours trained so far."""
        new = [s for s in eval_steps(RunDir(self.job.run_dir)) if s not in self.seen]
        if new:
            now = self.hours()
            for s in new:
                self.timing[s] = now
                self.seen.add(s)
            write_timing(self.job.timing_path, self.timing)

    def poll(self) -> int | None:
        code = self.proc.poll()
        self.stamp()
        if code is not None:
            self.log.close()
        return code


def run_all(jobs: list[Job], steps: int, eval_every: int, checkpoint_every: int, eval_episodes: int,
            parallel: int) -> tuple[list[str], bool]:
    """Runs every job that is short of ``steps``, ``parallel`` at a time; returns the failures and whether a run was interrupted."""
    todo = [(job, cmd) for job in jobs if (cmd := command(job, steps, eval_every, checkpoint_every, eval_episodes)) is not None]
    for job in jobs:
        if all(job is not j for j, _ in todo):
            print(f"{job.name}: already at {steps} steps", flush=True)
    running: list[Running] = []
    failures = []
    interrupted = False
    try:
        while todo or running:
            while todo and len(running) < parallel:
                job, cmd = todo.pop(0)
                print(f"{job.name}: {'resuming' if '--resume' in cmd else 'starting'} (log {job.log_path})", flush=True)
                running.append(Running(job, cmd))
            time.sleep(POLL_S)
            for r in list(running):
                code = r.poll()
                if code is None:
                    continue
                running.remove(r)
                if code == EXIT_INTERRUPTED:  # its rmc train was sent SIGINT and saved a checkpoint: the user is stopping
                    print(f"{r.job.name}: interrupted after {r.hours():.2f} h trained; checkpoint saved, rerun to resume; "
                          f"not starting the {len(todo)} runs still queued", flush=True)
                    todo.clear()
                    interrupted = True
                    continue
                state = "done" if code == 0 else f"FAILED (exit {code}; see {r.job.log_path})"
                print(f"{r.job.name}: {state} after {r.hours():.2f} h trained", flush=True)
                if code != 0:
                    failures.append(r.job.name)
    except KeyboardInterrupt:
        for r in running:  # each run saves a checkpoint on SIGINT; the next start resumes it
            r.proc.send_signal(signal.SIGINT)
        for r in running:
            r.proc.wait()
            r.stamp()
        raise
    return failures, interrupted


# -- the table ------------------------------------------------------------------
@dataclass
class Outcome:
    """What one run reached."""

    name: str
    steps_done: int
    first_completions: tuple[int, float | None] | None
    first_return: tuple[int, float | None] | None
    eval_return: dict[int, float]
    train_return: dict[int, float]
    best: tuple[int, float] | None


def outcome(job: Job) -> Outcome:
    run = RunDir(job.run_dir)
    rows = [(int(float(r["step"])), float(r["mean_return"]), float(r["mean_completions"])) for r in run.read_rows("eval.csv")]
    timing = read_timing(job.timing_path)
    reached = max([checkpoint_step(run), *(s for s, _, _ in rows)], default=0)

    def first(ok) -> tuple[int, float | None] | None:
        return next(((s, timing.get(s)) for s, ret, c in rows if ok(ret, c)), None)

    train: dict[int, float] = {}
    if (job.run_dir / "episodes.csv").exists():
        grid = np.array(MILESTONES)
        values = seed_curve(read_episodes(run), reached, grid)
        train = {int(s): float(v) for s, v in zip(grid, values) if not math.isnan(v)}
    best = max(((s, ret) for s, ret, _ in rows), key=lambda x: x[1], default=None)
    return Outcome(
        job.name,
        reached,
        first(lambda ret, c: c >= COMPLETIONS_GOAL),
        first(lambda ret, c: ret >= RETURN_GOAL),
        {s: ret for s, ret, _ in rows if s in MILESTONES},
        train,
        best,
    )


def reference_curve(path: Path) -> dict[int, float]:
    """The reference DDPG-CRM mean return at the milestones (empty, with a note, when unreadable)."""
    try:
        curve = read_reference(path)[REFERENCE_TASK][REFERENCE_METHOD]
    except (RmdslError, KeyError) as exc:
        print(f"reference: not used ({exc})")
        return {}
    return {int(s): float(m) for s, m in zip(curve.step, curve.mean) if int(s) in MILESTONES}


def _reach(x: tuple[int, float | None] | None, done: int) -> str:
    if x is None:
        return f"not by {done // 1000}k"
    step, hours = x
    return f"{step // 1000}k / {'?' if hours is None else f'{hours:.2f} h'}"


def _num(d: dict[int, float], s: int) -> str:
    return f"{d[s]:.0f}" if s in d else "-"


def print_table(outcomes: list[Outcome], reference: dict[int, float], steps: int) -> None:
    print(f"\nHalf-Cheetah task 1, CRM, budget {steps} steps; steps / hours to the first deterministic evaluation "
          f"with >= {COMPLETIONS_GOAL} completions and with mean return >= {RETURN_GOAL:.0f}")
    print(f"{'run':<22} {'steps':>7} {'>= 3 completions':>18} {'return >= 8000':>18} {'best eval':>14}")
    for o in outcomes:
        best = "-" if o.best is None else f"{o.best[1]:.0f} @{o.best[0] // 1000}k"
        print(f"{o.name:<22} {o.steps_done:>7} {_reach(o.first_completions, o.steps_done):>18} "
              f"{_reach(o.first_return, o.steps_done):>18} {best:>14}")
    heads = "".join(f"{s // 1000:>9}k" for s in MILESTONES)
    print(f"\nreturn at{'':<13}{heads}   (eval: deterministic; train: last 100 episodes, as the reference)")
    print(f"{'DDPG-CRM reference':<22}" + "".join(f"{_num(reference, s):>10}" for s in MILESTONES) + "   (train, 20 seeds)")
    for o in outcomes:
        print(f"{o.name + ' eval':<22}" + "".join(f"{_num(o.eval_return, s):>10}" for s in MILESTONES))
        print(f"{o.name + ' train':<22}" + "".join(f"{_num(o.train_return, s):>10}" for s in MILESTONES))
    print("(the study's claim for SAC-CRM: about 8000 at 150k)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="runs/time_to_solve", help="folder of the runs (default: runs/time_to_solve)")
    parser.add_argument("--steps", type=int, default=400_000, help="step budget of each run (default: 400000)")
    parser.add_argument("--seeds", default="0,1", help="comma-separated seeds (default: 0,1)")
    parser.add_argument("--learners", default=DEFAULT_LEARNERS, help=f"comma-separated, of {', '.join(LEARNERS)} (default: {DEFAULT_LEARNERS})")
    parser.add_argument("--eval-every", type=int, default=10_000, help="steps between evaluations (default: 10000)")
    parser.add_argument("--checkpoint-every", type=int, default=None, help="steps between checkpoints (default: 5 evaluations)")
    parser.add_argument("--eval-episodes", type=int, default=5, help="episodes per evaluation (default: 5)")
    parser.add_argument("--jobs", type=int, default=1, help="runs at a time (default: 1; one per core)")
    parser.add_argument("--reference", type=Path, default=DEFAULT_REFERENCE, help="reference CSV (default: examples/reference/ddpg_crm_halfcheetah.csv)")
    parser.add_argument("--table", action="store_true", help="only print the table of the runs on disk")
    args = parser.parse_args()
    learners = [x.strip() for x in args.learners.split(",") if x.strip()]
    unknown = [x for x in learners if x not in LEARNERS]
    if unknown:
        parser.error(f"unknown learner(s) {', '.join(unknown)}; choose from {', '.join(LEARNERS)}")
    checkpoint_every = args.checkpoint_every or 5 * args.eval_every
    if min(args.steps, args.eval_every, args.eval_episodes, args.jobs) < 1 or checkpoint_every % args.eval_every:
        parser.error("--steps, --eval-every, --eval-episodes and --jobs must be positive, "
                     "--checkpoint-every a multiple of --eval-every")
    seeds = [int(s) for s in args.seeds.split(",")]
    out = Path(args.out)
    jobs = [Job(learner, seed, out) for learner in learners for seed in seeds]
    failures: list[str] = []
    interrupted = False
    if not args.table:
        failures, interrupted = run_all(jobs, args.steps, args.eval_every, checkpoint_every, args.eval_episodes, args.jobs)
    present = [j for j in jobs if (j.run_dir / "config.yaml").exists()]
    print_table([outcome(j) for j in present], reference_curve(args.reference), args.steps)
    if failures:
        print(f"failed: {', '.join(failures)}")
    return 1 if failures else (EXIT_INTERRUPTED if interrupted else 0)


if __name__ == "__main__":
    sys.exit(main())
