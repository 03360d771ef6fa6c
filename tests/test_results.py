"""The committed evidence under results/: its tables are what rmc report and time_to_solve.py make from its runs.

Each ``results/<study>/`` holds the small files of a study's runs (no
models), ``report/`` (``rmc report results/<study> -o results/<study>/report``)
and ``time_to_solve.md`` (its first line is the command that made it). A
fresh clone regenerates both; these tests check that the committed ones
are exactly what the committed runs give.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest

from rmdsl.cli import main
from rmdsl.report.runs import find_runs
from tests.conftest import ROOT

STUDIES = sorted(p.parent.parent.relative_to(ROOT) for p in (ROOT / "results").glob("*/report/summary.csv"))


def test_results_exist():
    assert STUDIES, "no committed study under results/"


@pytest.mark.parametrize("study", STUDIES, ids=str)
def test_the_committed_report_is_what_rmc_report_makes(study, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)  # the report names the folder it was made from, as given
    assert main(["report", str(study), "-o", str(tmp_path)]) == 0
    for name in ("summary.csv", "summary.md", "curves.csv"):
        assert (tmp_path / name).read_text() == (ROOT / study / "report" / name).read_text(), name


@pytest.mark.parametrize("study", STUDIES, ids=str)
def test_the_committed_time_to_solve_table_is_what_the_script_makes(study):
    committed = (ROOT / study / "time_to_solve.md").read_text()
    command = re.fullmatch(r"<!-- python (\S+) (.*) -->", committed.splitlines()[0])
    assert command, "time_to_solve.md starts with the command that made it"
    out = subprocess.run([sys.executable, command.group(1), *command.group(2).split()], cwd=ROOT, capture_output=True,
                         text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)), check=True).stdout
    assert out == committed.split("\n", 1)[1]


@pytest.mark.parametrize("study", STUDIES, ids=str)
def test_only_small_files_are_committed(study):
    allowed = {"config.yaml", "task.rm", "versions.yaml", "episodes.csv", "eval.csv"}
    for run in find_runs(ROOT / study):
        assert {p.name for p in run.iterdir()} <= allowed, run
        assert sum(p.stat().st_size for p in run.iterdir()) < 4_000_000, run


SKILL_RUNS = sorted(p.parent for p in (ROOT / "results" / "skills").glob("*/config.yaml"))


@pytest.mark.parametrize("run", SKILL_RUNS, ids=lambda p: p.name)
def test_skill_runs_commit_only_their_small_files_and_are_skill_runs(run):
    # rmc skills runs (issue 21): their logs, never models, buffers or TensorBoard files.
    from rmdsl.runs.run_dir import RunDir
    from rmdsl.runs.skill_config import is_skill_config

    assert {p.name for p in run.iterdir()} <= {"config.yaml", "task.rm", "versions.yaml", "episodes.csv", "eval.csv"}
    assert sum(p.stat().st_size for p in run.iterdir()) < 4_000_000, run
    assert is_skill_config(RunDir(run).read_config()), run
    assert RunDir(run).read_rows("eval.csv"), run
