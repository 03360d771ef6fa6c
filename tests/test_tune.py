"""``rmc tune``: a search finds a learning rate that solves a toy task, pruning stops trials that are behind,
a killed search resumes with no trial lost or repeated, and the status, best settings and confirmation.

The learning tests train SAC-CRM on Half-Cheetah task 1 on the 1D point mass
(tiny networks, 150-step episodes: three round trips fit in one). The
settings were chosen so that the outcome is decided by the learning rate and
not by luck, and checked on this machine: with a batch of 64, learning rate
1e-2 solves the task (every evaluation episode makes >= 3 round trips) at
1750 steps and 3e-3 at 2500, while 5e-5 has not left its start area at 2500.
The sampler is seeded, so the trials' learning rates are fixed (Optuna's
RandomSampler with seed 5 draws 5.9e-5, 1.1e-2, 5.2e-5 from [1e-5, 3e-2]).
Training is deterministic for a seed on the CPU.

The resume tests take no gradient step (``learning_starts`` beyond the
budget, as in tests/test_sweep.py): they are about the search's bookkeeping,
at a few seconds a run.
"""

from __future__ import annotations

import csv
import itertools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from rmdsl.cli import main
from rmdsl.runs.config import load_yaml, make_config
from rmdsl.runs.run_dir import RunDir
from rmdsl.tune import load_tuning
from rmdsl.tune.objective import read_evaluations
from rmdsl.tune.optuna_study import open_search
from tests.conftest import ROOT
from tests.test_tune_file import BAD, _bad_text

TASK = "rmdsl/Point1D-Task1-v0"
LEARN = {"net_arch": [32, 32], "tau": 0.02, "learning_starts": 300, "buffer_size": 20000, "max_episode_steps": 150,
         "batch_size": 64, "eval_every": 250, "eval_episodes": 2, "checkpoint_every": 250}
#: No gradient step: the bookkeeping tests' runs only collect experience.
COLLECT = {"net_arch": [16, 16], "learning_starts": 1_000_000, "buffer_size": 3000, "max_episode_steps": 100,
           "eval_every": 500, "eval_episodes": 1, "checkpoint_every": 500}


def write_tuning(folder: Path, **fields) -> Path:
    data = {"tasks": [TASK], "method": "sac-crm", "set": dict(LEARN),
            "space": {"learning_rate": {"log_uniform": [1e-5, 3e-2]}}, "objective": "solved", "steps": 2500,
            "trials": 3, "pruner": "none", "sampler": {"name": "random", "seed": 5}, "out": "search"}
    data.update(fields)
    path = folder / "tuning.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def run_dir(tuning_path: Path, trial: int, seed: int = 0) -> Path:
    return tuning_path.parent / "search" / "trials" / str(trial) / "Point1D-Task1-v0" / f"seed{seed}"


def trials(path: Path) -> list:
    tuning = load_tuning(path)
    return open_search(tuning, create=False).trials()


# -- a search finds a learning rate that solves the task ----------------------------------------
@pytest.fixture(scope="module")
def searched(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tune")
    path = write_tuning(folder)
    assert main(["tune", str(path), "--workers", "2"]) == 0
    return path


def test_a_search_over_the_learning_rate_finds_one_that_solves_the_task(searched):
    found = trials(searched)
    assert [t.state for t in found] == ["complete"] * 3 and sorted(t.number for t in found) == [0, 1, 2]
    budget = 2500
    best = min(found, key=lambda t: t.value)
    worst = max(found, key=lambda t: t.value)
    assert best.value <= budget, found  # steps to solved
    assert worst.value == 2 * budget, found  # never solved: the objective's penalty
    assert best.values["learning_rate"] > 100 * worst.values["learning_rate"]
    # The run directories say the same: the best has an evaluation with >= 3 round trips in every episode.
    best_evals = read_evaluations(run_dir(searched, best.number))
    assert next(e.step for e in best_evals if e.min_completions >= 3) == best.value
    assert not any(e.min_completions >= 3 for e in read_evaluations(run_dir(searched, worst.number)))
    assert (run_dir(searched, worst.number) / "final_model.zip").is_file()  # the worst trained its whole budget


def test_a_run_stops_at_its_first_solved_evaluation_with_a_checkpoint(searched):
    # Its value (steps to solved) is settled there: the rest of the budget would change nothing. With the solved
    # objective the trials' runs train with stop_when_solved, so training itself ends at that evaluation, done.
    best = min(trials(searched), key=lambda t: t.value)
    run = run_dir(searched, best.number)
    evals = read_evaluations(run)
    assert next(e.step for e in evals if e.min_completions >= 3) == best.value == evals[-1].step < 2500
    assert RunDir(run).read_config()["stop_when_solved"] is True
    assert (run / "final_model.zip").is_file()
    assert RunDir(run).latest_checkpoint().name == f"step-{int(best.value):09d}"


def test_a_settled_trial_reports_its_value_up_to_the_budget_for_the_pruners(searched):
    # A pruner leaves out trials without a value at the step it compares: the settled value stands in for
    # the evaluations the run no longer made, as the full run would have reported it.
    best = min(trials(searched), key=lambda t: t.value)
    assert max(best.intermediate) == 2500
    assert all(best.intermediate[k] == best.value for k in best.intermediate if k >= best.value)


def test_status_lists_every_trial(searched, capsys):
    assert main(["tune", str(searched), "--status"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    rows = [ln.split() for ln in lines[2:5]]
    assert [r[0] for r in rows] == ["0", "1", "2"] and all(r[1] == "complete" for r in rows), out
    steps = {int(r[0]): int(r[2].split("/")[0]) for r in rows}
    assert all(r[2].endswith("/2500") for r in rows), out
    for t in trials(searched):  # unsolved ones train the budget; a solved one stopped where it was solved
        assert (steps[t.number] == 2500) if t.value == 5000 else (t.value <= steps[t.number] <= 2500), (t, out)
    assert min(steps.values()) < 2500, out
    assert "3 trials (3 of 3 finished): 3 complete" in out and "best: trial " in out


def test_the_best_settings_are_a_config_rmc_train_takes(searched, tmp_path, capsys):
    best = tmp_path / "best.yaml"
    assert main(["tune", str(searched), "--best", "-o", str(best)]) == 0
    found = min(trials(searched), key=lambda t: t.value)
    config = make_config(load_yaml(best), {"task": TASK})
    assert config.learning_rate == pytest.approx(found.values["learning_rate"], rel=1e-12)
    assert (config.algo, config.method, config.batch_size, config.net_arch) == ("sac", "crm", 64, [32, 32])
    assert f"# Trial {found.number}: solved " in best.read_text()
    # rmc train reads it (a zero-step check would still train; --help-level parsing is enough here):
    assert main(["train", TASK, "--config", str(best), "--steps", "1", "--out", str(tmp_path / "run"),
                 "--no-progress", "--set", "learning_starts=10", "--set", "eval_every=0"]) == 0
    capsys.readouterr()


def test_the_report_has_the_table_the_best_settings_and_figures(searched, tmp_path, capsys):
    out = tmp_path / "report"
    assert main(["tune", str(searched), "--report", str(out)]) == 0
    for name in ("trials.csv", "trials.md", "best.yaml", "summary.md", "history.png", "history.svg",
                 "intermediate.png", "intermediate.svg", "importances.png", "importances.svg"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    rows = (out / "trials.csv").read_text().splitlines()
    assert rows[0].startswith("trial,state,solved,") and len(rows) == 4
    summary = (out / "summary.md").read_text()
    assert "![optimisation history](history.svg)" in summary and "| learning_rate | 1.000 |" in summary
    # A trial's runs are ordinary run directories: rmc report reads them.
    assert main(["report", str(run_dir(searched, 0).parent.parent), "-o", str(tmp_path / "trial0")]) == 0
    capsys.readouterr()


def test_a_rerun_of_a_finished_search_trains_nothing(searched, capsys):
    before = sorted(p.name for p in run_dir(searched, 0).joinpath("checkpoints").iterdir())
    assert main(["tune", str(searched)]) == 0
    assert "3/3 trials finished (0 complete and 0 pruned by this run)" in capsys.readouterr().err
    assert sorted(p.name for p in run_dir(searched, 0).joinpath("checkpoints").iterdir()) == before


# -- pruning -----------------------------------------------------------------------------------------
def test_pruning_stops_a_trial_that_is_behind_with_a_checkpoint(tmp_path, capsys):
    # Trial 0 (lr 1e-2) returns ~988 at 1000 steps (one round trip); trial 1 (lr 1e-6) has learned nothing:
    # the median pruner (after 1 finished trial, from 900 steps) stops it at 1000 of its 1500.
    path = write_tuning(tmp_path, steps=1500, trials=2, objective="final",
                        pruner={"name": "median", "startup_trials": 1, "warmup_steps": 900},
                        space={"learning_rate": {"log_uniform": [1e-6, 3e-2]}},
                        enqueue=[{"learning_rate": 1e-2}, {"learning_rate": 1e-6}])
    assert main(["tune", str(path), "--workers", "1"]) == 0
    err = capsys.readouterr().err
    first, second = trials(path)
    assert (first.state, second.state) == ("complete", "pruned"), err
    assert second.pruned_at == 1000 and max(second.intermediate) == 1000, second
    assert second.intermediate[1000] < first.intermediate[1000]
    pruned = RunDir(run_dir(path, 1))
    stopped = int(pruned.latest_checkpoint().name.split("-")[1])
    assert 1000 <= stopped < 1500, stopped  # it stopped early, and saved a checkpoint where it stopped
    assert not (pruned.path / "final_model.zip").exists()
    assert (run_dir(path, 0) / "final_model.zip").is_file()
    assert "trial 1 pruned at step 1000" in err
    assert main(["tune", str(path), "--status"]) == 0
    assert "pruned" in capsys.readouterr().out


# -- a killed search resumes with no trial lost or repeated ------------------------------------------------
def _wait(predicate, proc, timeout: float = 240.0) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if predicate():
            return
        if proc.poll() is not None:
            raise AssertionError(proc.communicate()[0].decode())
        time.sleep(0.05)
    proc.kill()
    raise AssertionError("timed out")


def _checkpoint(run: Path) -> int:
    ckpt = RunDir(run).latest_checkpoint() if run.is_dir() else None
    return int(ckpt.name.split("-")[1]) if ckpt is not None else 0


def _tune(path: Path) -> subprocess.Popen:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-m", "rmdsl", "tune", str(path), "--workers", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, cwd=ROOT)


def _worker_gone(path: Path, trial: int, timeout: float = 120.0) -> None:
    """Waits until the worker of trial's run has ended (it checkpoints by itself when its driver dies)."""
    beat_file = path.parent / "search" / ".tune" / "heartbeats" / "trials" / str(trial) / "Point1D-Task1-v0" / "seed0.json"
    deadline = time.time() + timeout
    while time.time() < deadline:
        beat = json.loads(beat_file.read_text()) if beat_file.is_file() else {}
        pid = beat.get("pid")
        if "ended" in beat or not pid:
            return
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.1)
    raise AssertionError(f"the worker of trial {trial} is still running")


def test_an_interrupted_and_a_killed_search_resume_with_no_trial_lost_or_repeated(tmp_path, capsys):
    # Collecting only (300 to 3000 steps/s on 2-core machines): no run finishes between its first checkpoint
    # and the signal, which reaches the worker within a second (the driver polls at 0.5 s, the worker at 0.2 s).
    total = 8000
    path = write_tuning(tmp_path, set=dict(COLLECT), steps=total, trials=3, objective="final",
                        sampler={"name": "random", "seed": 0})
    # Ctrl-C while trial 1 trains: its run checkpoints, the search exits 130, trial 1 stays resumable.
    proc = _tune(path)
    try:
        _wait(lambda: _checkpoint(run_dir(path, 1)) >= 500, proc)
        proc.send_signal(signal.SIGINT)
        output = proc.communicate(timeout=120)[0].decode()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, output
    assert "Traceback" not in output and "resume with: rmc tune" in output, output
    states = [(t.number, t.state) for t in trials(path)]
    assert states == [(0, "complete"), (1, "running")], (states, output)
    assert main(["tune", str(path), "--status"]) == 0
    assert "interrupted" in capsys.readouterr().out
    lr1 = trials(path)[1].values["learning_rate"]

    # A kill of the driver while trial 1 (resumed) or trial 2 trains: its worker checkpoints by itself.
    proc = _tune(path)
    try:
        _wait(lambda: _checkpoint(run_dir(path, 2)) >= 500, proc)
        proc.kill()
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    _worker_gone(path, 2)
    assert [t.state for t in trials(path)] == ["complete", "complete", "running"]

    assert main(["tune", str(path), "--workers", "1"]) == 0
    err = capsys.readouterr().err
    assert "trial 2 resumed" in err, err
    found = trials(path)
    assert [(t.number, t.state) for t in found] == [(0, "complete"), (1, "complete"), (2, "complete")]
    assert found[1].values["learning_rate"] == lr1  # resumed, not drawn again
    assert len({t.values["learning_rate"] for t in found}) == 3  # three different trials
    for t in (1, 2):
        run = run_dir(path, t)
        log = (path.parent / "search" / ".tune" / "logs" / "trials" / str(t) / "Point1D-Task1-v0" / "seed0.log").read_text()
        assert "resuming from checkpoint" in log, log  # the same run directory, continued
        with (run / "episodes.csv").open(newline="") as f:
            rows = list(csv.DictReader(f))
        # No step lost or trained twice: episodes numbered 1..n, each row's step the sum of the lengths so far.
        assert [int(r["episode"]) for r in rows] == list(range(1, len(rows) + 1))
        assert [int(r["step"]) for r in rows] == list(itertools.accumulate(int(r["length"]) for r in rows))
        assert _checkpoint(run) == total and (run / "final_model.zip").is_file()
    assert sorted(p.name for p in (path.parent / "search" / "trials").iterdir()) == ["0", "1", "2"]

    # --confirm: the best trial again on a fresh seed (1), ranked; --best then names it.
    assert main(["tune", str(path), "--confirm", "1", "--top", "1"]) == 0
    out = capsys.readouterr().out
    assert "confirmed on seeds 1" in out
    confirm_run = path.parent / "search" / "confirm"
    assert len(list(confirm_run.glob("*/Point1D-Task1-v0/seed1/final_model.zip"))) == 1
    record = open_search(load_tuning(path), create=False).confirmed()
    assert record["seeds"] == [1] and len(record["ranking"]) == 1
    assert main(["tune", str(path), "--best"]) == 0
    assert "Confirmed first on the fresh seeds 1" in capsys.readouterr().out


# -- mistakes ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["unknown key", "bound outside the rule", "a combination rmc train refuses"])
def test_bad_tuning_files_exit_2_at_file_line(tmp_path, capsys, name):
    change, line, message = BAD[name]
    path = tmp_path / "t.yaml"
    path.write_text(_bad_text(change), encoding="utf-8")
    assert main(["tune", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"{path}:{line}:" in err and message in err and "Traceback" not in err, err


def test_a_search_made_from_another_tuning_file_is_refused(tmp_path, capsys):
    path = write_tuning(tmp_path, set=dict(COLLECT), steps=1000)
    open_search(load_tuning(path))  # the study exists, no trial yet
    path = write_tuning(tmp_path, set=dict(COLLECT), steps=1000, space={"learning_rate": {"log_uniform": [1e-4, 1e-2]}})
    assert main(["tune", str(path)]) == 2
    err = capsys.readouterr().err
    assert "was made from another tuning file" in err and "space:" in err and "Traceback" not in err, err


def test_status_before_any_search_is_an_error(tmp_path, capsys):
    path = write_tuning(tmp_path, set=dict(COLLECT), steps=1000)
    assert main(["tune", str(path), "--status"]) == 2
    assert "no search 'tuning'" in capsys.readouterr().err


def test_flags_that_do_not_go_together(tmp_path, capsys):
    path = write_tuning(tmp_path, set=dict(COLLECT), steps=1000)
    for argv, message in ((["-o", "x.yaml"], "-o/--output applies to --best"), (["--top", "2"], "--top applies to --confirm"),
                          (["--address", "auto"], "--address applies to --backend ray only"),
                          (["--confirm", "0"], "--confirm must be an integer in [1, 1000], got '0'")):
        assert main(["tune", str(path), *argv]) == 2
        assert message in capsys.readouterr().err


def test_failing_trials_are_told_failed_and_the_search_stops_after_three_in_a_row(tmp_path, capsys):
    # batch_size above what a 500-transition buffer can give (x 2 machine states): rmc train refuses it when the
    # run is built, which a tuning file cannot know (it depends on the task); a retry cannot help.
    path = write_tuning(tmp_path, set=dict(COLLECT, buffer_size=500), steps=1000, trials=4,
                        space={"batch_size": {"int": [64, 100_000], "log": True}},
                        enqueue=[{"batch_size": 50_000}, {"batch_size": 60_000}, {"batch_size": 70_000}])
    assert main(["tune", str(path), "--workers", "1"]) == 1
    err = capsys.readouterr().err
    assert "3 trials failed in a row" in err and "Traceback" not in err, err
    found = trials(path)
    assert [t.state for t in found] == ["failed"] * 3, found
    assert all("batch_size" in t.error for t in found), [t.error for t in found]
    assert main(["tune", str(path), "--status"]) == 0
    assert "failed trial 0: " in capsys.readouterr().out


def test_without_optuna_rmc_tune_names_the_extra_and_writes_nothing(tmp_path):
    path = write_tuning(tmp_path, set=dict(COLLECT), steps=1000)
    code = ("import sys; sys.modules['optuna'] = None\n"  # as if it were not installed: importing it fails
            "from rmdsl.cli import main; sys.exit(main(sys.argv[1:]))")
    proc = subprocess.run([sys.executable, "-c", code, "tune", str(path)], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2, proc.stderr
    assert 'comes with the \'tune\' extra: pip install "rmdsl[tune]"' in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "search").exists()
