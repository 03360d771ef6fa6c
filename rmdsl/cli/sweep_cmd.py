"""``rmc sweep``: make every run of a study (tasks × methods × seeds), locally or on a Ray cluster.

Exit codes: 0 when every run is finished; 1 when some runs failed (each is
listed with the tail of its log; the others were made); 2 for a bad study
file, existing runs made with other settings, or a missing extra; 130 when
interrupted by Ctrl-C (every running run saved a checkpoint: run the same
command again to resume).
"""

from __future__ import annotations

import argparse
import sys

from rmdsl.cli import EXIT_INTERRUPTED
from rmdsl.cli.argtypes import nonempty
from rmdsl.cli.backend_flags import add_backend_flags, backend_from, int_flag, require_backend
from rmdsl.errors import RmdslError


def register(sub) -> None:
    """Adds the ``sweep`` subcommand."""
    p = sub.add_parser(
        "sweep",
        help="make every run of a study (tasks x methods x seeds)",
        description=(
            "Train every run of a study file: OUT/<task>/<method>/seed<k>, each an ordinary rmc train run. "
            "Finished runs are skipped, interrupted ones resumed from their checkpoint; a run made with other "
            "settings than the study's is an error. Ctrl-C checkpoints every running run and stops."
        ),
    )
    p.add_argument("study", type=nonempty, help="the study file (YAML: tasks, methods, seeds, steps, set, out)")
    p.add_argument("--status", action="store_true",
                   help="print each run's state, steps, last return and steps/s, and exit (works while a sweep runs)")
    add_backend_flags(p)
    p.add_argument("--retries", help="attempts after a crash, per run (default: the study's retries, else 2)")
    p.add_argument("--out", type=nonempty, help="the sweep directory (default: the study's out)")
    p.add_argument("--only", type=nonempty, action="append", metavar="PATTERN",
                   help="make only the runs whose id (TASK/METHOD/seedK) matches this shell pattern, "
                        "e.g. '*/sbx-crossq-crm/seed0' (repeatable; --status still shows every run)")
    p.add_argument("--no-progress", action="store_true", help="no live progress bar (plain lines)")
    p.set_defaults(run=run)


def _selected(study, patterns: list[str]):
    """The study restricted to the runs whose id matches one of ``patterns``.

    Raises:
        RmdslError: A pattern matches no run.
    """
    import dataclasses
    from fnmatch import fnmatchcase

    for pattern in patterns:
        if not any(fnmatchcase(r.id, pattern) for r in study.runs):
            examples = ", ".join(r.id for r in study.runs[:3])
            raise RmdslError(f"--only {pattern!r} matches no run of {study.path} (run ids look like {examples})")
    runs = tuple(r for r in study.runs if any(fnmatchcase(r.id, p) for p in patterns))
    return dataclasses.replace(study, runs=runs)


def run(args: argparse.Namespace) -> int:
    from rmdsl.sweep.study import MAX_RETRIES, load_study

    backend = backend_from(args)
    retries = int_flag(args.retries, "--retries", 0, MAX_RETRIES)
    study = load_study(args.study, out=args.out)
    if args.status:
        from rmdsl.sweep.status import format_table, sweep_status

        print(format_table(sweep_status(study)))
        return 0
    # A missing extra is reported before anything runs: never a crash retried in every run.
    import gymnasium  # noqa: F401
    import stable_baselines3  # noqa: F401
    import torch  # noqa: F401

    if any(r.config.backend == "sbx" for r in study.runs):
        import rmdsl.learners.sbx_backend  # noqa: F401 - imports SBX and JAX (the jax extra)
    require_backend(backend)
    if args.only:
        study = _selected(study, args.only)
    from rmdsl.sweep.runner import run_sweep

    live = False if args.no_progress else None
    result = run_sweep(study, **backend.kwargs(), retries=retries, live=live)
    total = len(study.runs)  # of the runs selected by --only, if given
    finished = len(result.done) + len(result.skipped)
    print(f"rmc sweep: {finished}/{total} runs finished ({len(result.done)} by this sweep), {len(result.failed)} failed, "
          f"{len(result.pending)} left; {result.seconds:.1f} s; runs in {study.out}", file=sys.stderr)
    for run_id, why in result.failed.items():
        print(f"  failed {run_id}: {why.splitlines()[0]} (log: {study.out}/.sweep/logs/{run_id}.log)", file=sys.stderr)
    if result.interrupted:
        print(f"  resume with: rmc sweep {args.study}" + (f" --out {args.out}" if args.out else ""), file=sys.stderr)
        return EXIT_INTERRUPTED
    return 1 if result.failed else 0
