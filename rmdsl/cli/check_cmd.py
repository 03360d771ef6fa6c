"""``rmc check``: lint task files and legacy machines; decide equivalence."""

from __future__ import annotations

import argparse
import sys

from rmdsl.automaton.equivalence import find_difference
from rmdsl.automaton.raw import Finding
from rmdsl.cli.argtypes import nonempty
from rmdsl.cli.loading import is_legacy, load_cli_task, load_machine, parse_rename
from rmdsl.errors import RmdslError, SourceError


def register(sub) -> None:
    """Adds the ``check`` subcommand."""
    p = sub.add_parser(
        "check",
        help="lint task files; compare machines",
        description=(
            "Report problems in task files and legacy machines: nondeterministic or incomplete explicit "
            "machines, unreachable and dead states, unused propositions. Exit 1 when anything is found. "
            "With --equiv A B, decide whether two machines give the same rewards and terminations on every trace."
        ),
    )
    p.add_argument("files", nargs="*", type=nonempty, metavar="FILE", help="task files (.rm) or legacy machines (.txt)")
    p.add_argument("--equiv", nargs=2, type=nonempty, metavar=("A", "B"), help="compare the machines of A and B")
    p.add_argument(
        "--rename",
        metavar="OLD=NEW,...",
        help="rename propositions of the second machine (B) before comparing, e.g. c=at_b,d=at_a",
    )
    p.set_defaults(run=run)


def _print_finding(path: str, f: Finding) -> None:
    loc = path if f.span is None else f"{path}:{f.span.line}:{f.span.column}"
    print(f"{loc}: {f.severity}: {f.message} [{f.code}]")


def findings_for(path: str) -> list[Finding]:
    """All findings of one file."""
    if is_legacy(path):
        from rmdsl.compiler.legacy import lint_legacy

        return list(lint_legacy(path))
    task = load_cli_task(path, strict=False)
    return list(task.findings)


def run(args: argparse.Namespace) -> int:
    if not args.files and not args.equiv:
        raise RmdslError("nothing to check: give files and/or --equiv A B")
    if args.rename and not args.equiv:
        raise RmdslError("--rename renames the propositions of --equiv's second machine; give --equiv A B")
    status = 0
    for path in args.files:
        try:
            findings = findings_for(path)
        except RmdslError as exc:  # one bad file (or unknown id) does not stop the others
            print(exc.render() if isinstance(exc, SourceError) else f"{path}: error: {exc}", file=sys.stderr)
            status = 2
            continue
        for f in findings:
            _print_finding(path, f)
        if findings:
            status = max(status, 1)
        else:
            print(f"{path}: ok")
    if args.equiv:
        try:
            rename = parse_rename(args.rename)
        except ValueError as exc:
            raise RmdslError(str(exc)) from None
        a_path, b_path = args.equiv
        a, _ = load_machine(a_path)
        b, _ = load_machine(b_path)
        diff = find_difference(a, b, rename)
        if diff is None:
            print(f"equivalent: {a_path} and {b_path} give the same rewards and terminations on every trace")
        else:
            print(f"not equivalent: {a_path} and {b_path}")
            print(diff.describe((a_path, b_path)))
            status = max(status, 1)
    return status
