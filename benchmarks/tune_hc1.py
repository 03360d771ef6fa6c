"""A small real search: SBX CrossQ-CRM on Half-Cheetah task 1, then its best settings against the defaults on fresh seeds.

Runs, each resumable (rerun the script to go on; Ctrl-C checkpoints):

1. ``rmc tune examples/tuning/hc1-crossq-crm.yaml`` — 12 trials of 100k
   steps over the learning rate, batch size and network width (TPE, the
   median pruner from 30k steps); its first trial is the recipe of
   ``examples/studies/eight-tasks.yaml`` (learning rate 1e-3, batch 200, 2x256).
2. ``rmc tune ... --confirm K --top N`` — the N best trials again on K
   fresh seeds (1..K: the search used seed 0).
3. The defaults on the same fresh seeds: ``rmc sweep`` of a study written to
   ``runs/tune/hc1-crossq-crm-defaults.yaml`` (the eight-tasks
   recipe at the same budget and evaluations).

Every run stops at its first solved evaluation (``stop_when_solved``, which
the search and ``--confirm`` set for the ``solved`` objective), so a run
costs its steps to solved, or the budget when it is not solved.

Then a table per settings and seed: the steps and wall-clock hours to
*solved* (the first evaluation in which every episode makes at least 3
round trips, benchmarks/time_to_solve.py's criterion) and the final
evaluation return. ``--table`` prints it from the runs on disk only.

Meant to run in the background, for hours on 2 cores::

    nohup nice -n 19 .venv/bin/python benchmarks/tune_hc1.py > runs/tune/hc1.log 2>&1 &
    .venv/bin/rmc tune examples/tuning/hc1-crossq-crm.yaml --status    # meanwhile, from any shell
    .venv/bin/python benchmarks/tune_hc1.py --table                     # the comparison so far
    .venv/bin/python benchmarks/tune_hc1.py --collect                   # its evidence into results/tune

The search outlives the machine it ran on through its evidence:
``--collect`` copies the Optuna storage (a consistent snapshot of
``study.db``) and every run's small files (:mod:`rmdsl.report.evidence`)
to ``results/tune``. On a machine without the search (a fresh clone), the
script first restores the storage and the trials' files from there
(``--no-restore``: start afresh), so finished trials are kept and never
drawn again; a trial that was running is resumed with its number and
values, its runs from step 0 (no checkpoints are kept), or counted settled
when its evidence already holds a solved evaluation. The confirmation's
and the defaults' runs train again on a new machine (their committed
evidence is kept until a new run gets further: it finishes, or logs
more steps unfinished). ``--collect`` refuses to replace a committed
``study.db`` holding trials the local one lacks (a search started afresh).

Exit status: that of the first step that did not finish (130: interrupted), else 0.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # run from a checkout without installing

from rmdsl.report.evidence import collect  # noqa: E402
from rmdsl.tune import load_tuning  # noqa: E402
from rmdsl.tune.layout import STORAGE_FILE, TRIALS  # noqa: E402
from rmdsl.tune.objective import Objective  # noqa: E402
from rmdsl.fileio import write_text_atomic  # noqa: E402
from rmdsl.runs.csv_log import log_dicts  # noqa: E402
from rmdsl.runs.run_dir import EVAL  # noqa: E402

TUNING = ROOT / "examples" / "tuning" / "hc1-crossq-crm.yaml"
RESULTS = ROOT / "results" / "tune"
#: examples/studies/eight-tasks.yaml's recipe for SBX CrossQ-CRM (everything else: the defaults).
DEFAULTS = {"learning_rate": 1e-3}


def _rmc(*args: str) -> int:
    env = dict(os.environ, OMP_NUM_THREADS="1",
               XLA_FLAGS=os.environ.get("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"))
    cmd = [sys.executable, "-m", "rmdsl", *args]
    print("$ rmc " + " ".join(args), file=sys.stderr, flush=True)
    return subprocess.call(cmd, env=env, cwd=ROOT)


def defaults_study(tuning, seeds: list[int]) -> Path:
    """Writes the study of the defaults on ``seeds`` (same task, budget and evaluations as the search)."""
    tuning.out.parent.mkdir(parents=True, exist_ok=True)
    fixed = tuning.fixed_settings()
    study = {
        "name": f"{tuning.name}-defaults",
        "description": "eight-tasks.yaml's SBX CrossQ-CRM recipe on the search's fresh seeds",
        "tasks": [t.config_task for t in tuning.tasks],
        "methods": [{"name": tuning.method, "set": dict(DEFAULTS)}],
        "seeds": seeds,
        "steps": tuning.steps,
        # Stopped at the first solved evaluation, as the confirmation's runs are: the table reads nothing later.
        "set": {**{k: fixed[k] for k in ("eval_every", "eval_episodes", "checkpoint_every") if k in fixed},
                "stop_when_solved": tuning.objective.stops_training},
        "out": f"{tuning.name}-defaults",
    }
    path = tuning.out.parent / f"{tuning.name}-defaults.yaml"  # beside its sweep directory, which must hold only runs
    path.write_text(yaml.safe_dump(study, sort_keys=False), encoding="utf-8")
    return path


def _defaults_dir(tuning) -> Path:
    return tuning.out.parent / f"{tuning.name}-defaults"


def _storage_file(tuning) -> Path | None:
    """The search's SQLite file when it uses the default storage (another URL's storage is not copied)."""
    file = tuning.out / STORAGE_FILE
    return file if tuning.storage == f"sqlite:///{file}" else None


def _snapshot(source: Path, dest: Path) -> None:
    """A consistent copy of an SQLite file, even while a search writes to it (SQLite's backup), replaced atomically."""
    import contextlib
    import sqlite3

    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(f".{dest.name}.tmp")
    tmp.unlink(missing_ok=True)
    with contextlib.closing(sqlite3.connect(source)) as src, contextlib.closing(sqlite3.connect(tmp)) as dst:
        src.backup(dst)
    os.replace(tmp, dest)


def _trials_in(db: Path) -> set[tuple]:
    """The trials an Optuna SQLite storage holds that have started, as (number, start time): the same in every copy.

    An enqueued trial not asked for yet has no start time; it gets one where the search asks for it.
    """
    import contextlib
    import sqlite3

    with contextlib.closing(sqlite3.connect(f"{db.resolve().as_uri()}?mode=ro", uri=True)) as c:
        return set(c.execute("select number, datetime_start from trials where datetime_start is not null").fetchall())


def collect_search(tuning, dest: Path) -> None:
    """Copies the search's storage and the small files of its runs and the defaults' runs to ``dest``.

    Raises:
        SystemExit: ``dest`` holds the storage of another search (trials this one lacks: it was started
            afresh, e.g. with ``--no-restore``), which the copy would replace.
    """
    storage = _storage_file(tuning)
    if storage is not None and storage.is_file():
        saved = dest / tuning.out.name / STORAGE_FILE
        if saved.is_file():
            lost = _trials_in(saved) - _trials_in(storage)
            if lost:
                raise SystemExit(f"tune_hc1: {saved} holds {len(lost)} trial(s) that {storage} lacks (trial "
                                 f"{min(n for n, _ in lost)} first): another search; not collected over it "
                                 "(restore it, or remove it to keep this one)")
        _snapshot(storage, saved)
    for runs in (tuning.out, _defaults_dir(tuning)):
        if runs.is_dir():
            collect(runs, dest / runs.name)


def restore_search(tuning, source: Path) -> bool:
    """On a machine without the search: its storage and runs' evidence from ``source``; whether it restored them."""
    storage = _storage_file(tuning)
    saved = source / tuning.out.name / STORAGE_FILE
    if storage is None or storage.exists() or not saved.is_file():
        return False
    # Only the trials' runs: the search reads their evaluations (a settled run is not trained again). The
    # confirmation's and the defaults' sweeps would start a run without checkpoints afresh anyway; their
    # evidence stays in source, which collect_search never overwrites with a run that got less far.
    trials = source / tuning.out.name / TRIALS
    if trials.is_dir():
        collect(trials, tuning.out / TRIALS)
    _snapshot(saved, storage)
    print(f"restored the search from {source} (its storage and its trials' small files)", file=sys.stderr)
    return True


def _row(label: str, run: Path, objective: Objective) -> str:
    rows = log_dicts(run / EVAL) if (run / EVAL).is_file() else []
    if not rows:
        return f"| {label} | {run.name} | not evaluated yet | - |"
    solved = next((r for r in rows if float(r.get("min_completions") or "nan") >= objective.completions), None)
    last = rows[-1]
    if solved is None:
        reached = f"not by {int(float(last['step'])) // 1000}k"
    else:
        hours = float(solved.get("hours") or "nan")
        reached = f"{int(float(solved['step'])) // 1000}k / {'?' if math.isnan(hours) else f'{hours:.2f} h'}"
    final = f"{float(last['mean_return']):.0f} @{int(float(last['step'])) // 1000}k"  # at the solve, where runs stop
    return f"| {label} | {run.name} | {reached} | {final} |"


def table(tuning, seeds: list[int], root: Path | None = None) -> str:
    """Steps and hours to solved, and the last return, of the confirmed trials and the defaults, per fresh seed.

    ``root`` holds their runs (default: beside the search on this machine; ``--collect`` reads the collected
    copies, which keep what earlier machines got).
    """
    root = tuning.out.parent if root is None else root
    from rmdsl.tune.optuna_study import open_search

    objective, budget = tuning.objective, tuning.steps
    task = tuning.tasks[0].label
    lines = [f"Half-Cheetah task 1, {tuning.method}, {budget // 1000}k steps; solved: every evaluation episode makes "
             f">= {objective.completions} round trips. Cells: steps / wall-clock hours trained to solved; the last "
             "evaluation's mean return.", "", "| settings | seed | solved | last return |", "| --- | --- | --- | --- |"]
    try:
        search = open_search(tuning, create=False)
    except Exception as exc:  # noqa: BLE001 - no search yet: the table says so
        return f"no search yet ({exc})\n"
    record = search.confirmed() or {}
    trials = {t.number: t for t in search.trials()}
    for number, value in record.get("ranking", []):
        t = trials[number]
        label = f"trial {number}: " + ", ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}"
                                                 for k, v in t.values.items())
        for seed in seeds:
            lines.append(_row(label, root / tuning.out.name / "confirm" / str(number) / task / f"seed{seed}", objective))
    defaults = root / _defaults_dir(tuning).name
    for seed in seeds:
        lines.append(_row("defaults (eight-tasks recipe)", defaults / task / tuning.method / f"seed{seed}", objective))
    if record.get("ranking"):
        lines += ["", "Ranked on the fresh seeds by the objective (mean steps to solved; unsolved: twice the budget): "
                  + ", ".join(f"trial {n}: {v:.0f}" for n, v in record["ranking"])]
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--workers", type=int, default=2, help="runs at a time (default: 2, one per core)")
    parser.add_argument("--confirm", type=int, default=2, help="fresh seeds per confirmed trial (default: 2)")
    parser.add_argument("--top", type=int, default=3, help="trials confirmed (default: 3)")
    parser.add_argument("--table", action="store_true", help="only print the table of the runs on disk")
    parser.add_argument("--collect", nargs="?", type=Path, const=RESULTS, default=None, metavar="DIR",
                        help=f"only copy the search's evidence to DIR (default: {RESULTS.relative_to(ROOT)})")
    parser.add_argument("--no-restore", action="store_true",
                        help="on a machine without the search, start it afresh instead of from results/tune")
    args = parser.parse_args()
    tuning = load_tuning(TUNING)
    seeds = list(range(max(tuning.seeds) + 1, max(tuning.seeds) + 1 + args.confirm))
    if args.collect is not None:
        collect_search(tuning, args.collect)
        status = subprocess.run([sys.executable, "-m", "rmdsl", "tune", str(TUNING), "--status"], cwd=ROOT,
                                capture_output=True, text=True)
        if status.returncode != 0:  # no search here: the committed summary stays as it is
            print(f"collected the runs into {args.collect}; {tuning.name}.md kept (rmc tune --status: "
                  f"{status.stderr.strip() or status.returncode})", file=sys.stderr)
            return 0
        write_text_atomic(args.collect / f"{tuning.name}.md",
                          f"<!-- python benchmarks/tune_hc1.py --collect -->\n## The search (rmc tune --status)\n\n"
                          f"```\n{status.stdout}```\n\n## The confirmation\n\n{table(tuning, seeds, args.collect)}")
        print(f"collected the search into {args.collect}", file=sys.stderr)
        return 0
    if not args.table:
        if not args.no_restore:
            restore_search(tuning, RESULTS)
        for step in (("tune", str(TUNING), "--workers", str(args.workers)),
                     ("tune", str(TUNING), "--confirm", str(args.confirm), "--top", str(args.top), "--workers", str(args.workers)),
                     ("sweep", str(defaults_study(tuning, seeds)), "--workers", str(args.workers), "--no-progress")):
            code = _rmc(*step)
            if code != 0:
                return code
        _rmc("tune", str(TUNING), "--status")
    print(table(tuning, seeds), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
