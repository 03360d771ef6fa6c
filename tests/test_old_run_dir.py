"""Run directories written by an earlier rmdsl still resume, evaluate, report and sweep.

``tests/data/old_run_v1/`` (see its README) is a run made by ``rmc train``
before the run-resolution changes of issue 18, committed as it was written,
with the study whose sweep makes the same run. Each test works on a copy, laid
out as that study's sweep directory.
"""

from __future__ import annotations

import csv
import io
import shutil
from pathlib import Path

import pytest
import yaml

from rmdsl.cli import main
from rmdsl.runs.run_dir import RunDir
from rmdsl.sweep import load_study, run_sweep
from tests.conftest import ROOT

OLD = ROOT / "tests" / "data" / "old_run_v1"
#: What the old run was made for.
STEPS = 600


@pytest.fixture
def old_run(tmp_path) -> Path:
    """A copy of the old run at its place in the study's sweep directory (``tmp_path/sweep``)."""
    shutil.copy(OLD / "study.yaml", tmp_path / "study.yaml")
    (run_id,) = [r.id for r in load_study(tmp_path / "study.yaml").runs]
    run = tmp_path / "sweep" / run_id
    shutil.copytree(OLD / "run", run)
    return run


def episode_rows(run: Path) -> list[dict]:
    with (run / "episodes.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def assert_trained_to(run: Path, steps: int) -> None:
    """Checkpointed and final at ``steps``; episodes numbered 1..n, each row's step the lengths so far."""
    assert RunDir(run).latest_checkpoint().name == f"step-{steps:09d}"
    assert (run / "final_model.zip").is_file()
    assert yaml.safe_load((run / "config.yaml").read_text())["total_steps"] == steps
    rows = episode_rows(run)
    assert [int(r["episode"]) for r in rows] == list(range(1, len(rows) + 1))
    so_far = 0
    for r in rows:
        so_far += int(r["length"])
        assert int(r["step"]) == so_far
    assert so_far <= steps


def test_the_fixture_is_the_old_run():
    assert (OLD / "run" / "task.rm").is_file() and not (OLD / "run" / "tb").exists()
    assert sum(p.stat().st_size for p in OLD.rglob("*") if p.is_file()) < 1 << 20
    assert_trained_to(OLD / "run", STEPS)


def test_an_old_run_resumes_to_more_steps(old_run, capsys):
    assert main(["train", "--resume", str(old_run), "--steps", "900", "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert f"resuming from checkpoint step-{STEPS:09d}" in err and "done at step 900" in err
    assert_trained_to(old_run, 900)
    assert [int(r["step"]) for r in csv.DictReader((old_run / "eval.csv").open())] == [300, 600, 900]


def test_an_old_run_is_evaluated(old_run, capsys):
    assert main(["eval", str(old_run), "--episodes", "2"]) == 0
    out = capsys.readouterr().out
    assert "final_model.zip" in out and "return:" in out and "episodes:    2" in out


def test_an_old_run_is_reported(old_run, tmp_path, capsys):
    rep = tmp_path / "rep"
    assert main(["report", str(tmp_path / "sweep"), "-o", str(rep), "--window", "2"]) == 0
    assert "1 runs, 1 task(s), 1 method(s)" in capsys.readouterr().out
    with (rep / "summary.csv").open(newline="") as f:
        (row,) = list(csv.DictReader(f))
    assert row["method"] == "sac-crm"
    assert (rep / "summary.md").stat().st_size > 0


def test_a_sweep_over_an_old_run_sees_it_done_and_trains_it_on(old_run, tmp_path, capsys):
    study = tmp_path / "study.yaml"
    assert main(["sweep", str(study), "--status"]) == 0
    (row,) = capsys.readouterr().out.splitlines()[1:-1]
    assert row.split()[1:3] == ["done", f"{STEPS}/{STEPS}"]
    # The same study asking for more steps resumes it.
    longer = tmp_path / "longer.yaml"
    longer.write_text(study.read_text().replace(f"steps: {STEPS}", "steps: 900"), encoding="utf-8")
    result = run_sweep(load_study(longer), workers=1, live=False, stream=io.StringIO())
    assert result.done == [old_run.relative_to(tmp_path / "sweep").as_posix()] and not result.failed
    assert_trained_to(old_run, 900)
