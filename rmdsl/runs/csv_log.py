"""A run's CSV logs as their readers see them: whole rows only, never a half-written one.

``rmc train`` appends to ``episodes.csv`` and ``eval.csv`` a whole row at a
time, each ending with a newline, while a report, ``rmc sweep --status`` or a
resume may read them. A log whose last byte is not a newline is being
appended to, or its writer died mid-row; every reader here leaves that last
row out, so a cut value (``12.`` of ``12.5``) is never read as a number.
"""

from __future__ import annotations

import csv
import io
import os
import stat
from collections.abc import Iterable, Iterator
from pathlib import Path

from rmdsl.errors import RmdslError


def check_log(path: Path) -> bool:
    """Whether a CSV log exists; refuses one that is not a regular file (it could block or never end).

    Raises:
        RmdslError: It exists and is not a regular file (naming it).
    """
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        return False
    except OSError as exc:
        raise RmdslError(f"cannot read {path}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(mode):
        raise RmdslError(f"{path} is not a regular file (a run's logs are plain CSV files); remove or replace it")
    return True


def log_records(path: Path, errors: str = "strict") -> Iterator[list[str]]:
    """The records of a CSV log, header first, streamed, without a half-written last row.

    The header is given even without its newline (a reader then misses its
    columns); blank lines come as empty records, as :func:`csv.reader` reads
    them.

    Args:
        path: The log, a regular file (see :func:`check_log`).
        errors: What to do with bytes that are not UTF-8 (``errors`` of :func:`open`).

    Raises:
        OSError: The file cannot be read.
        ValueError: It is not UTF-8 (with ``errors="strict"``).
        csv.Error: It is not CSV.
    """
    yield from csv.reader(_whole_lines(path, errors))


def log_dicts(path: Path, errors: str = "strict") -> list[dict[str, str]]:
    """The rows of a CSV log as :class:`csv.DictReader` reads them, without a half-written last row.

    Raises:
        As :func:`log_records`.
    """
    return list(csv.DictReader(_whole_lines(path, errors)))


def last_row(path: Path, max_bytes: int = 65_536) -> dict[str, str] | None:
    """The newest whole row of a CSV log, reading its header and its end only (``None``: none, or not a regular file)."""
    try:
        if not stat.S_ISREG(Path(path).stat().st_mode):
            return None
        with open(path, "rb") as f:
            header = f.readline()
            f.seek(0, os.SEEK_END)
            size = f.tell()
            start = max(len(header), size - max_bytes)
            f.seek(start)
            tail = f.read()
    except OSError:
        return None
    if not header.endswith(b"\n"):
        return None
    if start > len(header):  # read from the middle of the file: the first piece may be the end of a cut row
        tail = tail.partition(b"\n")[2]
    lines = io.StringIO((header + tail).decode("utf-8", errors="replace"), newline="")
    rows = list(csv.DictReader(_whole(lines, finished=tail.endswith(b"\n"))))
    return rows[-1] if rows else None


def ends_mid_row(path: Path) -> bool:
    """Whether a log's last byte is not a newline: its last row is half-written (an empty log is not)."""
    with path.open("rb") as f:
        if f.seek(0, os.SEEK_END) == 0:
            return False
        f.seek(-1, os.SEEK_END)
        return f.read(1) != b"\n"


def _whole_lines(path: Path, errors: str) -> Iterator[str]:
    """The lines of a log, without a half-written last one."""
    finished = not ends_mid_row(path)  # looked at first: a row appended meanwhile is one more whole row
    with path.open(newline="", encoding="utf-8", errors=errors) as f:
        yield from _whole(f, finished)


def _whole(lines: Iterable[str], finished: bool) -> Iterator[str]:
    """``lines``: the first (the header) always, the last one only if ``finished`` (the text ended with a newline)."""
    lines = iter(lines)
    pending = next(lines, None)
    if pending is None:
        return
    yield pending
    pending = None
    for line in lines:
        if pending is not None:
            yield pending
        pending = line
    if pending is not None and finished:
        yield pending
