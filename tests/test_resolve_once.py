"""A run is resolved once: one task compilation, one configuration coercion and one model per run.

Counted per ``rmc train``, per ``rmc train --resume`` and per sweep job (the
worker's side; the driver compiles each task once when it reads the study):

* a **compilation** is a call of :func:`rmdsl.compiler.task.compile_task`,
  which every compile of task text goes through (``load_task``,
  ``parse_and_compile``, a :class:`Task` unpickled), the deep copies
  Gymnasium makes of an env's constructor arguments included (a
  :class:`Task` deep-copies as itself, so they compile nothing);
* a **coercion** is a call of :func:`rmdsl.runs.config.make_config`, which
  checks and coerces a whole configuration (the CLI's checks of single flags
  as typed, such as ``--steps``, are not counted);
* a **model** is a call of SAC's ``_setup_model``, which building a learner
  and loading one from a checkpoint both make: a resume loads the
  checkpoint's model and builds none.

A sweep job also carries the task text the sweep planned with: a task file
edited while the sweep runs does not change what its runs train. Last, the
one resolver of task names (:func:`rmdsl.compiler.shipped.resolve`) itself.

The task is a file, not a registered id: a shipped task is compiled once per
process and then cached, which would hide a second resolution.
"""

from __future__ import annotations

import copy
import io
import pickle
import shutil
import sys
from pathlib import Path

import pytest
import yaml
from stable_baselines3 import SAC

import rmdsl.compiler.task
import rmdsl.runs.config
from rmdsl.cli import main
from rmdsl.runs.run_dir import RunDir
from rmdsl.sweep import load_study, run_sweep
from rmdsl.sweep.worker import execute
from tests.conftest import TASKS

# Imported so that their bindings of the counted functions are found and wrapped.
import rmdsl.cli.train_cmd  # noqa: F401
import rmdsl.learners.resolved_run  # noqa: F401
import rmdsl.learners.training  # noqa: F401
import rmdsl.runs.stored  # noqa: F401
import rmdsl.sweep.runner  # noqa: F401

SETTINGS = {
    "env_id": "rmdsl/PointMass1D-v0",
    "net_arch": [16],
    "learning_starts": 100,
    "max_episode_steps": 100,
    "buffer_size": 2000,
    "eval_every": 0,
    "checkpoint_every": 300,
}


class Counts:
    """Calls of the counted functions, wrapped wherever rmdsl's modules bound them."""

    def __init__(self, monkeypatch) -> None:
        self.compiles = self._wrap(monkeypatch, rmdsl.compiler.task, "compile_task")
        self.coercions = self._wrap(monkeypatch, rmdsl.runs.config, "make_config")
        self.models: list = []
        original = SAC._setup_model

        def setup_model(model, *args, **kwargs):
            self.models.append(model)
            return original(model, *args, **kwargs)

        monkeypatch.setattr(SAC, "_setup_model", setup_model)

    @staticmethod
    def _wrap(monkeypatch, module, name: str) -> list:
        original = getattr(module, name)
        calls: list = []

        def counted(*args, **kwargs):
            calls.append(args)
            return original(*args, **kwargs)

        for mod in list(sys.modules.values()):
            if getattr(mod, "__name__", "").startswith("rmdsl") and getattr(mod, name, None) is original:
                monkeypatch.setattr(mod, name, counted)
        return calls

    def now(self) -> tuple[int, int, int]:
        return len(self.compiles), len(self.coercions), len(self.models)


@pytest.fixture
def task_file(tmp_path) -> Path:
    path = tmp_path / "tasks" / "cheetah1.rm"
    path.parent.mkdir()
    shutil.copy(TASKS / "half_cheetah" / "task1.rm", path)
    return path


def test_rmc_train_and_resume_resolve_the_run_once(tmp_path, task_file, monkeypatch):
    counts = Counts(monkeypatch)
    out = tmp_path / "run"
    flags = [arg for key, value in SETTINGS.items() for arg in ("--set", f"{key}={value}")]
    assert main(["train", str(task_file), "--steps", "300", "--out", str(out), "--no-progress", *flags]) == 0
    assert counts.now() == (1, 1, 1)
    reads: list = []
    original = RunDir.read_config
    monkeypatch.setattr(RunDir, "read_config", lambda self: reads.append(self.path) or original(self))
    assert main(["train", "--resume", str(out), "--steps", "600", "--no-progress"]) == 0
    assert counts.now() == (2, 2, 2)  # the stored config.yaml and task.rm, and the checkpoint's model
    assert len(reads) == 1, reads  # config.yaml read once on --resume
    assert yaml.safe_load((out / "config.yaml").read_text())["total_steps"] == 600


class InlinePool:
    """A sweep backend that runs each job here, so its counts are seen: the job pickled first, as both backends send it.

    Args:
        before_each: Called with each job before it runs.
    """

    name = "inline"

    def __init__(self, before_each=None) -> None:
        self.before_each = before_each
        self.outcomes: list = []

    def free(self) -> int:
        return 1

    def submit(self, job) -> None:
        job = pickle.loads(pickle.dumps(job))
        if self.before_each is not None:
            self.before_each(job)
        self.outcomes.append(execute(job))

    def wait(self, timeout: float) -> list:
        out, self.outcomes = self.outcomes, []
        return out

    def interrupt(self) -> None:
        pass

    def close(self) -> None:
        pass


def write_study(folder: Path, task: Path, steps: int, name: str = "study.yaml") -> Path:
    data = {"tasks": [str(task.relative_to(folder))], "methods": ["sac-crm"], "seeds": 2, "steps": steps,
            "set": dict(SETTINGS), "out": "sweep"}
    path = folder / name
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def sweep(monkeypatch, study: Path, before_each=None):
    pool = InlinePool(before_each)
    monkeypatch.setattr("rmdsl.sweep.runner.make_backend", lambda name, **kw: pool)
    return run_sweep(load_study(study), live=False, stream=io.StringIO())


def test_a_sweep_job_resolves_its_run_once(tmp_path, task_file, monkeypatch):
    counts = Counts(monkeypatch)
    per_job: list[tuple[int, int, int]] = []

    def before_each(job) -> None:
        per_job.append(counts.now())

    def jobs() -> list[tuple[int, ...]]:
        ends = per_job[1:] + [counts.now()]
        return [tuple(b - a for a, b in zip(start, end)) for start, end in zip(per_job, ends)]

    result = sweep(monkeypatch, write_study(tmp_path, task_file, 300), before_each)
    assert len(result.done) == 2 and not result.failed
    assert jobs() == [(1, 1, 1)] * 2
    per_job.clear()
    result = sweep(monkeypatch, write_study(tmp_path, task_file, 600, "longer.yaml"), before_each)
    assert len(result.done) == 2 and not result.failed
    assert jobs() == [(1, 1, 1)] * 2  # resumed: the stored run, and the checkpoint's model


def test_a_sweep_trains_the_text_it_planned_with(tmp_path, task_file, monkeypatch):
    planned = task_file.read_text(encoding="utf-8")
    edited = planned.replace("max_steps", "# edited while the sweep runs\nmax_steps", 1)
    assert edited != planned

    def edit(job) -> None:  # after planning, before the worker runs
        assert job.task_source == planned
        task_file.write_text(edited, encoding="utf-8")

    result = sweep(monkeypatch, write_study(tmp_path, task_file, 300), edit)
    assert len(result.done) == 2 and not result.failed
    for run_id in result.done:
        assert (tmp_path / "sweep" / run_id / "task.rm").read_text(encoding="utf-8") == planned
    # A rerun now sees the edit: the study's text differs from what its runs trained.
    assert main(["sweep", str(tmp_path / "study.yaml")]) == 2


def test_the_one_resolver_of_task_names(tmp_path):
    from rmdsl.compiler.shipped import is_task_id, load_shipped, resolve

    shipped = load_shipped("rmdsl/Point1D-Task1-v0")
    # A registered id: its task and its environment, from one look at the name.
    assert resolve("rmdsl/Point1D-Task1-v0") == (shipped, "rmdsl/PointMass1D-v0")
    # A known text or task is used, never read again: a path need not exist, an id keeps its environment.
    text = shipped.source + "\n# planned\n"
    task, env = resolve("rmdsl/Point1D-Task1-v0", text)
    assert task.source == text and task.filename == shipped.filename and env == "rmdsl/PointMass1D-v0"
    task, env = resolve(tmp_path / "gone.rm", text)
    assert task.source == text and task.filename == str(tmp_path / "gone.rm") and env is None
    assert resolve("rmdsl/Renamed-v0", shipped) == (shipped, None)  # a stored run of an id no longer registered
    # One base for relative paths: the current folder, unless the caller names its own (a study's folder).
    (tmp_path / "rmdsl").mkdir()
    (tmp_path / "rmdsl" / "Point1D-Task1-v0").write_text(shipped.source, encoding="utf-8")
    assert is_task_id("rmdsl/Point1D-Task1-v0") and not is_task_id("rmdsl/Point1D-Task1-v0", base=tmp_path)


def test_a_compiled_task_deep_copies_as_itself():
    task = rmdsl.compiler.task.load_task(TASKS / "half_cheetah" / "task1.rm")
    assert copy.deepcopy(task) is task
    assert copy.deepcopy({"task": task})["task"] is task  # as Gymnasium copies an env's kwargs
