"""Study files: the grid of runs a sweep makes (tasks × methods × seeds), validated with line numbers.

A study file is YAML::

    name: toy                       # optional; default: the file's stem
    description: ...                # optional text
    tasks:                          # task files or registered ids
      - rmdsl/Point1D-Task1-v0
      - ../../tasks/half_cheetah/task3.rm
      - task: rmdsl/Ant-Task1-v0    # or a mapping with the task's own step budget
        steps: 1e6
    methods:                        # method labels (rmdsl.runs.names)
      - sac-crm
      - ddpg-crm-shaping
      - name: ddpg-hrm              # or a mapping with per-method settings
        preset: original-ddpg-hrm   #   a shipped preset (rmc train --list-presets)
        set: {learning_starts: 500} #   settings of this method's runs
    seeds: 4                        # a count (seeds 0..3) or a list [0, 7, 9]
    steps: 3e6                      # environment steps per run (unless its task says)
    set: {checkpoint_every: 50000}  # settings of every run (config keys)
    out: ../../runs/study           # the sweep directory
    retries: 2                      # optional: attempts after a crash (default 2)

**Paths** (task files, ``out``) are relative to the study file's folder, so
a study means the same runs whatever the current folder (``--status`` from
another shell finds the same directory).

**Settings** of a run, later layers winning: the study's defaults of
``rmc train`` (:class:`~rmdsl.runs.config.TrainConfig`), one torch
thread per run, the method's ``preset``, the study's ``set``, the method's
``set``, then what the grid fixes: ``task``, ``backend``/``algo``/``method``/``shaping``
(from the label), ``seed``, ``total_steps`` (``steps``) and ``progress``
off (runs log to files). Those grid keys are refused in a ``set`` (say them
in the grid; the backend goes in front of the label, ``sbx-sac-crm``); every other key is checked against the config RULES, an
unknown one naming the closest valid key.

**Errors** are :class:`~rmdsl.errors.SourceError` at the ``file:line:col``
of the offending entry: an unknown top-level key, method, task, preset or
setting; ``steps`` <= 0; a task, method or seed listed twice (a task twice
under two spellings, e.g. its file and its id, too); a combination of
settings that ``rmc train`` would refuse (at the method's entry).

Each run is named ``<task>/<method>/seed<k>`` with the labels of
:mod:`rmdsl.runs.names`, which is also its folder below ``out``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rmdsl.compiler.shipped import SHIPPED_TASKS, is_task_id, load_shipped
from rmdsl.compiler.task import load_task
from rmdsl.errors import RmdslError, SourceError, did_you_mean
from rmdsl.fileio import read_text_file
from rmdsl.runs.config import REMOVED_KEYS, TrainConfig, check_key, coerce, make_config
from rmdsl.runs.names import parse_method, run_method_label, task_label
from rmdsl.runs.presets import load_preset
from rmdsl.runs.rules import Rule, check_value, shown
from rmdsl.sweep.marked_yaml import Node, compose

__all__ = [
    "RunSpec", "Study", "load_study", "parse_study",
    # the entries of a study file, for other files written alike (rmc tune's tuning files)
    "read_count", "read_method", "read_seeds", "read_setting", "read_settings", "read_tasks", "read_text",
]

#: Largest study file read.
MAX_STUDY_BYTES = 1 << 20
#: The most seeds a count may ask for, and the most attempts after a crash.
MAX_SEEDS = 10_000
MAX_RETRIES = 100
DEFAULT_RETRIES = 2

TOP_KEYS = ("name", "description", "tasks", "methods", "seeds", "steps", "set", "out", "retries")
REQUIRED = ("tasks", "methods", "seeds", "steps", "out")
METHOD_KEYS = ("name", "set", "preset")
TASK_KEYS = ("task", "steps")
#: Keys the grid sets for each run -> where to say them instead.
GRID_KEYS = {
    "task": "list the task under tasks:",
    "algo": "the method label sets it (e.g. ddpg-crm)",
    "method": "the method label sets it (e.g. sac-hrm)",
    "shaping": "append -shaping to the method label (e.g. ddpg-crm-shaping)",
    "shaping_potential": "append -geoshaping to the method label for geometry shaping (e.g. sac-crm-geoshaping)",
    "backend": "put it before the method label (e.g. sbx-sac-crm)",
    "seed": "give the seeds under seeds:",
    "total_steps": "give the step count under steps:",
    "progress": "sweep runs log to files; rmc sweep shows the progress of the whole sweep",
}
#: Settings every sweep run starts from (before presets and ``set``).
BASE_SETTINGS = {"torch_threads": 1}


@dataclass(frozen=True)
class RunSpec:
    """One run of the grid.

    Attributes:
        id: ``<task label>/<method label>/seed<k>``, also its folder below ``out``.
        task_label: The task's label.
        method_label: The method's label.
        seed: The run's seed.
        config: The resolved, validated configuration.
        task_source: The task file's text when the study was read: what a new run trains (its job
            carries it), and what a rerun compares with the run's ``task.rm``.
        line: The line of the method's entry in the study file.
    """

    id: str
    task_label: str
    method_label: str
    seed: int
    config: TrainConfig
    task_source: str
    line: int

    @property
    def total_steps(self) -> int:
        return self.config.total_steps


@dataclass(frozen=True)
class Study:
    """A parsed study file.

    Attributes:
        path: The study file.
        name: Its ``name`` (default: the file's stem).
        out: The sweep directory (absolute).
        retries: Attempts after a crash, per run and sweep.
        runs: The grid, task-major (tasks, then methods, then seeds, in file order).
        text: The study file's text.
    """

    path: Path
    name: str
    out: Path
    retries: int
    runs: tuple[RunSpec, ...]
    text: str = ""

    def run(self, run_id: str) -> RunSpec:
        """The run called ``run_id``.

        Raises:
            KeyError: No such run in the study.
        """
        for r in self.runs:
            if r.id == run_id:
                return r
        raise KeyError(run_id)


@dataclass(frozen=True)
class _Task:
    config_task: str  # what the run's config stores: a registered id or an absolute path
    label: str
    source: str
    node: Node
    steps: int | None = None  # the task's own budget; None: the study's steps


@dataclass(frozen=True)
class _Method:
    label: str
    settings: dict[str, Any]  # preset, then the method's set (each value checked)
    grid: dict[str, Any]  # algo, method, shaping
    node: Node
    name_node: Node  # where its label is written


def load_study(path: str | os.PathLike[str], out: str | os.PathLike[str] | None = None) -> Study:
    """Reads and validates a study file.

    Args:
        path: The study file.
        out: Overrides the file's ``out`` (relative to the current folder).

    Raises:
        RmdslError: The file cannot be read.
        SourceError: A problem in the file, at its ``file:line:col``.
    """

    p = Path(path)
    text = read_text_file(p, MAX_STUDY_BYTES, "study file")
    return parse_study(text, p, out=out)


def parse_study(text: str, path: Path, out: str | os.PathLike[str] | None = None) -> Study:
    """Validates a study file's text (see the module docstring); ``path`` locates relative paths.

    Raises:
        SourceError: A problem in the text, at its ``file:line:col``.
    """

    filename = str(path)
    folder = path.resolve().parent
    root = compose(text, filename)
    if root is None:
        raise SourceError(f"empty study file; it needs {', '.join(REQUIRED)}", text=text, filename=filename)
    if root.kind != "mapping":
        raise root.error(f"a study file is a mapping with the keys {', '.join(REQUIRED)}, got a {root.kind}")
    top: dict[str, Node] = {}
    for key, key_node, value in root.items():
        if key not in TOP_KEYS:
            raise key_node.error(
                f"unknown study key {key!r}{did_you_mean(key, TOP_KEYS, '; ')}", hint=f"study keys: {', '.join(TOP_KEYS)}"
            )
        top[key] = value
    missing = [k for k in REQUIRED if k not in top and not (k == "out" and out is not None)]
    if missing:
        raise root.error(f"the study file lacks {', '.join(missing)}", hint=f"a study needs {', '.join(REQUIRED)}")

    name = _text(top["name"], "name") if "name" in top else path.stem
    if "description" in top:
        _text(top["description"], "description")
    steps = _setting(top["steps"], "total_steps", "steps")
    seeds = _seeds(top["seeds"])
    retries = _count(top["retries"], "retries", 0, MAX_RETRIES) if "retries" in top else DEFAULT_RETRIES
    common = _settings(top["set"]) if "set" in top else {}
    tasks = _tasks(top["tasks"], folder)
    methods = _methods(top["methods"])
    if out is not None:
        out_dir = Path(out).resolve()
    else:
        out_dir = (folder / _text(top["out"], "out")).resolve()

    runs: list[RunSpec] = []
    seen: dict[str, int] = {}
    for task in tasks:
        for method in methods:
            for seed in seeds:
                layers = (BASE_SETTINGS, method.settings.get("preset", {}), common, method.settings.get("set", {}))
                budget = steps if task.steps is None else task.steps
                fixed = {"task": task.config_task, **method.grid, "seed": seed, "total_steps": budget, "progress": False}
                try:
                    config = make_config(*layers, fixed)
                except RmdslError as exc:
                    raise method.node.error(f"{method.label} on {task.label}: {exc}") from None
                if run_method_label(config) != method.label:  # only seeding is not in the label's own settings
                    said = "seeds it from skills" if config.init_from_skills is not None else "seeds nothing"
                    raise method.name_node.error(
                        f"method {method.label}: its settings make {run_method_label(config)} runs ({said}); name "
                        f"the method {run_method_label(config)}, so that its runs are not taken for another method's")

                t_label = task_label(config.task, config.env_id)
                run_id = f"{t_label}/{method.label}/seed{seed}"
                if run_id in seen:  # two entries that differ only in spelling, e.g. an env_id override
                    raise method.node.error(f"run {run_id} is made twice (also by line {seen[run_id]})")
                seen[run_id] = method.node.line
                runs.append(RunSpec(run_id, t_label, method.label, seed, config, task.source, method.node.line))
    return Study(path, name, out_dir, retries, tuple(runs), text)


# -- pieces ----------------------------------------------------------------------------
def _text(node: Node, what: str) -> str:
    value = node.value()
    if not isinstance(value, str) or not value.strip():
        raise node.error(f"{what} must be non-empty text, got {shown(value)}")
    return value


def _count(node: Node, what: str, low: int, high: int) -> int:

    try:
        return check_value(node.value(), Rule("int", low=low, high=high), what)
    except SourceError:
        raise
    except RmdslError as exc:
        raise node.error(str(exc)) from None


def _setting(node: Node, key: str, label: str | None = None) -> Any:
    """One config value, checked by its rule (errors at the value's position)."""

    value = node.value()
    try:
        return coerce(key, value, label=label)
    except RmdslError as exc:
        raise node.error(str(exc)) from None


def _settings(node: Node) -> dict[str, Any]:
    """A ``set:`` mapping: known, non-grid keys, each value checked."""

    if node.kind != "mapping":
        raise node.error("set: is a mapping of settings, e.g. set: {checkpoint_every: 50000}")
    out: dict[str, Any] = {}
    for key, key_node, value in node.items():
        if key in GRID_KEYS:
            raise key_node.error(f"{key} is not a setting of a study's set: {GRID_KEYS[key]}")
        try:
            check_key(key)
        except RmdslError as exc:
            raise key_node.error(str(exc)) from None
        if key in REMOVED_KEYS:
            out[key] = value.value()  # make_config explains why it is gone
            continue
        out[key] = _setting(value, key)
    return out


def _entry_fields(entry: Node, what: str, keys: tuple[str, ...], required: str, hint: str) -> dict[str, Node]:
    """The fields of a task or method entry written as a mapping: known keys only, the first key required.

    Args:
        entry: The mapping.
        what: ``task`` or ``method``, for messages.
        keys: The keys it may have; ``keys[0]`` is required.
        required: How to write the required key, for the message.
        hint: What such an entry looks like.
    """
    fields: dict[str, Node] = {}
    for key, key_node, value in entry.items():
        if key not in keys:
            raise key_node.error(f"unknown {what} key {key!r}{did_you_mean(key, keys, '; ')}", hint=hint)
        fields[key] = value
    if keys[0] not in fields:
        raise entry.error(f"a {what} given as a mapping needs a {required}")
    return fields


def _seeds(node: Node) -> list[int]:
    if node.kind == "scalar":
        n = _count(node, "seeds", 1, MAX_SEEDS)
        return list(range(n))
    items = node.sequence()
    if not items:
        raise node.error("seeds: is a count or a non-empty list of seeds")
    seeds: list[int] = []
    where: dict[int, int] = {}
    for item in items:
        seed = _setting(item, "seed")
        if seed in where:
            raise item.error(f"seed {seed} is listed twice (first on line {where[seed]})")
        where[seed] = item.line
        seeds.append(seed)
    return seeds


def _tasks(node: Node, folder: Path) -> list[_Task]:

    items = node.sequence()
    if not items:
        raise node.error("tasks: lists at least one task file or registered id")
    out: list[_Task] = []
    labels: dict[str, int] = {}
    for entry in items:
        item, budget = entry, None
        if entry.kind == "mapping":
            fields = _entry_fields(entry, "task", TASK_KEYS, "task: (a task file or registered id)",
                                   "a task is a task file or id, or a mapping with task: and optionally steps:")
            item = fields["task"]
            if "steps" in fields:
                budget = _setting(fields["steps"], "total_steps", "steps")
        given = _text(item, "a task")
        file = folder / given
        if is_task_id(given, base=folder):  # the study's folder is the base of its task paths
            if given not in SHIPPED_TASKS:
                raise item.error(
                    f"unknown task {shown(given)}{did_you_mean(given, SHIPPED_TASKS, '; ')}",
                    hint="a task is a task file (relative to the study file's folder) or one of " + ", ".join(SHIPPED_TASKS),
                )
            config_task, source = given, load_shipped(given).source
        else:
            if not file.is_file():
                why = "no such file" if not file.exists() else "not a file"
                raise item.error(f"unknown task {shown(given)}: {why} ({shown(str(file))})",
                                 hint="task files are relative to the study file's folder; registered ids start with rmdsl/")
            try:
                task = load_task(file)
            except SourceError as exc:
                raise item.error(f"task file {given} does not compile: {exc.message}", hint=f"at {exc.location}") from None
            except RmdslError as exc:
                raise item.error(f"task file {given}: {exc}") from None
            config_task, source = str(file.resolve()), task.source
        label = task_label(config_task)
        if label in labels:
            raise item.error(f"task {label} is listed twice (first on line {labels[label]})")
        labels[label] = item.line
        out.append(_Task(config_task, label, source, item, budget))
    return out


def _methods(node: Node) -> list[_Method]:

    items = node.sequence()
    if not items:
        raise node.error("methods: lists at least one method label, e.g. sac-crm")
    out: list[_Method] = []
    labels: dict[str, int] = {}
    for item in items:
        method = _method(item)
        if method.label in labels:
            raise method.name_node.error(f"method {method.label} is listed twice (first on line {labels[method.label]})")
        labels[method.label] = method.name_node.line
        out.append(method)
    return out


def _method(item: Node) -> _Method:
    """One method entry: a label, or a mapping with ``name`` and optionally ``preset`` and ``set``."""
    settings: dict[str, dict[str, Any]] = {}
    if item.kind == "mapping":
        fields = _entry_fields(item, "method", METHOD_KEYS, "name: (its label, e.g. name: ddpg-hrm)",
                               "a method is a label, or a mapping with name, and optionally set and preset")
        name_node = fields["name"]
    else:
        fields, name_node = {}, item
    given = _text(name_node, "a method")
    try:
        spec = parse_method(given)
    except RmdslError as exc:
        raise name_node.error(str(exc)) from None
    if "preset" in fields:
        settings["preset"] = _preset(fields["preset"], spec)
    if "set" in fields:
        settings["set"] = _settings(fields["set"])
    return _Method(spec.label, settings, spec.settings(), item, name_node)


def _preset(node: Node, spec) -> dict[str, Any]:
    """A shipped preset's settings for a method: its algorithm and method must be the label's."""

    name = _text(node, "preset")
    try:
        preset = load_preset(name)
    except RmdslError as exc:
        raise node.error(str(exc)) from None
    settings = dict(preset.settings)
    for key, said in spec.settings().items():
        if key in settings and settings[key] != said:
            raise node.error(f"preset {name} trains {key} {settings[key]}, but the method label {spec.label} says {said}")
        settings.pop(key, None)
    try:
        for key, value in settings.items():
            check_key(key)
            settings[key] = coerce(key, value)
    except RmdslError as exc:  # a broken shipped file: say which
        raise node.error(f"preset {name} ({preset.path}): {exc}") from None
    return settings


# -- the entries, for other files written like a study file (rmc tune's tuning files) --------------
# Each reads one entry as a study file does, with the same checks and the same located errors.
def read_text(node: Node, what: str) -> str:
    """Non-empty text (``name``, ``out``); ``what`` names it in errors.

    Raises:
        SourceError: Anything else, at the node.
    """
    return _text(node, what)


def read_count(node: Node, what: str, low: int, high: int) -> int:
    """An integer in ``[low, high]`` (``retries``), by the rules of ``--set`` values.

    Raises:
        SourceError: Anything else, at the node.
    """
    return _count(node, what, low, high)


def read_setting(node: Node, key: str, label: str | None = None) -> Any:
    """One value of config key ``key``, checked by its rule; ``label`` names it in errors (default: the key).

    Raises:
        SourceError: The value breaks the key's rule, at the node.
    """
    return _setting(node, key, label)


def read_settings(node: Node) -> dict[str, Any]:
    """A ``set:`` mapping: known config keys other than :data:`GRID_KEYS`, each value checked.

    Raises:
        SourceError: An unknown or grid key (at the key), a bad value (at the value).
    """
    return _settings(node)


def read_seeds(node: Node) -> list[int]:
    """``seeds:``: a count ``n`` (seeds ``0..n-1``) or a list of distinct seeds.

    Raises:
        SourceError: A bad count, seed or a seed listed twice, at the entry.
    """
    return _seeds(node)


def read_tasks(node: Node, folder: Path) -> list:
    """``tasks:``: task files (relative to ``folder``) or registered ids, each optionally with its own ``steps``.

    Returns:
        One entry per task, with ``config_task`` (what a run's config stores),
        ``label``, ``source`` (the task's text), ``node`` and ``steps`` (its own
        budget, or ``None``).

    Raises:
        SourceError: An unknown task, one that does not compile, or one listed twice, at the entry.
    """
    return _tasks(node, folder)


def read_method(node: Node):
    """One method entry: a label (``sbx-crossq-crm``) or a mapping with ``name``, ``preset`` and ``set``.

    Returns:
        The entry, with ``label``, ``settings`` (``{"preset": {...}, "set": {...}}``,
        each present when given), ``grid`` (the keys the label sets: algo,
        method, shaping, backend, shaping_potential) and ``node``.

    Raises:
        SourceError: An unknown label, preset or setting, at the entry.
    """
    return _method(node)
