"""Run directories: the resolved config, provenance, logs and atomic checkpoints.

Layout::

    RUN/config.yaml       the exact resolved configuration
    RUN/task.rm           the task file's text
    RUN/versions.yaml     Python and package versions, seed, command line
    RUN/episodes.csv      one row per finished training episode
    RUN/eval.csv          one row per periodic deterministic evaluation
    RUN/tb/               TensorBoard logs
    RUN/checkpoints/LATEST            name of the newest complete checkpoint
    RUN/checkpoints/step-000050000/   model.zip, replay_buffer.pkl, state.json

A checkpoint directory is written under a temporary name and renamed when
complete; ``LATEST`` is then replaced atomically. A run killed at any moment
therefore resumes from the last complete checkpoint.
"""

from __future__ import annotations

import csv
import io
import json
import os
import platform
import shutil
import sys
import tempfile
from importlib import metadata
from pathlib import Path
from typing import Any

import yaml

from rmdsl.errors import RmdslError
from rmdsl.fileio import write_text_atomic

CONFIG = "config.yaml"
TASK = "task.rm"
VERSIONS = "versions.yaml"
EPISODES = "episodes.csv"
EVAL = "eval.csv"
CHECKPOINTS = "checkpoints"
LATEST = "LATEST"
KEEP_CHECKPOINTS = 2


def package_versions() -> dict[str, str]:
    """Versions of the packages that affect results."""
    out = {"python": platform.python_version()}
    for name in ("rmdsl", "numpy", "torch", "stable_baselines3", "gymnasium", "mujoco", "lark"):
        try:
            out[name] = metadata.version(name.replace("_", "-"))
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


class RunDir:
    """A run directory (see the module docstring for its layout)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    @property
    def checkpoints(self) -> Path:
        return self.path / CHECKPOINTS

    def create(self, config_yaml: str, task_text: str, seed: int) -> None:
        """Creates a fresh run directory.

        Raises:
            RmdslError: The directory already holds a run (use ``--resume``).
        """
        if (self.path / CONFIG).exists():
            raise RmdslError(f"{self.path} already holds a run; use --resume {self.path} to continue it or pick another --out")
        self.path.mkdir(parents=True, exist_ok=True)
        write_text_atomic(self.path / CONFIG, config_yaml)
        write_text_atomic(self.path / TASK, task_text)
        info = {"versions": package_versions(), "seed": seed, "command": sys.argv}
        write_text_atomic(self.path / VERSIONS, yaml.safe_dump(info, sort_keys=False))

    def read_config(self) -> dict[str, Any]:
        """The stored configuration."""
        p = self.path / CONFIG
        if not p.exists():
            raise RmdslError(f"{self.path} is not a run directory (no {CONFIG})")
        return yaml.safe_load(p.read_text(encoding="utf-8")) or {}

    # -- checkpoints -----------------------------------------------------------
    def latest_checkpoint(self) -> Path | None:
        """The newest complete checkpoint, or ``None``."""
        pointer = self.checkpoints / LATEST
        if not pointer.exists():
            return None
        name = pointer.read_text(encoding="utf-8").strip()
        path = self.checkpoints / name
        return path if (path / "state.json").exists() else None

    def save_checkpoint(self, model, step: int, state: dict[str, Any], save_buffer: bool = True) -> Path:
        """Saves model (and replay buffer) atomically as the newest checkpoint."""
        self.checkpoints.mkdir(parents=True, exist_ok=True)
        name = f"step-{step:09d}"
        final = self.checkpoints / name
        tmp = Path(tempfile.mkdtemp(dir=self.checkpoints, prefix=f".{name}."))
        try:
            model.save(tmp / "model.zip")
            if save_buffer and getattr(model, "replay_buffer", None) is not None:
                model.save_replay_buffer(tmp / "replay_buffer.pkl")
            extra = getattr(model, "save_extra", None)
            if extra is not None:
                extra(tmp)
            (tmp / "state.json").write_text(json.dumps(dict(state, step=step)), encoding="utf-8")
            if final.exists():
                shutil.rmtree(final)
            os.replace(tmp, final)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        write_text_atomic(self.checkpoints / LATEST, name + "\n")
        self._prune(keep=name)
        return final

    def _prune(self, keep: str) -> None:
        done = sorted(p for p in self.checkpoints.glob("step-*") if p.is_dir())
        for p in done[:-KEEP_CHECKPOINTS]:
            if p.name != keep:
                shutil.rmtree(p, ignore_errors=True)
        for p in self.checkpoints.glob(".step-*"):  # leftovers of a killed save
            shutil.rmtree(p, ignore_errors=True)

    # -- CSV logs ----------------------------------------------------------------
    def append_row(self, name: str, row: dict[str, Any]) -> None:
        """Appends one row to a CSV log (writing the header for a new file)."""
        path = self.path / name
        new = not path.exists() or path.stat().st_size == 0
        with path.open("a", newline="", encoding="utf-8") as f:
            writer = csv.DictWriter(f, fieldnames=list(row))
            if new:
                writer.writeheader()
            writer.writerow(row)

    def truncate_log(self, name: str, max_step: int) -> int:
        """Drops rows logged after ``max_step`` (they happened after the checkpoint); returns rows kept."""
        path = self.path / name
        if not path.exists():
            return 0
        with path.open(newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
        kept = [r for r in rows if int(float(r["step"])) <= max_step]
        if len(kept) != len(rows):
            if kept:
                fieldnames = list(kept[0])
                buf = io.StringIO()
                writer = csv.DictWriter(buf, fieldnames=fieldnames)
                writer.writeheader()
                writer.writerows(kept)
                write_text_atomic(path, buf.getvalue())
            else:
                path.unlink()
        return len(kept)

    def read_rows(self, name: str) -> list[dict[str, str]]:
        """All rows of a CSV log."""
        path = self.path / name
        if not path.exists():
            return []
        with path.open(newline="", encoding="utf-8") as f:
            return list(csv.DictReader(f))
