"""Checkpoint manifests: what a complete checkpoint holds, so damage shows before loading.

Every checkpoint directory ends with ``manifest.json``, which lists every other
file in it with its size and SHA-256::

    {"format": 1, "files": {"model.zip": {"size": 48213, "sha256": "9f2c..."}, ...}}

The manifest is written last, after every other file has been written and
flushed to disk, so a checkpoint whose manifest matches is exactly what the
run saved; a truncated, edited or missing file shows as a mismatch, before
any loader sees it (loaders of truncated zips and pickles fail in many
different, unhelpful ways).

Checkpoints written before manifests existed have none. They are
*unverified*: :func:`verify` reports that instead of failing, and the caller
tries to load them, treating a load failure as damage (see
:func:`rmdsl.learners.training.train`).
"""

from __future__ import annotations

import hashlib
import json
import os
import stat
from collections.abc import Iterable
from pathlib import Path

from rmdsl.errors import RmdslError
from rmdsl.fileio import write_text_atomic

MANIFEST = "manifest.json"
FORMAT = 1
#: Files every checkpoint has, whatever the learner.
REQUIRED = ("model.zip", "state.json")
_CHUNK = 1 << 20


class CheckpointDamaged(RmdslError):
    """A checkpoint that cannot be used, with every problem found in it.

    Args:
        checkpoint: The checkpoint directory.
        problems: ``(file, reason)`` pairs, e.g. ``("model.zip", "missing")``;
            ``file`` is relative to ``checkpoint``.
    """

    def __init__(self, checkpoint: Path, problems: Iterable[tuple[str, str]]) -> None:
        self.checkpoint = Path(checkpoint)
        self.problems = list(problems)
        super().__init__("; ".join(f"{self.checkpoint / f}: {why}" for f, why in self.problems))


def _digest(path: Path, sync: bool = False) -> tuple[int, str]:
    """Size and SHA-256 of a file; with ``sync`` also flushes it to disk."""
    h = hashlib.sha256()
    size = 0
    if not stat.S_ISREG(path.stat().st_mode):  # a link to /dev/zero would be hashed without end
        raise OSError(f"{path} is not a regular file")
    with path.open("rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
            size += len(chunk)
        if sync:
            # The savers (SB3, torch, pickle) do not fsync; without this a
            # crash after the directory rename could leave empty files behind
            # a manifest that describes them.
            os.fsync(f.fileno())
    return size, h.hexdigest()


def _listed_files(directory: Path) -> list[str]:
    return sorted(
        p.relative_to(directory).as_posix()
        for p in directory.rglob("*")
        if p.is_file() and not p.is_symlink() and p.name != MANIFEST
    )


def write(directory: Path) -> None:
    """Writes the manifest of every file now in ``directory`` (call it last).

    Also flushes those files to disk, so that the manifest never describes
    data that is still only in the page cache.
    """
    directory = Path(directory)
    files = {}
    for name in _listed_files(directory):
        size, sha = _digest(directory / name, sync=True)
        files[name] = {"size": size, "sha256": sha}
    write_text_atomic(directory / MANIFEST, json.dumps({"format": FORMAT, "files": files}, indent=1) + "\n")


#: A manifest lists a handful of files; a larger one is damaged.
MAX_MANIFEST_BYTES = 1 << 20


def _read(directory: Path) -> dict[str, dict]:
    """The manifest's file table; raises :class:`CheckpointDamaged` when it is unusable."""
    path = directory / MANIFEST
    try:
        st = path.stat()
        # A manifest is a small regular file; anything else (a link to /dev/zero, a FIFO) must not be read.
        if not stat.S_ISREG(st.st_mode):
            raise CheckpointDamaged(directory, [(MANIFEST, "not a regular file")])
        if st.st_size > MAX_MANIFEST_BYTES:
            raise CheckpointDamaged(directory, [(MANIFEST, f"unparseable ({st.st_size} bytes, more than a manifest can be)")])
        data = json.loads(path.read_bytes())
    except (OSError, ValueError) as exc:  # ValueError covers JSON and UTF-8 errors
        raise CheckpointDamaged(directory, [(MANIFEST, f"unparseable ({exc})")]) from None
    files = data.get("files") if isinstance(data, dict) else None
    if not isinstance(data, dict) or data.get("format") != FORMAT or not isinstance(files, dict):
        raise CheckpointDamaged(directory, [(MANIFEST, f"unparseable (not a format-{FORMAT} checkpoint manifest)")])
    for name, entry in files.items():
        if not (
            isinstance(entry, dict)
            and isinstance(entry.get("size"), int)
            and isinstance(entry.get("sha256"), str)
            # A manifest only describes its own directory.
            and not Path(name).is_absolute()
            and ".." not in Path(name).parts
        ):
            raise CheckpointDamaged(directory, [(MANIFEST, f"unparseable (bad entry for {name!r})")])
    return files


def verify(directory: Path, only: Iterable[str] | None = None) -> bool:
    """Checks a checkpoint directory against its manifest.

    Args:
        directory: The checkpoint directory.
        only: Check just these files (e.g. ``["model.zip"]`` for evaluation);
            default: every listed file and every file of :data:`REQUIRED`.

    Returns:
        ``True`` when the manifest exists and every checked file matches it;
        ``False`` for a checkpoint without a manifest (written before
        manifests existed), whose required files exist but cannot be checked.

    Raises:
        CheckpointDamaged: Naming every problem: a file ``missing``, ``not a
            regular file``, a ``size`` or ``sha256`` mismatch, a required file
            the manifest does not list, or an ``unparseable`` manifest.
    """
    directory = Path(directory)
    wanted = list(REQUIRED) if only is None else list(only)
    if not (directory / MANIFEST).exists():
        missing = [(name, "missing") for name in wanted if not (directory / name).is_file()]
        if missing:
            raise CheckpointDamaged(directory, missing)
        return False
    files = _read(directory)
    problems: list[tuple[str, str]] = []
    names = sorted(set(files) | set(wanted)) if only is None else wanted
    for name in names:
        entry = files.get(name)
        path = directory / name
        if entry is None:
            problems.append((name, "not listed in the manifest"))
        elif not path.exists():
            problems.append((name, "missing"))
        elif not path.is_file():
            problems.append((name, "not a regular file"))
        else:
            size, sha = _digest(path)
            if size != entry["size"]:
                problems.append((name, f"size mismatch ({size} bytes, the manifest says {entry['size']})"))
            elif sha != entry["sha256"]:
                problems.append((name, "checksum mismatch (the sha256 differs from the manifest's)"))
    if problems:
        raise CheckpointDamaged(directory, problems)
    return True
