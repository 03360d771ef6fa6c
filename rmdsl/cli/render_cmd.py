"""``rmc render``: draw a task's reward machine with Graphviz."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rmdsl.cli.argtypes import nonempty
from rmdsl.cli.loading import load_machine
from rmdsl.errors import RmdslError


def register(sub) -> None:
    """Adds the ``render`` subcommand."""
    p = sub.add_parser(
        "render",
        help="draw a reward machine (svg, png, pdf, dot)",
        description="Draw the reward machine of a task file or legacy machine. .dot needs no Graphviz binary.",
    )
    p.add_argument("file", type=nonempty, metavar="FILE", help="task file (.rm) or legacy machine (.txt)")
    p.add_argument("-o", "--output", type=nonempty, metavar="OUT", help="output file; the suffix picks the format (default: FILE's name + .svg)")
    p.add_argument("--title", help="diagram title (default: the task name)")
    p.set_defaults(run=run)


def check_output(out: Path, flag: str = "-o") -> None:
    """Fails unless ``out``'s suffix names a format ``rmc render`` writes (before any work is done).

    ``flag`` is the option that named ``out``, for the message.

    Raises:
        RmdslError: An unknown suffix or none, listing the supported ones.
    """
    from rmdsl.render import SUPPORTED_FORMATS

    suffixes = [f".{f}" for f in SUPPORTED_FORMATS] + [".gv"]
    if out.suffix.lower() not in suffixes:
        shown = f"suffix {out.suffix!r}" if out.suffix else "no suffix"
        raise RmdslError(
            f"{flag} {out}: cannot tell the diagram format ({shown}); "
            f"name a file ending in {', '.join(suffixes)} (.gv is DOT too)"
        )


def run(args: argparse.Namespace) -> int:
    from rmdsl.render import render

    out = Path(args.output) if args.output else Path(Path(args.file).stem + ".svg")
    check_output(out)
    machine, task = load_machine(args.file)
    title = args.title
    if title is None and task is not None:
        title = f"{task.name}: {task.description}" if task.description else task.name
    written = render(machine, out, title=title)
    print(f"wrote {written}", file=sys.stderr)
    return 0
