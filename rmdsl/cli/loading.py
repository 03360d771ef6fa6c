"""Loading the machines the CLI works on: task files, registered ids or legacy files.

Nothing here needs the ``rl`` extra: a registered id (``rmdsl/Ant-Task3-v0``)
is looked up in the compiler's table of shipped tasks, not in Gymnasium's
registry.
"""

from __future__ import annotations

from pathlib import Path

from rmdsl.automaton.machine import RewardMachine
from rmdsl.compiler.shipped import resolve
from rmdsl.compiler.task import Task

LEGACY_SUFFIXES = (".txt",)


def is_legacy(path: str) -> bool:
    """Whether ``path`` is in the original code's text format (by suffix)."""
    return Path(path).suffix.lower() in LEGACY_SUFFIXES


def load_cli_task(path: str, strict: bool = True) -> Task:
    """The task of a task file or a registered id.

    Args:
        path: A task file (relative to the current folder), or a registered
            id such as ``rmdsl/Ant-Task3-v0``: the names of
            :func:`rmdsl.compiler.shipped.resolve`.
        strict: See :func:`rmdsl.compiler.task.compile_task` (ids are
            always compiled strictly: shipped tasks have no such problems).
    """
    return resolve(path, strict=strict)[0]


def load_machine(path: str) -> tuple[RewardMachine, Task | None]:
    """The machine of a task file, registered id or legacy file (and the task, if any)."""
    if is_legacy(path):
        from rmdsl.compiler.legacy import load_legacy

        return load_legacy(path), None
    task = load_cli_task(path)
    return task.machine, task


def parse_rename(text: str | None) -> dict[str, str]:
    """Parses ``c=at_b,d=at_a`` into a mapping.

    Raises:
        ValueError: Malformed pairs.
    """
    out: dict[str, str] = {}
    if not text:
        return out
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        if part.count("=") != 1:
            raise ValueError(f"bad --rename entry {part!r}: expected OLD=NEW")
        old, new = (s.strip() for s in part.split("="))
        if not old or not new:
            raise ValueError(f"bad --rename entry {part!r}: expected OLD=NEW")
        if old in out:
            raise ValueError(f"--rename names {old!r} twice")
        out[old] = new
    return out
