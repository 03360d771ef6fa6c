"""``rmc tune``: hyperparameter search with Optuna (TPE, pruning), every trial an ordinary run directory.

Exit codes: 0 when the search has its trials (or ``--status``, ``--best``,
``--report`` and ``--confirm`` did their work); 1 when it stopped because
trials kept failing (each failure is listed); 2 for a bad tuning file, a
storage holding another search of the same name, or a missing extra; 130
when interrupted by Ctrl-C (every running run saved a checkpoint: the same
command resumes the search, its trials included).
"""

from __future__ import annotations

import argparse
import sys

from rmdsl.cli import EXIT_INTERRUPTED
from rmdsl.cli.argtypes import nonempty
from rmdsl.cli.backend_flags import Backend, add_backend_flags, backend_from, int_flag, require_backend
from rmdsl.errors import RmdslError

#: The most trials --confirm re-runs, and the most fresh seeds.
MAX_TOP = 1000
MAX_CONFIRM_SEEDS = 1000


def register(sub) -> None:
    """Adds the ``tune`` subcommand."""
    p = sub.add_parser(
        "tune",
        help="search hyperparameters (Optuna) over a tuning file's space",
        description=(
            "Search the settings of a tuning file's space with Optuna (TPE by default), pruning trials that are "
            "behind from their evaluations. Every trial's runs are rmc train run directories in "
            "OUT/trials/<n>/<task>/seed<k>; the study lives in OUT/study.db (or the file's storage URL). "
            "Rerunning continues the search and resumes interrupted trials; Ctrl-C checkpoints every running run."
        ),
    )
    p.add_argument("tuning", type=nonempty, help="the tuning file (YAML: tasks, method, set, space, objective, steps, trials)")
    p.add_argument("--status", action="store_true",
                   help="print each trial's state, values, last evaluation, value and pruning step, and exit")
    p.add_argument("--best", action="store_true",
                   help="write the best trial's settings as a config file for rmc train --config (to -o, else stdout)")
    p.add_argument("-o", "--output", type=nonempty, metavar="FILE", help="with --best: the config file to write")
    p.add_argument("--report", type=nonempty, metavar="DIR",
                   help="write the trials table (md, csv), best.yaml and figures (history, importances) into DIR")
    p.add_argument("--confirm", metavar="K", help="train the top trials again on K fresh seeds and rank them by that")
    p.add_argument("--top", metavar="N", help="with --confirm: how many of the best trials (default 3)")
    add_backend_flags(p, "runs at once (trials x their seeds)")
    p.add_argument("--out", type=nonempty, help="the search directory (default: the tuning file's out)")
    p.set_defaults(run=run)


def _check_flags(args: argparse.Namespace) -> None:
    if args.output is not None and not args.best:
        raise RmdslError("-o/--output applies to --best (the config file it writes)")
    if args.top is not None and args.confirm is None:
        raise RmdslError("--top applies to --confirm")
    reading = [f for f, v in (("--status", args.status), ("--best", args.best), ("--report", args.report)) if v]
    if reading and args.confirm is not None:
        raise RmdslError(f"--confirm trains runs; {', '.join(reading)} only read the search: give them separately")


def _require_training(tuning, backend: Backend) -> None:
    """A missing extra or a dead cluster is reported before anything runs: never a failure in every trial."""
    import gymnasium  # noqa: F401
    import stable_baselines3  # noqa: F401
    import torch  # noqa: F401

    if any(tuning.config(t, tuning.seeds[0], {}).backend == "sbx" for t in tuning.tasks):
        import rmdsl.learners.sbx_backend  # noqa: F401 - imports SBX and JAX (the jax extra)
    require_backend(backend)


def run(args: argparse.Namespace) -> int:
    from rmdsl.tune.tuning_file import load_tuning

    _check_flags(args)
    backend = backend_from(args)
    confirm = int_flag(args.confirm, "--confirm", 1, MAX_CONFIRM_SEEDS)
    top = int_flag(args.top, "--top", 1, MAX_TOP)
    tuning = load_tuning(args.tuning, out=args.out)
    from rmdsl.tune.optuna_study import open_search  # imports Optuna: without the tune extra, main names the pip command

    again = f"rmc tune {args.tuning}" + (f" --out {args.out}" if args.out else "")
    if args.status or args.best or args.report:
        search = open_search(tuning, create=False)
        if args.status:
            from rmdsl.tune.status import format_status

            print(format_status(tuning, search))
        if args.report:
            from rmdsl.tune.report import write_report

            written = write_report(tuning, search, args.report)
            print(f"rmc tune: report in {args.report} ({len(written)} files)", file=sys.stderr)
        if args.best:
            from rmdsl.tune.best import best_config_text

            text = best_config_text(tuning, search)
            if args.output:
                from rmdsl.fileio import write_text

                write_text(args.output, text)
                print(f"rmc tune: best settings in {args.output}; train with: rmc train {tuning.tasks[0].config_task} "
                      f"--config {args.output}", file=sys.stderr)
            else:
                sys.stdout.write(text)
        return 0

    _require_training(tuning, backend)
    if confirm is not None:
        from rmdsl.tune.confirm import format_confirmation, run_confirm

        search = open_search(tuning, create=False)
        result = run_confirm(tuning, search, confirm, top or 3, **backend.kwargs())
        if result.sweep.interrupted:
            print(f"rmc tune: confirmation interrupted; resume with: {again} --confirm {confirm}"
                  + (f" --top {top}" if top else ""), file=sys.stderr)
            return EXIT_INTERRUPTED
        if result.sweep.failed:
            for run_id, why in result.sweep.failed.items():
                print(f"  failed {run_id}: {why.splitlines()[0]}", file=sys.stderr)
            return 1
        print(format_confirmation(tuning, result))
        return 0

    from rmdsl.tune.search import run_tuning

    result = run_tuning(tuning, **backend.kwargs())
    print(f"rmc tune: {result.finished}/{tuning.trials} trials finished ({len(result.complete)} complete and "
          f"{len(result.pruned)} pruned by this run), {len(result.failed)} failed, {len(result.left)} left; "
          f"{result.seconds:.1f} s; search in {tuning.out}", file=sys.stderr)
    for number, why in result.failed.items():
        print(f"  failed trial {number}: {why.splitlines()[0]}", file=sys.stderr)
    if result.interrupted:
        print(f"  resume with: {again}", file=sys.stderr)
        return EXIT_INTERRUPTED
    if result.gave_up:
        print(f"rmc tune: error: the search stopped: {result.gave_up}", file=sys.stderr)
        return 1
    print(f"  status: {again} --status; best settings: {again} --best -o best.yaml", file=sys.stderr)
    return 0
