"""Run directories: the resolved config, provenance, logs and atomic checkpoints.

Layout::

    RUN/config.yaml       the exact resolved configuration
    RUN/task.rm           the task file's text
    RUN/versions.yaml     Python and package versions, seed, command line
    RUN/episodes.csv      one row per training episode (see below)
    RUN/eval.csv          one row per periodic deterministic evaluation
    RUN/solved.json       written when stop_when_solved ended training: the solved evaluation's step
    RUN/tb/               TensorBoard logs
    RUN/checkpoints/LATEST            name of the newest complete checkpoint
    RUN/checkpoints/step-000050000/   model.zip, replay_buffer.pkl, state.json, manifest.json
    RUN/checkpoints/damaged-step-.../ checkpoints that resume found damaged, set aside
    RUN/models/step-000050000.zip     with keep_models: every checkpoint's model, kept when checkpoints go
    RUN/.writer.lock      held by whoever trains the run (one writer at a time)

Only the newest :data:`KEEP_CHECKPOINTS` checkpoints are kept (their replay
buffers are large); with ``keep_models`` each checkpoint's model (a few MB)
is also kept under ``models/``, so that an earlier policy (a learner that
solved a task and lost it again) can still be evaluated or used
(:meth:`RunDir.models_to_try`).

A checkpoint directory is written under a temporary name, closed by its
manifest (sizes and SHA-256 of its files, see
:mod:`rmdsl.runs.checkpoint_manifest`) and renamed when complete;
``LATEST`` is then replaced atomically. A run killed at any moment therefore
resumes from the last complete checkpoint, and one damaged afterwards (a
truncated copy, a full disk) is detected before it is loaded. ``LATEST`` is
a convenience for people and tools: resume scans the ``step-*`` directories
themselves.

``episodes.csv`` has one row per finished episode and, at each resume, one
row per episode that was in progress at the checkpoint resumed from: the
environment restarts there, so that episode was cut short. Such rows have
``interrupted`` = 1, ``terminated`` = 0 and the episode's return, length and
visits up to the checkpoint; their ``step`` is the checkpoint's step. Every
environment step thus belongs to exactly one row, with no gap and no repeat
across resumes.
"""

from __future__ import annotations

import csv
import io
import json
import os
import platform
import re
import secrets
import shutil
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import yaml

from rmdsl.errors import RmdslError
from rmdsl.fileio import read_text_file, write_text_atomic
from rmdsl.runs import bounded_yaml, checkpoint_manifest
from rmdsl.runs.checkpoint_manifest import CheckpointDamaged
from rmdsl.runs.csv_log import check_log, ends_mid_row, last_row, log_dicts

CONFIG = "config.yaml"
TASK = "task.rm"
VERSIONS = "versions.yaml"
EPISODES = "episodes.csv"
EVAL = "eval.csv"
CHECKPOINTS = "checkpoints"
#: With ``keep_models``: a copy (hard link) of every checkpoint's model, ``step-<9 digits>.zip``.
MODELS = "models"
FINAL_MODEL = "final_model.zip"
#: Written when ``stop_when_solved`` ended training (evidence: a copy of the run without models still says it).
SOLVED = "solved.json"
LATEST = "LATEST"
STATE = "state.json"
DAMAGED_PREFIX = "damaged-"
#: The lock of the one process that may write a run (rmc train, a sweep's worker).
WRITER_LOCK = ".writer.lock"
KEEP_CHECKPOINTS = 2
_CHECKPOINT_NAME = re.compile(r"step-(\d+)")
_KEPT_MODEL_NAME = re.compile(r"step-(\d+)\.zip")
#: Values of columns added after a log was started, for its older rows (rows
#: written before ``interrupted`` existed were all finished episodes).
COLUMN_DEFAULTS = {"interrupted": "0"}
#: The most bytes of a run's small files read (config.yaml, task.rm, state.json, LATEST).
MAX_SMALL_FILE = 4 << 20


def read_small(path: Path, kind: str) -> str:
    """A run's small text file, read only if it is a regular file and at most :data:`MAX_SMALL_FILE` bytes.

    A run directory's files may be damaged or replaced by anything (a link to
    ``/dev/zero`` or ``/dev/urandom``, a FIFO): those must be refused at
    once, never read without end or waited on.

    Raises:
        RmdslError: Naming the path and what it is.
    """
    return read_text_file(path, MAX_SMALL_FILE, kind)


def package_versions() -> dict[str, str]:
    """Versions of the packages that affect results."""
    out = {"python": platform.python_version()}
    learners = ("sb3_contrib", "sbx_rl", "jax", "jaxlib", "flax", "optax")  # TQC/CrossQ; the sbx backend
    for name in ("rmdsl", "numpy", "torch", "stable_baselines3", "gymnasium", "mujoco", "lark", *learners):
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
        if self.path.is_dir() and any(p.name != WRITER_LOCK for p in self.path.iterdir()):
            # Not a run, yet not empty: writing task.rm, logs and models here would overwrite someone's files.
            raise RmdslError(f"{self.path} is a folder with other files in it, not a run; pick an empty or new --out")
        self.path.mkdir(parents=True, exist_ok=True)
        write_text_atomic(self.path / CONFIG, config_yaml)
        write_text_atomic(self.path / TASK, task_text)
        info = {"versions": package_versions(), "seed": seed, "command": sys.argv}
        write_text_atomic(self.path / VERSIONS, yaml.safe_dump(info, sort_keys=False))

    def writer_lock(self):
        """A context manager holding the run's writer lock (:mod:`rmdsl.locks`): one trainer per run.

        Raises:
            RmdslError: Another process trains the run (naming it).
        """
        from rmdsl.locks import exclusive_lock

        return exclusive_lock(self.path / WRITER_LOCK, lambda holder: (
            f"{self.path} is being trained by {holder}; wait for it to finish or stop it (Ctrl-C saves a checkpoint) "
            "before resuming it"))

    @contextmanager
    def writing(self) -> Iterator[None]:
        """Makes the run's folder and holds its writer lock while a trainer writes it.

        If training fails before the run exists (no ``config.yaml``), the
        folder is left as it was: no lock file in it, and no folder if this
        made it.

        Raises:
            RmdslError: Another process trains the run (naming it).
        """
        made = not self.path.exists()
        self.path.mkdir(parents=True, exist_ok=True)
        try:
            with self.writer_lock():
                yield
        except BaseException:
            if not (self.path / CONFIG).exists():
                (self.path / WRITER_LOCK).unlink(missing_ok=True)
                if made and not any(self.path.iterdir()):
                    self.path.rmdir()
            raise

    def extend(self, config_yaml: str, total_steps: int, stored_steps: int | None = None) -> None:
        """Records that a resumed run now trains to ``total_steps``, more than it was started for.

        ``config.yaml`` is rewritten with the new budget (so reports, sweeps
        and status see the target the run now has), and a final model made
        for the shorter budget stops being final: ``rmc eval`` then uses the
        newest checkpoint, which holds the same model at that step (every run
        checkpoints before it writes its final model) until the longer run
        ends. Nothing is lost.

        Args:
            config_yaml: The run's configuration with the new budget.
            total_steps: The new budget.
            stored_steps: The budget stored now, when the caller has read it
                (else ``config.yaml`` is read for it).
        """
        if stored_steps is None:
            stored_steps = int(self.read_config().get("total_steps", 0))
        if total_steps <= stored_steps:
            return
        write_text_atomic(self.path / CONFIG, config_yaml)
        (self.path / FINAL_MODEL).unlink(missing_ok=True)

    def set_stop_when_solved(self, config_yaml: str, on: bool) -> None:
        """Records that a resumed run now has ``stop_when_solved`` ``on`` (it had the other value).

        ``config.yaml`` is rewritten with it, so sweeps, reports and later
        resumes see what the run does now. Turned off, a run that it had
        stopped is no longer solved-and-done (:data:`SOLVED` goes), and its
        final model, written before the budget, stops being final, as in
        :meth:`extend`: the run trains on from the checkpoint at the same step.

        Args:
            config_yaml: The run's configuration with the new value.
            on: The new value.
        """
        if not on:  # first: a kill before the config's rewrite leaves a run that the setting still ends
            self.forget_solved()
            (self.path / FINAL_MODEL).unlink(missing_ok=True)
        write_text_atomic(self.path / CONFIG, config_yaml)

    def record_config(self, config_yaml: str) -> None:
        """Rewrites ``config.yaml`` with a resumed run's new value of a setting that changes nothing it learned."""
        write_text_atomic(self.path / CONFIG, config_yaml)

    def forget_solved(self) -> None:
        """Removes :data:`SOLVED`: the run is no longer one that ``stop_when_solved`` ended."""
        (self.path / SOLVED).unlink(missing_ok=True)

    def mark_solved(self, step: int) -> None:
        """Records that ``stop_when_solved`` ended training, at the solved evaluation of ``step`` (:data:`SOLVED`)."""
        write_text_atomic(self.path / SOLVED, json.dumps({"step": int(step)}) + "\n")

    def solved_step(self) -> int | None:
        """The step :meth:`mark_solved` recorded (``None``: training was not ended by ``stop_when_solved``)."""
        try:
            step = json.loads((self.path / SOLVED).read_text(encoding="utf-8"))["step"]
        except (OSError, ValueError, KeyError, TypeError):
            return None
        return step if isinstance(step, int) and not isinstance(step, bool) else None

    def read_config(self) -> dict[str, Any]:
        """The stored configuration."""
        p = self.path / CONFIG
        if not p.exists() and not p.is_symlink():
            raise RmdslError(f"{self.path} is not a run directory (no {CONFIG})")
        try:
            data = bounded_yaml.safe_load(read_small(p, "run config"))
        except (OSError, ValueError, yaml.YAMLError) as exc:  # ValueError: bad UTF-8
            raise RmdslError(f"{p}: unparseable ({exc})") from None
        if data is None:
            return {}
        if not isinstance(data, dict):
            raise RmdslError(f"{p}: unparseable (not a mapping of settings)")
        return data

    def read_task(self):
        """The run's task, compiled from ``RUN/task.rm`` (the text saved when the run started).

        A run is self-contained: it does not depend on its task file still
        existing, being unchanged or being reachable from the current folder.
        Runs written before ``task.rm`` was stored (none known) fall back to
        the configuration's ``task``.

        Raises:
            RmdslError: ``task.rm`` cannot be read.
            SourceError: ``task.rm`` does not compile.
        """
        from rmdsl.compiler.task import parse_and_compile
        from rmdsl.compiler.shipped import resolve_task

        p = self.path / TASK
        if not p.exists():
            task = self.read_config().get("task")
            if not isinstance(task, str) or not task:
                raise RmdslError(f"{self.path} has no {TASK} and its {CONFIG} names no task")
            return resolve_task(task)
        try:
            text = read_small(p, "stored task file")
        except (OSError, ValueError) as exc:  # ValueError: bad UTF-8
            raise RmdslError(f"{p}: cannot read the run's task ({exc})") from None
        return parse_and_compile(text, filename=str(p))

    # -- checkpoints -----------------------------------------------------------
    def checkpoint_dirs(self) -> list[Path]:
        """Every checkpoint directory (complete or not, unverified), newest first."""
        if not self.checkpoints.is_dir():
            return []
        found = []
        for p in self.checkpoints.iterdir():
            m = _CHECKPOINT_NAME.fullmatch(p.name)
            if m and p.is_dir():
                found.append((int(m.group(1)), p))
        return [p for _, p in sorted(found, reverse=True)]

    def latest_checkpoint(self) -> Path | None:
        """The newest complete checkpoint, or ``None``; not verified (resume does that).

        ``LATEST`` names it; when ``LATEST`` is missing, empty or names no
        complete checkpoint, the newest directory with a manifest (or, for
        checkpoints older than manifests, a ``state.json``) is returned.
        """
        def complete(p: Path) -> bool:
            return (p / checkpoint_manifest.MANIFEST).is_file() or (p / STATE).is_file()

        try:
            name = read_small(self.checkpoints / LATEST, "checkpoint pointer").strip()
        except (OSError, ValueError, RmdslError):
            name = ""  # a missing or damaged pointer: the checkpoints themselves are scanned
        if _CHECKPOINT_NAME.fullmatch(name) and complete(self.checkpoints / name):
            return self.checkpoints / name
        return next((p for p in self.checkpoint_dirs() if complete(p)), None)

    def read_state(self, ckpt: Path) -> dict[str, Any]:
        """A checkpoint's ``state.json``, checked for the fields resume uses.

        Returns:
            ``{"step": int, "episodes": int, "in_progress": [episode, ...],
            "hours": float}`` (``in_progress``: the episodes running at the
            checkpoint, as :meth:`EpisodeTracker.in_progress` gives them;
            ``hours``: wall-clock hours trained up to the checkpoint, over
            every process that trained the run; empty and 0 for checkpoints
            older than those fields).

        Raises:
            CheckpointDamaged: The file is missing, unparseable, lacks a field,
                or its step is not the one in the directory's name.
        """
        def damaged(why: str) -> CheckpointDamaged:
            return CheckpointDamaged(ckpt, [(STATE, why)])

        try:
            if not (ckpt / STATE).exists():
                raise FileNotFoundError
            state = json.loads(read_small(ckpt / STATE, "checkpoint state"))
        except FileNotFoundError:
            raise damaged("missing") from None
        except RmdslError as exc:  # not a regular file, too large, not UTF-8
            raise damaged(f"unreadable ({exc})") from None
        except (OSError, ValueError) as exc:  # ValueError covers JSON and UTF-8 errors
            raise damaged(f"unparseable ({exc})") from None
        if not isinstance(state, dict):
            raise damaged("unparseable (not a JSON object)")
        for key in ("step", "episodes"):
            value = state.get(key, 0 if key == "episodes" else None)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise damaged(f"unparseable ({key!r} is {value!r}, not a count)")
        in_progress = state.get("in_progress", [])
        if not isinstance(in_progress, list) or not all(_is_episode(e) for e in in_progress):
            raise damaged("unparseable (bad 'in_progress' entry)")
        m = _CHECKPOINT_NAME.fullmatch(ckpt.name)
        if m and int(m.group(1)) != state["step"]:
            raise damaged(f"says step {state['step']}, the directory name says {int(m.group(1))}")
        hours = state.get("hours", 0.0)
        if not isinstance(hours, (int, float)) or isinstance(hours, bool) or not 0 <= hours < float("inf"):
            raise damaged(f"unparseable ('hours' is {hours!r}, not a duration)")
        return {"step": state["step"], "episodes": state.get("episodes", 0), "in_progress": in_progress,
                "hours": float(hours)}

    def set_aside(self, ckpt: Path) -> Path:
        """Renames a damaged checkpoint to ``damaged-<name>`` (kept for inspection, out of resume's way)."""
        target = self.checkpoints / f"{DAMAGED_PREFIX}{ckpt.name}"
        k = 1
        while target.exists():
            k += 1
            target = self.checkpoints / f"{DAMAGED_PREFIX}{ckpt.name}.{k}"
        os.replace(ckpt, target)
        return target

    def point_latest(self, ckpt: Path) -> None:
        """Makes ``LATEST`` name ``ckpt`` (resume repairs a missing, garbled or stale pointer)."""
        pointer = self.checkpoints / LATEST
        try:
            if read_small(pointer, "checkpoint pointer").strip() == ckpt.name:
                return
        except (OSError, ValueError, RmdslError):
            pass
        write_text_atomic(pointer, ckpt.name + "\n")

    def save_checkpoint(self, model, step: int, state: dict[str, Any], save_buffer: bool = True,
                        keep_model: bool = False) -> Path:
        """Saves model (and replay buffer) atomically as the newest checkpoint.

        With ``keep_model`` the checkpoint's model is also kept under
        :data:`MODELS` (``keep_models``), after the checkpoint is complete.
        """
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
            (tmp / STATE).write_text(json.dumps(dict(state, step=step)), encoding="utf-8")
            # Last: a manifest vouches for a checkpoint whose files are all there.
            checkpoint_manifest.write(tmp)
            if final.exists():
                shutil.rmtree(final)
            os.replace(tmp, final)
            _fsync_directory(self.checkpoints)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        write_text_atomic(self.checkpoints / LATEST, name + "\n")
        if keep_model:
            self.keep_model(final)
        self._prune(keep=name)
        return final

    def keep_model(self, ckpt: Path) -> None:
        """Keeps the model of the checkpoint ``ckpt`` under :data:`MODELS` (``keep_models``).

        Resume keeps the checkpoint it starts from too: a kill between a
        checkpoint and this call leaves it unkept.

        Raises:
            RmdslError: ``models`` is a file or a symbolic link, not the run's folder.
        """
        step = int(_CHECKPOINT_NAME.fullmatch(ckpt.name).group(1))
        model_zip = ckpt / "model.zip"
        models = self.path / MODELS
        if models.is_symlink() or (models.exists() and not models.is_dir()):
            raise RmdslError(f"{models} is not a folder of this run's models; move it away to keep models")
        models.mkdir(exist_ok=True)
        tmp = models / f".step-{step:09d}.{secrets.token_hex(6)}.zip"
        try:
            try:
                os.link(model_zip, tmp)  # the checkpoint's file is never rewritten, only removed: a link is a copy
            except OSError:  # a file system without hard links
                shutil.copyfile(model_zip, tmp)
            os.replace(tmp, models / f"step-{step:09d}.zip")
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise

    def kept_models(self) -> dict[int, Path]:
        """The models ``keep_models`` kept, by step (oldest first)."""
        models = self.path / MODELS
        if not models.is_dir():
            return {}
        found = {}
        for p in models.iterdir():
            m = _KEPT_MODEL_NAME.fullmatch(p.name)
            if m and p.is_file():
                found[int(m.group(1))] = p
        return dict(sorted(found.items()))

    def models_to_try(self, step: int | None = None) -> list[Path]:
        """The model files that hold the run's policy, best first, unverified (:meth:`verify_model`).

        Args:
            step: ``None``: the final model, then each checkpoint's, newest
                first. A step: the checkpoint's model of that step (it has a
                manifest), then the one kept at that step.

        Raises:
            RmdslError: No model at all, or none at ``step`` (naming the steps there are).
        """
        checkpoints = {int(_CHECKPOINT_NAME.fullmatch(c.name).group(1)): c / "model.zip" for c in self.checkpoint_dirs()}
        if step is None:
            final = self.path / FINAL_MODEL
            found = ([final] if final.is_file() else []) + list(checkpoints.values())
            if not found:
                raise RmdslError(f"{self.path} has no final model and no checkpoint")
            return found
        found = [p for p in (checkpoints.get(step), self.kept_models().get(step)) if p is not None]  # verified first
        if not found:
            steps = sorted(set(self.kept_models()) | set(checkpoints))
            there = ", ".join(str(s) for s in steps) if steps else "none"
            hint = "" if self.kept_models() else " (keep_models: true keeps every checkpoint's model)"
            raise RmdslError(f"{self.path} has no model at step {step}; models at steps: {there}{hint}")
        return found

    def verify_model(self, path: Path) -> None:
        """Checks a checkpoint's model against its manifest; a final or kept model is checked by loading it.

        Raises:
            CheckpointDamaged: The checkpoint's model does not match its manifest.
        """
        if path.parent.parent == self.checkpoints:
            checkpoint_manifest.verify(path.parent, only=[path.name])

    def save_final(self, model) -> Path:
        """Saves the trained model as ``final_model.zip``, atomically like the checkpoints.

        ``rmc eval`` prefers this file; a kill while it is written leaves the
        previous one (or none) and the checkpoints, never half a zip.
        """
        final = self.path / FINAL_MODEL
        tmp = self.path / f".{FINAL_MODEL}.{secrets.token_hex(6)}.zip"
        try:
            model.save(tmp)
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())
            os.replace(tmp, final)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        return final

    def _prune(self, keep: str) -> None:
        for p in self.checkpoint_dirs()[KEEP_CHECKPOINTS:]:
            if p.name != keep:
                shutil.rmtree(p, ignore_errors=True)
        for p in self.checkpoints.glob(".step-*"):  # leftovers of a killed save
            shutil.rmtree(p, ignore_errors=True)
        if (self.path / MODELS).is_dir():
            for p in (self.path / MODELS).glob(".step-*.zip"):  # of a killed keep_model
                p.unlink(missing_ok=True)

    # -- CSV logs ----------------------------------------------------------------
    def append_row(self, name: str, row: dict[str, Any]) -> None:
        """Appends one row to a CSV log (writing the header for a new file).

        The row is written in the file's own column order. A row with a
        column the file lacks (a log started by an older rmdsl) first
        rewrites the file with that column added, older rows getting
        :data:`COLUMN_DEFAULTS`' value (or an empty one).
        """
        path = self.path / name
        header = self._header(path)
        if header is not None and not set(row) <= set(header):
            header = header + [k for k in row if k not in header]
            self._rewrite(path, header, self._read_complete(path))
        with path.open("a", newline="", encoding="utf-8") as f:
            writer = csv.DictWriter(f, fieldnames=header or list(row), restval="")
            if header is None:
                writer.writeheader()
            writer.writerow(row)

    def truncate_log(self, name: str, max_step: int, max_episode: int | None = None) -> int:
        """Drops the rows of work that resuming from a checkpoint redoes.

        Those are the rows logged after the checkpoint's step ``max_step``,
        with ``max_episode`` also those numbered after the checkpoint's
        episode count (the ``interrupted`` rows an earlier resume from the
        same checkpoint wrote at ``max_step``), and an unfinished last line
        (the process died while writing it).

        Returns:
            The number of rows kept.

        Raises:
            RmdslError: A row whose ``step`` or ``episode`` is not a number
                (the log was edited or damaged).
        """
        path = self.path / name
        if not check_log(path):
            return 0
        unfinished = ends_mid_row(path)
        rows = self._read_complete(path)
        columns = {"step": max_step} if max_episode is None else {"step": max_step, "episode": max_episode}
        kept = []
        for k, r in enumerate(rows):
            values = {c: _count(r.get(c)) for c in columns}
            for c, v in values.items():
                if v is None:
                    raise RmdslError(f"{path}: row {k + 1} has {c} {r.get(c)!r}, not a count; fix or delete that row")
            if all(values[c] <= limit for c, limit in columns.items()):
                kept.append(r)
        if len(kept) != len(rows) or unfinished:
            if kept:
                self._rewrite(path, self._header(path) or list(kept[0]), kept)
            else:
                path.unlink()
        return len(kept)

    @staticmethod
    def _header(path: Path) -> list[str] | None:
        """The columns of a CSV log, or ``None`` for a missing or empty one."""
        if not check_log(path):
            return None
        with path.open(newline="", encoding="utf-8", errors="replace") as f:
            first = next(csv.reader(f), None)
        return first or None

    @staticmethod
    def _read_complete(path: Path) -> list[dict[str, str]]:
        """The rows of a CSV log, without a half-written last one (see :func:`~rmdsl.runs.csv_log.log_records`)."""
        return log_dicts(path, errors="replace")

    @staticmethod
    def _rewrite(path: Path, header: list[str], rows: list[dict[str, str]]) -> None:
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=header, restval="", extrasaction="ignore")
        writer.writeheader()
        for r in rows:
            writer.writerow({k: COLUMN_DEFAULTS.get(k, "") if r.get(k) is None else r[k] for k in header})
        write_text_atomic(path, buf.getvalue())

    def read_rows(self, name: str) -> list[dict[str, str]]:
        """All rows of a CSV log."""
        path = self.path / name
        if not check_log(path):
            return []
        with path.open(newline="", encoding="utf-8") as f:
            return list(csv.DictReader(f))


def last_evaluation(run: Path) -> tuple[int, float]:
    """The step of a run's last complete ``eval.csv`` row and the hours it had trained by then.

    ``(0, nan)`` without such a row, NaN hours for a log written before
    evaluations recorded them. Reads the log's end only.
    """
    row = last_row(Path(run) / EVAL)
    if row is None:
        return 0, float("nan")
    step = _count(row.get("step"))
    try:
        hours = float(row.get("hours") or "nan")
    except ValueError:
        hours = float("nan")
    return (step or 0), (hours if 0 <= hours < float("inf") else float("nan"))


@dataclass(frozen=True)
class Progress:
    """How far a run got, by its newest checkpoint and the ends of its logs."""

    checkpoint_step: int  # the newest checkpoint's step (0: none, or a damaged one)
    logged_step: int  # the step of the last complete episodes.csv or eval.csv row (0: none)
    last_episode: dict[str, str] | None  # that episodes.csv row

    @property
    def steps(self) -> int:
        """The steps the run reached (a run kept without its checkpoints ends at its last logged row)."""
        return max(self.checkpoint_step, self.logged_step)


def read_progress(run: RunDir) -> Progress:
    """How far ``run`` got; reads the state of its newest checkpoint and its logs' ends only."""
    checkpoint_step = 0
    ckpt = run.latest_checkpoint()
    if ckpt is not None:
        try:
            checkpoint_step = run.read_state(ckpt)["step"]
        except CheckpointDamaged:
            pass  # resume will set it aside; the logs still say how far the run got
    row = last_row(run.path / EPISODES)
    logged = last_evaluation(run.path)[0]
    if row is not None:
        logged = max(logged, _step(row.get("step")))
    return Progress(checkpoint_step, logged, row)


def _step(text: str | None) -> int:
    """A CSV cell as a step count, 0 when it is none (empty, negative, fractional, huge or not a number)."""
    try:
        value = float(text or "")
    except ValueError:
        return 0
    return int(value) if 0 <= value < 1e18 and value == int(value) else 0


def _count(text: str | None) -> int | None:
    """A CSV cell as a whole number (``"600"`` or ``"600.0"``), or ``None``."""
    try:
        return int(float(text or ""))
    except (ValueError, OverflowError):  # OverflowError: "inf"
        return None


def _is_episode(entry: Any) -> bool:
    """An ``in_progress`` entry of ``state.json`` (see :meth:`EpisodeTracker.in_progress`)."""
    def number(x: Any) -> bool:
        return isinstance(x, (int, float)) and not isinstance(x, bool)

    return (
        isinstance(entry, dict)
        and all(number(entry.get(k)) for k in ("return", "length", "completions", "steps_per_s"))
        and isinstance(entry.get("visits"), list)
        and all(number(v) for v in entry["visits"])
    )


def _fsync_directory(path: Path) -> None:
    """Makes a rename in ``path`` durable (where the platform allows opening directories)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - e.g. Windows
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - some filesystems refuse fsync on directories
        pass
    finally:
        os.close(fd)
