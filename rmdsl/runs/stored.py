"""Is this the stored run? How a run of a configuration differs from the run stored in a directory.

The rule that ``--resume`` and a sweep's rerun apply alike: a stored run
keeps its settings, except :data:`RESUMABLE_KEYS` (``total_steps`` may
grow), and its task is compared by the text it stored.
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Any

from rmdsl.errors import RmdslError
from rmdsl.runs.config import FORMER_DEFAULTS, KEYS, TrainConfig, coerce, make_config
from rmdsl.runs.run_dir import TASK, RunDir

__all__ = ["RESUMABLE_KEYS", "another_run", "resumable_values", "stored_differences"]

#: The settings a resumed run may change: train longer, show or hide the progress bar, stop (or not)
#: at the first solved evaluation, keep every checkpoint's model (or not). None of them changes what a step learns.
RESUMABLE_KEYS = ("total_steps", "progress", "stop_when_solved", "keep_models")
#: The current defaults of the keys whose default changed (:data:`rmdsl.runs.config.FORMER_DEFAULTS`).
_NEW_DEFAULTS = {f.name: f.default for f in fields(TrainConfig) if f.name in FORMER_DEFAULTS}


def resumable_values(stored: dict[str, Any]) -> dict[str, Any]:
    """The values of :data:`RESUMABLE_KEYS` a stored ``config.yaml`` holds (a key it lacks: the default).

    Raises:
        RmdslError: A value the key's rule refuses.
    """
    return {k: coerce(k, stored[k]) if k in stored else getattr(TrainConfig, k) for k in RESUMABLE_KEYS}


def stored_differences(path: str | Path, config: TrainConfig, task_source: str) -> list[tuple[str, Any, Any]]:
    """How the run stored in ``path`` differs from a run of ``config`` on the task ``task_source``.

    Returns:
        ``(key, stored value, new value)`` for every setting that differs
        (:data:`RESUMABLE_KEYS` are free, except that ``total_steps`` may
        not shrink; a key stored at its former default, asked for at its
        current one, is the same: :data:`~rmdsl.runs.config.FORMER_DEFAULTS`),
        and ``("task.rm", stored text, new text)`` when the
        task text differs; empty for the same run. ``config.task`` itself is
        not compared: the task is compared by its text (for runs older than
        ``task.rm``, by ``config.task``, reported as ``("task", stored path,
        new path)``).

    Raises:
        RmdslError: The stored ``config.yaml`` is missing or not a valid
            configuration, or ``task.rm`` cannot be read.
    """
    run = RunDir(path)
    stored = make_config(run.read_config())
    out: list[tuple[str, Any, Any]] = []
    for key in KEYS:
        if key in RESUMABLE_KEYS or key == "task":
            continue
        was, now = getattr(stored, key), getattr(config, key)
        if key in FORMER_DEFAULTS and was == FORMER_DEFAULTS[key] and now == _NEW_DEFAULTS[key]:
            continue  # stored before the default changed, and asked for by default now: the same run, as trained
        if was != now:
            out.append((key, was, now))
    if config.total_steps < stored.total_steps:
        out.append(("total_steps", stored.total_steps, config.total_steps))
    try:
        text = (run.path / TASK).read_text(encoding="utf-8")
    except FileNotFoundError:  # runs older than task.rm: their config names the task
        if stored.task != config.task:
            out.append(("task", stored.task, config.task))
    except (OSError, ValueError) as exc:
        raise RmdslError(f"{run.path / TASK} cannot be read ({exc})") from None
    else:
        if text != task_source:
            out.append((TASK, text, task_source))
    return out


def another_run(path: str | Path, found: list[tuple[str, Any, Any]]) -> RmdslError:
    """The error of resuming, in ``path``, a run other than the one stored there.

    Args:
        path: The run directory.
        found: How the runs differ (:func:`stored_differences`), not empty.
    """
    said = "; ".join(
        f"it trains to {was} steps, and resuming may only train longer (asked for {now})" if key == "total_steps"
        else f"{key} was {was!r}, now {now!r}" if key != TASK else "its task text differs"
        for key, was, now in found
    )
    return RmdslError(f"{path} is another run than this one: {said}; resume it with its stored settings "
                      "(rmc train --resume, --steps to train longer) or start a new run")
