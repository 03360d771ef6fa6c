"""Tuning files: what ``rmc tune`` searches (the space, the objective, the budget), validated with line numbers.

A tuning file is YAML, written like a study file (:mod:`rmdsl.sweep.study`,
whose readers of tasks, methods, settings and seeds it uses, so an entry
means and is checked the same in both)::

    name: hc1-crossq-crm            # optional; default: the file's stem (also the Optuna study's name)
    description: ...                # optional text
    tasks:                          # task files or registered ids (each optionally {task: ..., steps: ...})
      - ../../tasks/half_cheetah/task1.rm
    method: sbx-crossq-crm          # one method label, or {name: ..., preset: ..., set: {...}}
    set: {eval_every: 10000}        # settings every trial keeps (config keys)
    space:                          # what the trials vary (rmdsl.tune.space)
      learning_rate: {log_uniform: [1e-5, 1e-2]}
      batch_size: {int: [64, 512], log: true}
    objective: final                # final | auc | solved, or {name: solved, completions: 3, success_share: 0.8}
    steps: 100000                   # environment steps per run of a trial
    trials: 20                      # finished (complete or pruned) trials the search makes
    seeds: 1                        # runs per trial and task: a count (seeds 0..n-1) or a list
    pruner: median                  # median | halving | none, or {name: median, startup_trials: 3, warmup_steps: 30000}
    sampler: tpe                    # tpe | random, or {name: tpe, seed: 0, startup_trials: 5}
    enqueue:                        # optional: trials to try first, e.g. the defaults
      - {learning_rate: 3e-4, batch_size: 256}
    storage: sqlite:///study.db     # optional: any Optuna storage URL (default: OUT/study.db)
    out: ../../runs/tune/hc1        # the search directory
    retries: 2                      # optional: attempts after a crash, per run (default 2)

**Paths** (task files, ``out``, a relative ``sqlite:///`` storage) are
relative to the tuning file's folder.

**A trial's settings**, later layers winning: the study's defaults
(:class:`~rmdsl.runs.config.TrainConfig`), one torch thread per run, the
method's preset, ``set``, the method's ``set``, the trial's values of the
space, then what the search fixes (task, the method label's keys, seed,
``total_steps`` and ``progress`` off). Every trial uses the same seeds, so
trials differ only in their settings.

**Pruners**, reading each trial's evaluations as they are written:
``median`` (Optuna's MedianPruner: a trial whose value at a step is worse
than the median of the earlier trials' at that step stops, after
``startup_trials`` finished trials and from ``warmup_steps``, default a
third of the budget), ``halving`` (successive halving: rungs at
``min_steps`` × ``reduction_factor``^k, defaults a ninth of the budget and
3), ``none``. **Samplers**: ``tpe`` (the default; ``startup_trials``
random trials first, default 5) and ``random``, each with an optional
``seed``.

**Errors** are :class:`~rmdsl.errors.SourceError` at the ``file:line:col`` of
the offending entry; every value meets the same rule as a ``--set`` value,
and a trial setting ``rmc train`` would refuse (a combination of keys) is
found at parse time by building the trial at each end of every dimension.
"""

from __future__ import annotations

import dataclasses
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rmdsl.compiler.task import parse_and_compile
from rmdsl.errors import RmdslError, SourceError, did_you_mean
from rmdsl.fileio import read_text_file
from rmdsl.runs.config import TrainConfig, make_config
from rmdsl.runs.rules import Rule, check_value, shown
from rmdsl.sweep.marked_yaml import Node, compose
from rmdsl.sweep.study import (
    BASE_SETTINGS, DEFAULT_RETRIES, MAX_RETRIES, RunSpec, read_count, read_method, read_seeds, read_setting,
    read_settings, read_tasks, read_text,
)
from rmdsl.tune.layout import TuneLayout
from rmdsl.runs.solved import COMPLETIONS_GOAL, SUCCESS_SHARE
from rmdsl.tune.objective import OBJECTIVES, Objective
from rmdsl.tune.space import Dimension, read_space

__all__ = ["PRUNERS", "SAMPLERS", "PrunerSpec", "SamplerSpec", "Tuning", "TuningTask", "load_tuning", "parse_tuning"]

#: Largest tuning file read.
MAX_TUNING_BYTES = 1 << 20
MAX_TRIALS = 100_000
TOP_KEYS = ("name", "description", "tasks", "method", "set", "space", "objective", "steps", "trials", "seeds",
            "pruner", "sampler", "enqueue", "storage", "out", "retries")
REQUIRED = ("tasks", "method", "space", "steps", "trials", "out")
PRUNERS = ("median", "halving", "none")
SAMPLERS = ("tpe", "random")
PRUNER_OPTIONS = {"median": ("startup_trials", "warmup_steps"), "halving": ("min_steps", "reduction_factor"), "none": ()}
SAMPLER_OPTIONS = {"tpe": ("seed", "startup_trials"), "random": ("seed",)}
OBJECTIVE_OPTIONS = {"final": (), "auc": (), "solved": ("completions", "success_share")}
#: Defaults of the pruners and samplers (see the module docstring).
MEDIAN_STARTUP_TRIALS = 3
TPE_STARTUP_TRIALS = 5
HALVING_REDUCTION = 3
#: Optuna study names: printable, no surrounding blanks.
_NAME = re.compile(r"\S(.*\S)?")


@dataclass(frozen=True)
class PrunerSpec:
    """A pruner and its options (all in environment steps or trials)."""

    name: str = "median"
    startup_trials: int = MEDIAN_STARTUP_TRIALS
    warmup_steps: int = 0
    min_steps: int = 1
    reduction_factor: int = HALVING_REDUCTION


@dataclass(frozen=True)
class SamplerSpec:
    """A sampler and its options."""

    name: str = "tpe"
    seed: int | None = None
    startup_trials: int = TPE_STARTUP_TRIALS


@dataclass(frozen=True)
class TuningTask:
    """One task of a search.

    Attributes:
        config_task: What a run's config stores (a registered id or an absolute path).
        label: Its task label (the folder of its runs in a trial).
        source: The task's text when the file was read (what new runs train).
        steps: Its runs' budget.
        repeating: Its machine has no terminal state (for the ``solved`` objective).
    """

    config_task: str
    label: str
    source: str
    steps: int
    repeating: bool


@dataclass(frozen=True)
class Tuning:
    """A parsed tuning file (see the module docstring).

    Attributes:
        path: The tuning file.
        name: Its ``name`` (the Optuna study's name).
        text: Its text.
        tasks: The tasks.
        method: The method label.
        layers: The settings below the trial's values: base, preset, ``set``, the method's ``set``.
        grid: The keys the method label sets (algo, method, shaping, backend, shaping_potential).
        space: The dimensions.
        objective: The objective.
        steps: The budget of a run (unless its task says).
        trials: Finished trials wanted.
        seeds: The seeds of every trial.
        pruner: The pruner.
        sampler: The sampler.
        enqueue: Trials to try first, as config values by key.
        storage: The Optuna storage URL.
        out: The search directory (absolute).
        retries: Attempts after a crash, per run.
    """

    path: Path
    name: str
    text: str
    tasks: tuple[TuningTask, ...]
    method: str
    layers: tuple[dict, ...]
    grid: dict
    space: tuple[Dimension, ...]
    objective: Objective
    steps: int
    trials: int
    seeds: tuple[int, ...]
    pruner: PrunerSpec
    sampler: SamplerSpec
    enqueue: tuple[dict, ...]
    storage: str
    out: Path
    retries: int = DEFAULT_RETRIES

    @property
    def layout(self) -> TuneLayout:
        return TuneLayout(self.out)

    def dimension(self, key: str) -> Dimension:
        """The dimension of ``key``.

        Raises:
            KeyError: ``key`` is not searched.
        """
        for d in self.space:
            if d.key == key:
                return d
        raise KeyError(key)

    def config(self, task: TuningTask, seed: int, values: dict[str, Any], stop_when_solved: bool = False) -> TrainConfig:
        """The configuration of one run: the layers, then the trial's ``values``, then what the search fixes.

        Args:
            task: The run's task.
            seed: Its seed.
            values: The trial's values of the searched keys.
            stop_when_solved: Turn ``stop_when_solved`` on (else the layers' value stands).

        Raises:
            RmdslError: ``rmc train`` would refuse it.
        """
        fixed = {"task": task.config_task, **self.grid, "seed": seed, "total_steps": task.steps, "progress": False}
        if stop_when_solved:
            fixed["stop_when_solved"] = True
        return make_config(*self.layers, values, fixed)

    def runs(self, prefix: str, values: dict[str, Any], seeds: tuple[int, ...] | None = None,
             stop_when_solved: bool = False) -> tuple[RunSpec, ...]:
        """The runs of one trial (tasks × seeds, task-major), with ids ``<prefix>/<task>/seed<k>``.

        Args:
            prefix: The ids' first part (the trial's number).
            values: The trial's values of the searched keys.
            seeds: The seeds (default: the search's).
            stop_when_solved: As for :meth:`config`.

        Raises:
            RmdslError: ``rmc train`` would refuse a run's settings.
        """
        out = []
        for task in self.tasks:
            for seed in seeds if seeds is not None else self.seeds:
                config = self.config(task, seed, values, stop_when_solved)
                out.append(RunSpec(f"{prefix}/{task.label}/seed{seed}", task.label, self.method, seed, config,
                                   task.source, 0))
        return tuple(out)

    def fixed_settings(self) -> dict[str, Any]:
        """The settings every trial shares that were asked for (preset, ``set``, the method's ``set``), layered."""
        out: dict[str, Any] = {}
        for layer in self.layers[1:]:
            out.update(layer)
        return out

    def identity(self) -> dict[str, Any]:
        """What makes two searches the same search (JSON-ready): a rerun must agree on all of it.

        ``trials``, the pruner, the sampler, ``enqueue``, ``retries`` and the
        storage may change between reruns; everything that decides what a
        trial trains or how it scores may not.
        """
        import hashlib

        return {
            "tasks": [{"label": t.label, "sha256": hashlib.sha256(t.source.encode()).hexdigest(), "steps": t.steps}
                      for t in self.tasks],
            "method": self.method,
            "settings": {k: v for k, v in sorted(self.fixed_settings().items())},
            "space": {d.key: d.describe() for d in self.space},
            "objective": {"name": self.objective.name, "completions": self.objective.completions,
                          "success_share": self.objective.success_share} if self.objective.name == "solved"
            else {"name": self.objective.name},
            "seeds": list(self.seeds),
        }


def load_tuning(path: str | os.PathLike[str], out: str | os.PathLike[str] | None = None) -> Tuning:
    """Reads and validates a tuning file.

    Args:
        path: The tuning file.
        out: Overrides the file's ``out`` (relative to the current folder).

    Raises:
        RmdslError: The file cannot be read.
        SourceError: A problem in the file, at its ``file:line:col``.
    """
    p = Path(path)
    text = read_text_file(p, MAX_TUNING_BYTES, "tuning file")
    return parse_tuning(text, p, out=out)


def parse_tuning(text: str, path: Path, out: str | os.PathLike[str] | None = None) -> Tuning:
    """Validates a tuning file's text (see the module docstring); ``path`` locates relative paths.

    Raises:
        SourceError: A problem in the text, at its ``file:line:col``.
    """
    filename = str(path)
    folder = path.resolve().parent
    root = compose(text, filename)
    if root is None:
        raise SourceError(f"empty tuning file; it needs {', '.join(REQUIRED)}", text=text, filename=filename)
    if root.kind != "mapping":
        raise root.error(f"a tuning file is a mapping with the keys {', '.join(REQUIRED)}, got a {root.kind}")
    top: dict[str, Node] = {}
    keys: dict[str, Node] = {}
    for key, key_node, value in root.items():
        if key not in TOP_KEYS:
            raise key_node.error(f"unknown tuning key {key!r}{did_you_mean(key, TOP_KEYS, '; ')}",
                                 hint=f"tuning keys: {', '.join(TOP_KEYS)}")
        top[key], keys[key] = value, key_node
    missing = [k for k in REQUIRED if k not in top and not (k == "out" and out is not None)]
    if missing:
        raise root.error(f"the tuning file lacks {', '.join(missing)}", hint=f"a tuning file needs {', '.join(REQUIRED)}")

    name = read_text(top["name"], "name") if "name" in top else path.stem
    if not _NAME.fullmatch(name) or not name.isprintable():
        raise top.get("name", root).error(f"name must be printable text without surrounding blanks, got {shown(name)}")
    if "description" in top:
        read_text(top["description"], "description")
    steps = read_setting(top["steps"], "total_steps", "steps")
    trials = read_count(top["trials"], "trials", 1, MAX_TRIALS)
    seeds = tuple(read_seeds(top["seeds"])) if "seeds" in top else (0,)
    retries = read_count(top["retries"], "retries", 0, MAX_RETRIES) if "retries" in top else DEFAULT_RETRIES
    common = read_settings(top["set"]) if "set" in top else {}
    method = read_method(top["method"])
    method_set = method.settings.get("set", {})
    entries = read_tasks(top["tasks"], folder)
    objective = _objective(top["objective"]) if "objective" in top else Objective()
    fixed_lines = {**_lines(top.get("set")), **_lines(_method_set_node(top["method"]))}
    space = read_space(top["space"], fixed_lines)
    layers = (dict(BASE_SETTINGS), method.settings.get("preset", {}), common, method_set)

    tasks = []
    for entry in entries:
        budget = steps if entry.steps is None else entry.steps
        repeating = True
        if objective.name == "solved":
            repeating = not parse_and_compile(entry.source).machine.terminal
        tasks.append(TuningTask(entry.config_task, entry.label, entry.source, budget, repeating))
    tasks = tuple(tasks)
    out_dir = Path(out).resolve() if out is not None else (folder / read_text(top["out"], "out")).resolve()
    storage = _storage(top.get("storage"), folder, TuneLayout(out_dir).storage_file)
    pruner = _pruner(top.get("pruner"), steps)
    sampler = _sampler(top.get("sampler"))

    tuning = Tuning(path, name, text, tasks, method.label, layers, dict(method.grid), space, objective, steps, trials,
                    seeds, pruner, sampler, (), storage, out_dir, retries)
    _check_trials(tuning, method.node, top["space"], _entry(top.get("set"), "eval_every") or
                  _entry(_method_set_node(top["method"]), "eval_every") or top["steps"])
    if not objective.stops_training and any(layer.get("stop_when_solved") for layer in layers):
        # The runs would stop where this objective does not read them as solved (or, for final and auc, read a
        # value at the stop): the tuner turns it on itself where it can.
        node = _entry(top.get("set"), "stop_when_solved") or _entry(_method_set_node(top["method"]), "stop_when_solved")
        raise (node or top["method"]).error(
            f"stop_when_solved would end the runs where the {objective.name} objective does not read them"
            + (" as solved" if objective.name == "solved" else ""),
            hint="remove it: with objective solved and the default criterion the tuner stops each run at its "
                 "first solved evaluation by itself")
    enqueue = _enqueue(top["enqueue"], tuning) if "enqueue" in top else ()
    if pruner.name == "median" and pruner.warmup_steps > min(t.steps for t in tasks):
        raise (top.get("pruner") or root).error(f"warmup_steps ({pruner.warmup_steps}) is beyond the budget "
                                                f"({min(t.steps for t in tasks)} steps): nothing would ever be pruned")
    return dataclasses.replace(tuning, enqueue=enqueue)


# -- pieces ----------------------------------------------------------------------------
def _lines(node: Node | None) -> dict[str, int]:
    """Key -> line of a ``set:`` mapping (empty when there is none)."""
    if node is None or node.kind != "mapping":
        return {}
    return {key: key_node.line for key, key_node, _ in node.items()}


def _entry(node: Node | None, key: str) -> Node | None:
    """The value node of ``key`` in a mapping (``None``: no mapping, or no such key)."""
    if node is None or node.kind != "mapping":
        return None
    return next((v for k, _, v in node.items() if k == key), None)


def _method_set_node(node: Node) -> Node | None:
    return _entry(node, "set")


def _named(node: Node, what: str, names: tuple[str, ...], options: dict[str, tuple[str, ...]]) -> tuple[str, dict[str, Node]]:
    """``NAME`` or ``{name: NAME, option: value, ...}``: the name and the option nodes (known options only)."""
    if node.kind == "mapping":
        fields = dict((k, (kn, v)) for k, kn, v in node.items())
        if "name" not in fields:
            raise node.error(f"a {what} given as a mapping needs name: ({', '.join(names)})")
        name_node = fields.pop("name")[1]
    else:
        fields, name_node = {}, node
    name = name_node.value()
    if name not in names:
        raise name_node.error(f"unknown {what} {shown(name)}{did_you_mean(str(name), names, '; ')}; "
                              f"one of {', '.join(names)}")
    found = {}
    for key, (key_node, value) in fields.items():
        if key not in options[name]:
            allowed = options[name]
            offer = f"{name} takes {', '.join(allowed)}" if allowed else f"{name} takes no options"
            raise key_node.error(f"unknown {what} option {key!r}{did_you_mean(key, allowed, '; ') if allowed else ''}; {offer}")
        found[key] = value
    return name, found


def _number(node: Node, what: str, rule: Rule) -> Any:
    try:
        return check_value(node.value(), rule, what)
    except SourceError:
        raise
    except RmdslError as exc:
        raise node.error(str(exc)) from None


def _objective(node: Node) -> Objective:
    name, options = _named(node, "objective", OBJECTIVES, OBJECTIVE_OPTIONS)
    completions = COMPLETIONS_GOAL
    share = SUCCESS_SHARE
    if "completions" in options:
        completions = _number(options["completions"], "completions", Rule("int", low=1, high=10**9))
    if "success_share" in options:
        share = _number(options["success_share"], "success_share", Rule("float", low=0.0, high=1.0, low_open=True))
    return Objective(name, completions, share)


def _pruner(node: Node | None, steps: int) -> PrunerSpec:
    if node is None:
        return PrunerSpec("median", warmup_steps=steps // 3)
    name, options = _named(node, "pruner", PRUNERS, PRUNER_OPTIONS)
    count = Rule("int", low=0, high=10**9)
    startup = _number(options["startup_trials"], "startup_trials", count) if "startup_trials" in options else MEDIAN_STARTUP_TRIALS
    warmup = _number(options["warmup_steps"], "warmup_steps", Rule("int", low=0, high=10**12)) \
        if "warmup_steps" in options else steps // 3
    min_steps = _number(options["min_steps"], "min_steps", Rule("int", low=1, high=10**12)) \
        if "min_steps" in options else max(1, steps // 9)
    factor = _number(options["reduction_factor"], "reduction_factor", Rule("int", low=2, high=1000)) \
        if "reduction_factor" in options else HALVING_REDUCTION
    return PrunerSpec(name, startup, warmup, min_steps, factor)


def _sampler(node: Node | None) -> SamplerSpec:
    if node is None:
        return SamplerSpec()
    name, options = _named(node, "sampler", SAMPLERS, SAMPLER_OPTIONS)
    seed = _number(options["seed"], "seed", Rule("int", low=0, high=2**32 - 1)) if "seed" in options else None
    startup = _number(options["startup_trials"], "startup_trials", Rule("int", low=0, high=10**9)) \
        if "startup_trials" in options else TPE_STARTUP_TRIALS
    return SamplerSpec(name, seed, startup)


def _storage(node: Node | None, folder: Path, default: Path) -> str:
    """The storage URL: the given one (a relative ``sqlite:///`` path taken from the tuning file's folder), or OUT/study.db."""
    if node is None:
        return f"sqlite:///{default}"
    url = read_text(node, "storage")
    scheme, sep, rest = url.partition("://")
    if not sep or not re.fullmatch(r"[A-Za-z][A-Za-z0-9+.-]*", scheme):
        raise node.error(f"storage is an Optuna storage URL such as sqlite:///study.db or "
                         f"postgresql://user@host/db, got {shown(url)}")
    if scheme == "sqlite" and rest.startswith("/") and not rest.startswith("//") and rest != "/:memory:":
        file = Path(rest[1:])
        if not file.is_absolute():
            return f"sqlite:///{(folder / file).resolve()}"
    if scheme == "sqlite" and rest in ("", "/", "/:memory:"):
        raise node.error("storage: an in-memory database forgets the search when rmc tune exits; give a file")
    return url


def _check_trials(tuning: Tuning, method_node: Node, space_node: Node, eval_node: Node) -> None:
    """Every trial can be trained and scored: the settings at each end of every dimension pass ``rmc train``'s rules.

    Raises:
        SourceError: At the method (settings alone), at the dimension (with its value) or where evaluations are set.
    """
    base = {d.key: d.corners()[0] for d in tuning.space}
    task = tuning.tasks[0]
    try:
        config = tuning.config(task, tuning.seeds[0], {})
    except RmdslError as exc:
        raise method_node.error(f"{tuning.method} on {task.label}: {exc}") from None
    _check_evaluations(config, tuning, eval_node)
    lines = {key: key_node for key, key_node, _ in space_node.items()}
    for d in tuning.space:
        for value in d.corners():
            for t in tuning.tasks:
                try:
                    tuning.config(t, tuning.seeds[0], {**base, d.key: value})
                except RmdslError as exc:
                    raise lines[d.key].error(f"{d.key} = {shown(value)} ({tuning.method} on {t.label}): {exc}") from None


def _check_evaluations(config: TrainConfig, tuning: Tuning, node: Node) -> None:
    shortest = min(t.steps for t in tuning.tasks)
    if config.eval_every == 0 or config.eval_every > shortest:
        raise node.error(
            f"trials are scored from their evaluations: eval_every is {config.eval_every}, it must be in "
            f"[1, {shortest}] (the budget), e.g. set: {{eval_every: {max(1, shortest // 10)}}}"
        )


def _enqueue(node: Node, tuning: Tuning) -> tuple[dict, ...]:
    """``enqueue:``: trials to try first, each a mapping of searched keys to values inside their dimension."""
    out = []
    for entry in node.sequence():
        if entry.kind != "mapping":
            raise entry.error("an enqueued trial is a mapping of searched keys to values, e.g. {learning_rate: 3e-4}")
        values = {}
        for key, key_node, value in entry.items():
            try:
                d = tuning.dimension(key)
            except KeyError:
                raise key_node.error(f"{key} is not searched (space: has {', '.join(x.key for x in tuning.space)})") from None
            v = read_setting(value, key)
            if not d.contains(v):
                raise value.error(f"{key} = {shown(v)} lies outside its space ({d.describe()})")
            values[key] = v
        try:
            for t in tuning.tasks:
                tuning.config(t, tuning.seeds[0], values)
        except RmdslError as exc:
            raise entry.error(str(exc)) from None
        out.append(values)
    return tuple(out)
