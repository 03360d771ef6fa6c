"""Locating files shipped with rmdsl: grammars and the benchmark task files.

In an installed wheel they live inside the package (``rmdsl/grammar``,
``rmdsl/tasks``); in a source checkout, at the repository's top level.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

_REPO = Path(__file__).resolve().parents[1]


def data_path(*parts: str) -> Path:
    """The path of a shipped file, e.g. ``data_path("tasks", "ant", "task1.rm")``.

    Raises:
        FileNotFoundError: Neither the package nor the checkout has it.
    """
    packaged = resources.files("rmdsl").joinpath(*parts)
    if packaged.is_file() or packaged.is_dir():
        return Path(str(packaged))
    repo = _REPO.joinpath(*parts)
    if repo.exists():
        return repo
    raise FileNotFoundError(f"{'/'.join(parts)} is not shipped with rmdsl (looked in the package and {_REPO})")
