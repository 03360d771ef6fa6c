"""``rmc compile``: compile task files and show or export their machines."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rmdsl.cli.argtypes import nonempty
from rmdsl.cli.loading import load_machine
from rmdsl.cli.summary import machine_lines, task_summary
from rmdsl.errors import RmdslError
from rmdsl.fileio import write_text

FORMATS = ("json", "legacy", "dot")


def register(sub) -> None:
    """Adds the ``compile`` subcommand."""
    p = sub.add_parser(
        "compile",
        help="compile task files to reward machines",
        description="Compile task files (or legacy .txt machines) and print a summary and the machine as JSON.",
    )
    p.add_argument("files", nargs="+", type=nonempty, metavar="FILE", help="task files (.rm) or legacy machines (.txt)")
    p.add_argument("--json", action="store_true", help="print only the JSON of the machine")
    p.add_argument("--summary", action="store_true", help="print only the summary")
    p.add_argument("-o", "--output", type=nonempty, metavar="OUT", help="write the machine to OUT (format from --format or the suffix)")
    p.add_argument("--format", choices=FORMATS, help="export format for -o (default: from the suffix; .txt = legacy)")
    p.set_defaults(run=run)


def export_text(machine, fmt: str) -> str:
    """The machine in an export format (legacy: propositions renamed to letters where needed, said on stderr)."""
    if fmt == "json":
        return machine.to_json() + "\n"
    if fmt == "legacy":
        from rmdsl.automaton.equivalence import rename_machine
        from rmdsl.compiler.legacy import legacy_letters, to_legacy

        rename = legacy_letters(machine.propositions)
        if rename:
            pairs = ",".join(f"{new}={old}" for old, new in rename.items())
            print(f"rmc compile: the legacy format has one-letter propositions; renamed {pairs} "
                  f"(compare with rmc check --equiv TASK FILE.txt --rename {pairs})", file=sys.stderr)
        return to_legacy(rename_machine(machine, rename))
    from rmdsl.render import to_dot

    return to_dot(machine)


#: Export format of each suffix -o understands; no suffix (e.g. /dev/stdout) means JSON.
SUFFIX_FORMATS = {".json": "json", ".txt": "legacy", ".dot": "dot", ".gv": "dot", "": "json"}


def export_format(out: Path, given: str | None) -> str:
    """The export format for ``-o out``: ``--format``, else the suffix.

    Raises:
        RmdslError: A suffix that names no export format (a diagram suffix
            such as ``.svg`` points at ``rmc render``).
    """
    if given:
        return given
    suffix = out.suffix.lower()
    if suffix in SUFFIX_FORMATS:
        return SUFFIX_FORMATS[suffix]
    if suffix in (".svg", ".png", ".pdf"):
        raise RmdslError(f"-o {out}: rmc compile exports json, legacy or dot text; draw diagrams with rmc render -o {out}")
    raise RmdslError(
        f"-o {out}: cannot tell the export format from suffix {out.suffix!r}; use .json, .txt (legacy), "
        f".dot or .gv, or pass --format {{{','.join(FORMATS)}}}"
    )


def run(args: argparse.Namespace) -> int:
    if args.output and len(args.files) != 1:
        raise RmdslError("-o/--output takes exactly one input file")
    if args.format and not args.output:
        raise RmdslError("--format applies to -o/--output; give -o FILE (or leave --format out)")
    if args.json and args.summary:
        raise RmdslError("--json prints only the JSON and --summary only the summary: give one of them")
    fmt = export_format(Path(args.output), args.format) if args.output else None
    for i, path in enumerate(args.files):
        machine, task = load_machine(path)
        if args.output:
            out = Path(args.output)
            write_text(out, export_text(machine, fmt))
            print(f"wrote {out} ({fmt})", file=sys.stderr)
        if i:
            print()
        if not args.json:
            if task is not None:
                print(task_summary(task))
            else:
                print(f"legacy machine {path}")
                print("\n".join("  " + line for line in machine_lines(machine)))
        if not args.summary and not args.output:
            if not args.json:
                print()
            print(machine.to_json())
    return 0
