"""The ``rmc`` command line: compile, check and render task files; run, train and evaluate agents.

Exit codes (every subcommand):

* 0: success (also ``--help``, ``--version`` and a closed output pipe, as
  with ``rmc compile ... | head``);
* 1: ``rmc check`` findings, machines that differ (``--equiv``), a
  sweep in which some runs failed (``rmc sweep``; the others finished), or
  a search that stopped because its trials kept failing (``rmc tune``);
* 2: errors in the input or the usage: task and config files, flag and
  ``--set`` values (each validated at the boundary, the message naming the
  valid range), output paths that cannot be written, a missing extra, a
  training run that diverged;
* 3: an internal error, i.e. a bug in rmdsl (``RMDSL_DEBUG=1`` re-raises it
  with its traceback);
* 130: interrupted by Ctrl-C (``rmc train`` saves a checkpoint first).

User mistakes print ``file:line:col: error: ...`` with the offending line (or
``rmc: error: ...``), never a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from rmdsl.cli.preload import libraries_for, preload_libraries
from rmdsl.errors import RmdslError, SourceError
from rmdsl.extras import missing_extra

EXIT_OK, EXIT_FINDINGS, EXIT_ERROR, EXIT_INTERNAL = 0, 1, 2, 3
#: 128 + SIGINT, as shells report a Ctrl-C'd command.
EXIT_INTERRUPTED = 130


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand registered."""
    from rmdsl.cli import (check_cmd, compile_cmd, env_cmd, eval_cmd, render_cmd, report_cmd, skills_cmd, solve_cmd,
                           sweep_cmd, train_cmd, tune_cmd)

    parser = argparse.ArgumentParser(
        prog="rmc",
        description="Compile LTL-like task files into reward machines, check and draw them, and train agents that exploit them.",
    )
    from rmdsl import __version__

    parser.add_argument("--version", action="version", version=f"rmc {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module in (compile_cmd, check_cmd, render_cmd, env_cmd, train_cmd, eval_cmd, skills_cmd, solve_cmd, sweep_cmd,
                   tune_cmd, report_cmd):
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Runs ``rmc`` with ``argv`` (default: the process arguments); returns the exit code."""
    try:
        # Building the parser imports the subcommands: a Ctrl-C there is an interruption too, not a traceback.
        parser = build_parser()
        args = parser.parse_args(argv)
    except KeyboardInterrupt:
        print("rmc: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    try:
        # Torch, MuJoCo & co. with Ctrl-C deferred: one inside their C extensions' imports comes out garbled.
        preload_libraries(libraries_for(args.command, getattr(args, "backend", None), bool(getattr(args, "video", None))))
        code = int(args.run(args) or 0)
        sys.stdout.flush()  # a full disk behind `> file` must fail here, not silently at exit
        return code
    except RmdslError as exc:
        # SourceErrors render as `file:line:col: error: ...` with a caret.
        print(exc.render() if isinstance(exc, SourceError) else f"rmc: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("rmc: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # e.g. `rmc compile ... | head`
        _silence_stdout()
        return EXIT_OK
    except ModuleNotFoundError as exc:
        message = missing_extra(exc)
        if message is None:
            return _internal_error(exc)
        print(f"rmc {args.command}: error: {message}", file=sys.stderr)
        return EXIT_ERROR
    except OSError as exc:  # the file system or a stream failed us (ENOSPC, EIO, ...)
        # Without a file name it came from writing standard output (a full disk behind `>`).
        where = exc.filename if exc.filename else "cannot write the output"
        print(f"rmc: error: {where}: {exc.strerror or exc}", file=sys.stderr)
        _silence_stdout()
        return EXIT_ERROR
    except Exception as exc:  # a bug in rmdsl, not a user mistake
        return _internal_error(exc)


def _internal_error(exc: BaseException) -> int:
    if os.environ.get("RMDSL_DEBUG"):
        raise exc
    print(f"rmc: internal error: {type(exc).__name__}: {exc}", file=sys.stderr)
    print("  this is a bug in rmdsl; rerun with RMDSL_DEBUG=1 for the traceback and report it", file=sys.stderr)
    return EXIT_INTERNAL


def _silence_stdout() -> None:
    # The interpreter flushes stdout once more at exit; with the stream broken
    # that would print "Exception ignored ..." after our message.
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
