"""benchmarks/tune_hc1.py keeps its search across machines: the storage and the runs' small files, out and back."""

from __future__ import annotations

import contextlib
import importlib.util
import sqlite3
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

ROOT = Path(__file__).resolve().parents[1]
RUN = ROOT / "results" / "eight-tasks" / "half_cheetah_task1" / "sbx-crossq-crm" / "seed1"  # any committed run


def _script():
    spec = importlib.util.spec_from_file_location("tune_hc1", ROOT / "benchmarks" / "tune_hc1.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _search(folder: Path):
    """A search folder as the script sees it: an SQLite storage with one trial row, a trial run, a defaults run."""
    out = folder / "tune" / "hc1"
    tuning = SimpleNamespace(name="hc1", out=out, storage=f"sqlite:///{out / 'study.db'}")
    out.mkdir(parents=True)
    with contextlib.closing(sqlite3.connect(out / "study.db")) as db:
        db.execute("create table trials (number integer, state text, datetime_start text)")  # Optuna's columns
        db.execute("insert into trials values (0, 'COMPLETE', '2026-12-24 14:55:00.000001')")
        db.commit()
    for run in (out / "trials" / "0" / "half_cheetah_task1" / "seed0", folder / "tune" / "hc1-defaults" / "x" / "seed1"):
        run.mkdir(parents=True)
        for name in ("config.yaml", "task.rm", "eval.csv", "episodes.csv"):
            (run / name).write_bytes((RUN / name).read_bytes())
        (run / "checkpoints").mkdir()
        (run / "checkpoints" / "model.zip").write_bytes(b"not evidence")
    return tuning


def _rows(path: Path) -> list:
    with contextlib.closing(sqlite3.connect(path)) as db:
        return db.execute("select number, state from trials").fetchall()


def test_collect_copies_the_storage_and_the_small_files_and_restore_brings_them_back(tmp_path):
    tune = _script()
    tuning = _search(tmp_path / "machine1")
    results = tmp_path / "results"
    tune.collect_search(tuning, results)
    assert _rows(results / "hc1" / "study.db") == [(0, "COMPLETE")]
    trial = results / "hc1" / "trials" / "0" / "half_cheetah_task1" / "seed0"
    assert (trial / "eval.csv").read_bytes() == (RUN / "eval.csv").read_bytes()
    assert not (trial / "checkpoints").exists()  # never models
    assert (results / "hc1-defaults" / "x" / "seed1" / "eval.csv").is_file()
    # A new machine: no search there yet, so it is restored; where one exists, nothing is touched.
    fresh = SimpleNamespace(name="hc1", out=tmp_path / "machine2" / "tune" / "hc1",
                            storage=f"sqlite:///{tmp_path / 'machine2' / 'tune' / 'hc1' / 'study.db'}")
    assert tune.restore_search(fresh, results)
    assert _rows(fresh.out / "study.db") == [(0, "COMPLETE")]
    assert (fresh.out / "trials" / "0" / "half_cheetah_task1" / "seed0" / "eval.csv").is_file()
    # Not the defaults' runs: their sweep would start a run without checkpoints afresh anyway.
    assert not (fresh.out.parent / "hc1-defaults").exists()
    assert not tune.restore_search(fresh, results) and not tune.restore_search(tuning, results)


def test_a_search_in_another_storage_is_not_copied(tmp_path):
    tune = _script()
    tuning = _search(tmp_path / "machine1")
    tuning.storage = "postgresql://user@host/db"
    tune.collect_search(tuning, tmp_path / "results")
    assert not (tmp_path / "results" / "hc1" / "study.db").exists()
    assert (tmp_path / "results" / "hc1" / "trials").is_dir()  # the runs' evidence still is


def test_collect_never_replaces_the_storage_of_another_search(tmp_path):
    tune = _script()
    results = tmp_path / "results"
    tune.collect_search(_search(tmp_path / "machine1"), results)
    # A search started afresh elsewhere (--no-restore): its trial 0 is another trial.
    other = _search(tmp_path / "machine2")
    with contextlib.closing(sqlite3.connect(other.out / "study.db")) as db:
        db.execute("update trials set datetime_start = '2026-12-25 09:00:00.000001'")
        db.commit()
    with pytest.raises(SystemExit, match="holds 1 trial.* that .* lacks .*another search"):
        tune.collect_search(other, results)
    assert _rows(results / "hc1" / "study.db") == [(0, "COMPLETE")]
    # The same search, further on (a restored copy with one more trial), is collected.
    tune.collect_search(_search(tmp_path / "machine3"), results)
    with contextlib.closing(sqlite3.connect(tmp_path / "machine3" / "tune" / "hc1" / "study.db")) as db:
        db.execute("insert into trials values (1, 'RUNNING', '2026-12-24 16:00:00.000001')")
        db.commit()
    tune.collect_search(SimpleNamespace(name="hc1", out=tmp_path / "machine3" / "tune" / "hc1",
                                        storage=f"sqlite:///{tmp_path / 'machine3' / 'tune' / 'hc1' / 'study.db'}"),
                        results)
    assert _rows(results / "hc1" / "study.db") == [(0, "COMPLETE"), (1, "RUNNING")]


def test_a_trial_enqueued_but_not_started_when_collected_is_the_same_trial_once_started(tmp_path):
    tune = _script()
    results = tmp_path / "results"
    waiting = _search(tmp_path / "machine1 #1?")  # and a path a file: URI has to escape
    with contextlib.closing(sqlite3.connect(waiting.out / "study.db")) as db:
        db.execute("update trials set state = 'WAITING', datetime_start = null")
        db.commit()
    tune.collect_search(waiting, results)
    started = _search(tmp_path / "machine2")
    tune.collect_search(started, results)  # not "another search"
    assert _rows(results / "hc1" / "study.db") == [(0, "COMPLETE")]


def test_the_collected_table_reads_the_collected_runs(tmp_path):
    """--collect's table: from the results folder, which keeps what earlier machines' runs reached."""
    from rmdsl.tune import load_tuning
    from rmdsl.tune.optuna_study import open_search

    tune = _script()
    tuning = load_tuning(tune.TUNING, out=tmp_path / "machine" / "tune" / "hc1-crossq-crm")
    open_search(tuning)  # a search with no trial yet, on this machine; no defaults' runs here
    results = tmp_path / "results"
    run = results / f"{tuning.name}-defaults" / "half_cheetah_task1" / tuning.method / "seed1"
    run.mkdir(parents=True)
    rows = ["step,mean_return,min_return,max_return,mean_completions,min_completions,successes,hours",
            "10000,-300,-400,-200,0.0,0,0,0.05", "20000,4000,3500,4500,3.4,3,0,0.1"]
    (run / "eval.csv").write_text("\n".join(rows) + "\n")
    here, there = tune.table(tuning, [1, 2]), tune.table(tuning, [1, 2], results)
    assert "| defaults (eight-tasks recipe) | seed1 | not evaluated yet | - |" in here
    assert "| defaults (eight-tasks recipe) | seed1 | 20k / 0.10 h | 4000 @20k |" in there
    assert "| defaults (eight-tasks recipe) | seed2 | not evaluated yet | - |" in there
