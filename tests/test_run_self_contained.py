"""Run directories are self-contained: eval and resume use RUN/task.rm, not the task file.

A run trained on a relative task path is evaluated and resumed from another
folder, after its task file was deleted or replaced by a different task; a
run of a registered id still resumes (its environment override comes from
``config.task``).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from rmdsl.cli import main
from rmdsl.runs.run_dir import RunDir
from rmdsl.resources import data_path
from tests.test_train import FAST as TRAIN_FAST

FAST = [*TRAIN_FAST, "--set", "checkpoint_every=100", "--set", "eval_every=0"]


@pytest.fixture(scope="module")
def pristine(tmp_path_factory) -> Path:
    """A 300-step run trained on ``task.rm`` given relative to its folder (a copy of Point1D task 1)."""
    base = tmp_path_factory.mktemp("selfcontained")
    src = base / "src"
    src.mkdir()
    shutil.copy(data_path("tasks", "half_cheetah/task1.rm"), src / "task.rm")
    out = base / "run"
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(src)
        code = main(["train", "task.rm", "--env-id", "rmdsl/PointMass1D-v0", "--steps", "300",
                     "--no-progress", "--out", str(out), *FAST])
    assert code == 0
    assert RunDir(out).read_config()["task"] == "task.rm"
    return base


@pytest.fixture
def moved(pristine, tmp_path, monkeypatch) -> Path:
    """A copy of the run, with the current folder elsewhere (no task.rm there)."""
    shutil.copytree(pristine, tmp_path / "copy")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    return tmp_path / "copy"


def _ok(argv, capsys) -> str:
    capsys.readouterr()
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 0, err
    assert "error" not in err and "damaged" not in err, err
    return err


def test_eval_and_resume_from_another_folder(moved, capsys):
    run = moved / "run"
    _ok(["eval", str(run), "--episodes", "1"], capsys)
    _ok(["train", "--resume", str(run), "--steps", "400", "--no-progress"], capsys)
    assert RunDir(run).checkpoint_dirs()[0].name == "step-000000400"


def test_task_file_deleted(moved, capsys):
    (moved / "src" / "task.rm").unlink()
    run = moved / "run"
    _ok(["eval", str(run), "--episodes", "1"], capsys)
    _ok(["train", "--resume", str(run), "--steps", "400", "--no-progress"], capsys)


def test_task_file_replaced_by_another_task(moved, monkeypatch, capsys):
    # Task 5 has another machine (other shapes): the stored text must be used.
    shutil.copy(data_path("tasks", "half_cheetah/task5.rm"), moved / "src" / "task.rm")
    monkeypatch.chdir(moved / "src")
    run = moved / "run"
    _ok(["eval", str(run), "--episodes", "1"], capsys)
    _ok(["train", "--resume", str(run), "--steps", "400", "--no-progress"], capsys)
    assert RunDir(run).read_task().source == (moved.parent / "copy" / "run" / "task.rm").read_text(encoding="utf-8")


def test_registered_id_run_resumes(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "rmdsl/Point1D-Task1-v0", "--steps", "200", "--no-progress", "--out", str(out), *FAST]) == 0
    _ok(["train", "--resume", str(out), "--steps", "300", "--no-progress"], capsys)
    _ok(["eval", str(out), "--episodes", "1"], capsys)


def test_eval_without_a_usable_model_exits_2(moved, capsys):
    run = moved / "run"
    (run / "final_model.zip").write_bytes(b"not a zip")
    for ckpt in RunDir(run).checkpoint_dirs():
        (ckpt / "model.zip").write_bytes(b"not a zip")
    capsys.readouterr()
    assert main(["eval", str(run), "--episodes", "1"]) == 2
    assert "no usable model" in capsys.readouterr().err
