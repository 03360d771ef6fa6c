"""The tasks shipped with rmdsl, by the names users give them (``rmdsl/...`` ids).

This table is the one owner of "which task file and which environment does a
registered id stand for". It is plain data and needs neither Gymnasium nor
torch, so ``rmc compile rmdsl/Ant-Task3-v0`` works on the core install; the
environment layer registers the same ids with Gymnasium from it.

It is also the one resolver of task names (:func:`resolve`). A name is a
registered id when it starts with ``rmdsl/`` and no such file exists;
anything else is a task file's path. A relative path is relative to one base,
the current folder (where ``rmc`` runs: its task argument, a ``--config``
file's ``task:``, a stored run's ``config.yaml``), unless the caller names
another: a study file resolves its tasks against its own folder
(:func:`is_task_id`'s ``base``), and the configurations of its runs then hold
absolute paths.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

from rmdsl.compiler.task import Task, load_task, parse_and_compile
from rmdsl.errors import RmdslError
from rmdsl.resources import data_path

__all__ = ["SHIPPED_TASKS", "ShippedTask", "is_task_id", "load_shipped", "resolve", "resolve_task", "shipped_task"]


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


#: Registered id -> shipped task: the eight of ``TASKS.md``, on their envs and on the point masses, then one per
#: further MuJoCo domain, then MiniGrid's office and PointMaze's rooms.
SHIPPED_TASKS: dict[str, ShippedTask] = {
    **{f"rmdsl/HalfCheetah-Task{i}-v0": ShippedTask(f"half_cheetah/task{i}.rm") for i in range(1, 6)},
    **{f"rmdsl/Ant-Task{i}-v0": ShippedTask(f"ant/task{i}.rm") for i in range(1, 4)},
    **{f"rmdsl/Point1D-Task{i}-v0": ShippedTask(f"half_cheetah/task{i}.rm", "rmdsl/PointMass1D-v0") for i in range(1, 6)},
    **{f"rmdsl/Point2D-Task{i}-v0": ShippedTask(f"ant/task{i}.rm", "rmdsl/PointMass2D-v0") for i in range(1, 4)},
    # The rest of Gymnasium's MuJoCo suite (issue 19), one example task per domain (tasks/domains/*.domain).
    **{f"rmdsl/{name}-Task1-v0": ShippedTask(f"{folder}/task1.rm") for name, folder in (
        ("Hopper", "hopper"), ("Walker2d", "walker2d"), ("Swimmer", "swimmer"),
        ("Humanoid", "humanoid"), ("Reacher", "reacher"), ("Pusher", "pusher"),
    )},
    # MiniGrid (issue 19): the office world on a small room (tasks/domains/minigrid.domain).
    "rmdsl/MiniGrid-Office-Task1-v0": ShippedTask("minigrid/office.rm"),
    # Gymnasium-Robotics' PointMaze (issue 19): rooms visited in order (tasks/domains/point_maze.domain).
    "rmdsl/PointMaze-Rooms-Task1-v0": ShippedTask("point_maze/task1.rm"),
}


def is_task_id(text: str, base: str | Path | None = None) -> bool:
    """Whether ``text`` names an rmdsl id rather than a file (``rmdsl/...``, no such file).

    Args:
        text: A task name.
        base: The folder a relative path is relative to (default: the
            current folder; see the module docstring).
    """
    if not text.startswith("rmdsl/"):
        return False
    return not (Path(text) if base is None else Path(base) / text).exists()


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


def resolve(
    task: str | Path | Task, source: str | Task | None = None, *, strict: bool = True
) -> tuple[Task, str | None]:
    """The compiled task a name means and, for a registered id, the environment it runs on.

    The one resolver of task names (see the module docstring): a compiled
    task is itself, with no environment of its own; ``rmdsl/...`` that is not
    a file is a registered id; anything else is a task file's path, relative
    to the current folder. The name is looked at once, for both answers.

    Args:
        task: A compiled task, a registered id or a task file's path.
        source: The name's task when the caller has it already, so that
            nothing is read again: its text (compiled here under the name's
            file, e.g. the text a sweep planned with), or the compiled task (a
            stored run's ``task.rm``). The name then only says which
            environment a registered id runs on; an id that is no longer
            registered runs on its task's own.
        strict: See :func:`rmdsl.compiler.task.compile_task` (a shipped task
            read here is always compiled strictly: it has no such problems).

    Raises:
        RmdslError: ``task`` looks like an rmdsl id but is not a registered
            one (and no ``source`` is given).
        SourceError: Problems in the task file or ``source``.
    """
    if isinstance(task, Task):
        return task, None
    name = str(task)
    if not is_task_id(name):
        return (load_task(name, strict) if source is None else _compiled(source, name, strict)), None
    if source is None:
        entry = shipped_task(name)
        return _load(entry.task_file), entry.env_id
    entry = SHIPPED_TASKS.get(name)
    if entry is None:
        return _compiled(source, name, strict), None
    return _compiled(source, str(data_path("tasks", entry.task_file)), strict), entry.env_id


def _compiled(source: str | Task, filename: str, strict: bool) -> Task:
    """A task given by its text (compiled, named ``filename`` in messages) or already compiled."""
    return source if isinstance(source, Task) else parse_and_compile(source, filename, strict)


def resolve_task(task: str | Path | Task) -> Task:
    """The compiled task a name means (see :func:`resolve`)."""
    return resolve(task)[0]
