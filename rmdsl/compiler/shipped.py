"""The tasks shipped with rmdsl, by the names users give them (``rmdsl/...`` ids).

This table is the one owner of "which task file and which environment does a
registered id stand for". It is plain data and needs neither Gymnasium nor
torch, so ``rmc compile rmdsl/Ant-Task3-v0`` works on the core install; the
environment layer registers the same ids with Gymnasium from it.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

from rmdsl.compiler.task import Task, load_task
from rmdsl.errors import RmdslError
from rmdsl.resources import data_path

__all__ = ["SHIPPED_TASKS", "ShippedTask", "is_task_id", "load_shipped", "registered_env_override", "resolve",
           "resolve_task", "shipped_task"]


@dataclass(frozen=True)
class ShippedTask:
    """A registered task id.

    Attributes:
        task_file: The task file, relative to the shipped ``tasks/`` folder.
        env_id: The environment the id runs on when it is not the task file's
            own (the point-mass ids run the benchmark tasks on the toy domain).
    """

    task_file: str
    env_id: str | None = None


#: Registered id -> shipped task, in the order of ``TASKS.md``.
SHIPPED_TASKS: dict[str, ShippedTask] = {
    **{f"rmdsl/HalfCheetah-Task{i}-v0": ShippedTask(f"half_cheetah/task{i}.rm") for i in range(1, 6)},
    **{f"rmdsl/Ant-Task{i}-v0": ShippedTask(f"ant/task{i}.rm") for i in range(1, 4)},
    **{f"rmdsl/Point1D-Task{i}-v0": ShippedTask(f"half_cheetah/task{i}.rm", "rmdsl/PointMass1D-v0") for i in range(1, 6)},
    **{f"rmdsl/Point2D-Task{i}-v0": ShippedTask(f"ant/task{i}.rm", "rmdsl/PointMass2D-v0") for i in range(1, 4)},
}


def is_task_id(text: str) -> bool:
    """Whether ``text`` names an rmdsl id rather than a file (``rmdsl/...``, no such file)."""
    return text.startswith("rmdsl/") and not Path(text).exists()


def shipped_task(task_id: str) -> ShippedTask:
    """The entry of a registered id.

    Raises:
        RmdslError: Not a registered task id (the message lists the known ones).
    """
    try:
        return SHIPPED_TASKS[task_id]
    except KeyError:
        raise RmdslError(f"{task_id!r} is not an rmdsl task id; known: {', '.join(SHIPPED_TASKS)}") from None


@functools.cache
def _load(task_file: str) -> Task:
    return load_task(data_path("tasks", task_file))


def load_shipped(task_id: str) -> Task:
    """The compiled task behind a registered id (compiled once per process).

    Raises:
        RmdslError: Not a registered task id.
    """
    return _load(shipped_task(task_id).task_file)


def resolve(task: str | Path | Task) -> tuple[Task, str | None]:
    """The compiled task a name means and, for a registered id, the environment it runs on.

    The one resolver of task names: a compiled task is itself; ``rmdsl/...``
    that is not a file is a registered id; anything else is a task file's
    path (relative to the current folder).

    Raises:
        RmdslError: ``task`` looks like an rmdsl id but is not a registered one.
        SourceError: Problems in the task file.
    """
    if isinstance(task, Task):
        return task, None
    text = str(task)
    if is_task_id(text):
        return load_shipped(text), shipped_task(text).env_id
    return load_task(text), None


def resolve_task(task: str | Path | Task) -> Task:
    """The compiled task a name means (see :func:`resolve`)."""
    return resolve(task)[0]


def registered_env_override(task: str) -> str | None:
    """The environment a registered task id runs on, when it overrides its task file's (else ``None``)."""
    if not is_task_id(task) or task not in SHIPPED_TASKS:
        return None
    return SHIPPED_TASKS[task].env_id
