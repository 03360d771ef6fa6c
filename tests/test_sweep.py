"""``rmc sweep`` on the local backend: each run made once at its path, reruns skip and resume, Ctrl-C, changes, crashes.

The runs here take no gradient step (``learning_starts`` beyond the step
budget): these tests are about running a grid — paths, idempotence,
checkpoint and resume, logs, retries — not about learning, which
``tests/test_learning.py`` covers; it keeps a run at a second or two on a
loaded machine. The checks are computed from the definitions: the run paths
from the labels, the step of every ``episodes.csv`` row from the lengths of
the episodes before it.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from rmdsl.cli import main
from rmdsl.runs.run_dir import RunDir
from rmdsl.sweep import load_study, run_sweep
from rmdsl.sweep.layout import SweepLayout
from rmdsl.sweep.plan import RESUME, differences, plan_study
from tests.conftest import ROOT
from tests.sweep_crash_env import task_text

FAST = {
    "net_arch": [32, 32],
    "learning_starts": 1_000_000,  # no gradient steps: see the module docstring
    "max_episode_steps": 100,
    "buffer_size": 10_000,
    "eval_every": 0,
    "checkpoint_every": 200,
}
TASK = "rmdsl/Point1D-Task1-v0"


def write_study(folder: Path, name: str = "study.yaml", **fields) -> Path:
    data = {"tasks": [TASK], "methods": ["sac-crm", "sac-cross"], "seeds": 2, "steps": 600, "set": dict(FAST), "out": "runs"}
    data.update(fields)
    path = folder / name
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def sweep(path: Path, **kw):
    return run_sweep(load_study(path), live=False, stream=io.StringIO(), **kw)


def episodes(run: Path) -> list[dict]:
    with (run / "episodes.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def assert_no_gap_or_repeat(run: Path, total: int) -> None:
    """Episodes numbered 1..n; each row's step is the sum of the lengths so far (every step in one row)."""
    rows = episodes(run)
    assert [int(r["episode"]) for r in rows] == list(range(1, len(rows) + 1))
    so_far = 0
    for r in rows:
        so_far += int(r["length"])
        assert int(r["step"]) == so_far, (run, r)
    assert so_far <= total
    ckpt = RunDir(run).latest_checkpoint()
    assert ckpt.name == f"step-{total:09d}" and (run / "final_model.zip").is_file()
    with open(ckpt / "replay_buffer.pkl", "rb") as f:
        buf = pickle.load(f)
    assert buf.pos == total and not buf.full  # every real transition once: none lost, none doubled


EXPECTED = [f"Point1D-Task1-v0/{m}/seed{s}" for m in ("sac-crm", "sac-cross") for s in (0, 1)]


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """A 4-run study made with 2 workers."""
    folder = tmp_path_factory.mktemp("sweep")
    path = write_study(folder)
    result = sweep(path, workers=2)
    return path, folder / "runs", result


def test_every_run_is_made_once_at_its_path(made):
    _, out, result = made
    assert sorted(result.done) == sorted(EXPECTED) and not result.failed and not result.interrupted
    assert sorted(str(p.relative_to(out)) for p in out.glob("*/*/*") if ".sweep" not in p.parts) == sorted(EXPECTED)
    pids = set()
    for run_id in EXPECTED:
        run = out / run_id
        config = yaml.safe_load((run / "config.yaml").read_text())
        algo, method = run_id.split("/")[1].split("-")
        assert (config["task"], config["algo"], config["method"]) == (TASK, algo, method)
        assert config["seed"] == int(run_id[-1]) and config["total_steps"] == 600 and config["torch_threads"] == 1
        assert_no_gap_or_repeat(run, 600)
        beat = json.loads(SweepLayout(out).heartbeat(run_id).read_text())
        assert beat["outcome"] == "done"
        pids.add(beat["pid"])
        assert "done at step 600" in SweepLayout(out).log(run_id).read_text()
    assert len(pids) == 2  # two worker processes, each making two runs
    assert result.train_seconds > 0 and result.seconds > 0


def test_a_rerun_skips_finished_runs(made, capsys):
    path, out, _ = made

    def snapshot():
        return {r: ((out / r / "episodes.csv").read_bytes(), sorted(p.name for p in (out / r / "checkpoints").iterdir()),
                    (out / r / "final_model.zip").stat().st_mtime_ns) for r in EXPECTED}

    before = snapshot()
    result = sweep(path, workers=2)
    assert result.done == [] and sorted(result.skipped) == sorted(EXPECTED) and result.jobs == 0
    assert main(["sweep", str(path)]) == 0
    assert "all 4 runs" in capsys.readouterr().err
    assert snapshot() == before  # not one new row, checkpoint or model


def test_status_after_a_sweep(made, capsys):
    path, _, _ = made
    assert main(["sweep", str(path), "--status"]) == 0
    out = capsys.readouterr().out
    rows = {ln.split()[0]: ln.split() for ln in out.splitlines()[1:-1]}
    assert sorted(rows) == sorted(EXPECTED)
    for cells in rows.values():
        assert cells[1] == "done" and cells[2] == "600/600"
    assert out.splitlines()[-1] == "4 runs: 4 done, 0 running, 0 pending, 0 failed"


def test_a_changed_setting_is_an_error_naming_the_run_and_the_key(made, capsys):
    path, _, _ = made
    folder = path.parent
    changed = write_study(folder, "changed.yaml", methods=["sac-crm", {"name": "sac-cross", "set": {"gamma": 0.9}}])
    assert main(["sweep", str(changed)]) == 2
    err = capsys.readouterr().err
    for seed in (0, 1):
        assert f"Point1D-Task1-v0/sac-cross/seed{seed}: gamma is 0.99 in the run, the study now says 0.9" in err
    assert "sac-crm/seed" not in err
    shorter = write_study(folder, "shorter.yaml", steps=400)
    assert main(["sweep", str(shorter)]) == 2
    assert "total_steps is 600 in the run, the study now says 400" in capsys.readouterr().err
    # An edited task file is a change of the task's text, named as such.
    spec = load_study(path).runs[0]
    edited = dataclasses.replace(spec, task_source=spec.task_source + "\n# edited\n")
    (line,) = differences(edited, folder / "runs" / spec.id)
    assert line.startswith(f"{spec.id}: task: the run's task.rm differs from the text of {TASK}")
    # Training longer is no change: every run would resume from its last checkpoint.
    longer = write_study(folder, "longer.yaml", steps=800)
    plan = plan_study(load_study(longer))
    assert {p.action for p in plan} == {RESUME} and {p.steps for p in plan} == {600}


def _wait(predicate, proc, timeout: float = 180.0) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if predicate():
            return
        if proc.poll() is not None:
            raise AssertionError(proc.communicate()[0].decode())
        time.sleep(0.05)
    proc.kill()
    raise AssertionError("timed out")


def _checkpoint_step(run: Path) -> int:
    ckpt = RunDir(run).latest_checkpoint()
    return int(ckpt.name.split("-")[1]) if ckpt is not None else 0


def test_ctrl_c_checkpoints_every_running_run_and_a_rerun_resumes_them(tmp_path, capsys):
    # Long enough that neither run can finish between its first checkpoint and the Ctrl-C
    # (collecting without gradient steps runs at hundreds of steps/s on an idle machine).
    total = 6000
    path = write_study(tmp_path, methods=["sac-crm"], steps=total, set=dict(FAST, checkpoint_every=100))
    out = tmp_path / "runs"
    runs = [out / f"Point1D-Task1-v0/sac-crm/seed{s}" for s in (0, 1)]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.Popen([sys.executable, "-m", "rmdsl", "sweep", str(path), "--workers", "2", "--no-progress"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, cwd=ROOT)
    try:
        _wait(lambda: all(_checkpoint_step(r) >= 100 for r in runs), proc)
        assert main(["sweep", str(path), "--status"]) == 0  # from "another shell", while it runs
        status = capsys.readouterr().out
        assert "1 running" in status.splitlines()[-1] or "2 running" in status.splitlines()[-1], status
        proc.send_signal(signal.SIGINT)
        output = proc.communicate(timeout=120)[0].decode()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, output
    assert "Traceback" not in output and output.count("checkpoint saved") == 2, output
    stopped = {}
    for run in runs:
        stopped[run] = _checkpoint_step(run)
        assert 100 <= stopped[run] < total and not (run / "final_model.zip").exists()
    assert main(["sweep", str(path), "--status"]) == 0
    status = capsys.readouterr().out
    assert status.splitlines()[-1] == "2 runs: 0 done, 0 running, 2 pending, 0 failed"
    for run in runs:
        assert f"{stopped[run]}/{total}" in status

    result = sweep(path, workers=2)
    assert sorted(result.done) == [f"Point1D-Task1-v0/sac-crm/seed{s}" for s in (0, 1)] and not result.failed
    for run in runs:
        assert_no_gap_or_repeat(run, total)
        log = SweepLayout(out).log(str(run.relative_to(out))).read_text()
        assert f"resuming from checkpoint step-{stopped[run]:09d}" in log
    assert sorted(str(p.relative_to(out)) for p in out.glob("*/*/*") if ".sweep" not in p.parts) == \
        [f"Point1D-Task1-v0/sac-crm/seed{s}" for s in (0, 1)]


def test_a_crashing_run_is_retried_then_failed_with_its_log_and_the_others_go_on(tmp_path, capsys):
    (tmp_path / "tasks").mkdir()
    # The env raises at its 150th step: after the checkpoint at 100, so the retry resumes there (and crashes again).
    (tmp_path / "tasks" / "crash.rm").write_text(task_text(150))
    settings = dict(FAST, checkpoint_every=100)
    methods = ["sac-crm", {"name": "sac-cross", "set": {"batch_size": 100_000}}]  # larger than the buffer: refused
    path = write_study(tmp_path, tasks=[TASK, "tasks/crash.rm"], methods=methods, seeds=1, steps=300, set=settings, retries=1)
    assert main(["sweep", str(path), "--workers", "2", "--no-progress"]) == 1
    err = capsys.readouterr().err
    out = tmp_path / "runs"
    crash, refused = "tasks_crash/sac-crm/seed0", "Point1D-Task1-v0/sac-cross/seed0"
    assert_no_gap_or_repeat(out / "Point1D-Task1-v0/sac-crm/seed0", 300)
    state = json.loads((out / ".sweep/state.json").read_text())["runs"]
    assert state["Point1D-Task1-v0/sac-crm/seed0"]["state"] == "done"
    assert state[crash] == {"state": "failed", "attempts": 2, "error": state[crash]["error"]}
    assert "RuntimeError: planted crash at step 150" in state[crash]["error"] and "after 2 attempts" in state[crash]["error"]
    for run_id in (refused, "tasks_crash/sac-cross/seed0"):
        assert state[run_id]["state"] == "failed" and state[run_id]["attempts"] == 1  # retrying cannot help
        assert "batch_size must be at most" in state[run_id]["error"]
    log = SweepLayout(out).log(crash).read_text()
    assert log.count("RuntimeError: planted crash at step 150") == 2 and "resuming from checkpoint step-000000100" in log
    assert f"FAILED {crash}" in err and f"last lines of {SweepLayout(out).log(crash)}" in err
    assert "planted crash" in err.split(f"FAILED {crash}")[1]  # the log's tail is shown with the failure
    assert main(["sweep", str(path), "--status"]) == 0
    status = capsys.readouterr().out
    assert status.splitlines()[-4] == "4 runs: 1 done, 0 running, 0 pending, 3 failed"
    assert f"failed {crash}: RuntimeError: planted crash at step 150" in status


def test_only_makes_the_matching_runs_and_refuses_a_pattern_matching_none(tmp_path, capsys):
    path = write_study(tmp_path)
    assert main(["sweep", str(path), "--only", "*/sac-cross/seed1", "--no-progress", "--workers", "1"]) == 0
    made_runs = sorted(str(p.relative_to(tmp_path / "runs")) for p in (tmp_path / "runs").glob("*/*/*") if ".sweep" not in p.parts)
    assert made_runs == ["Point1D-Task1-v0/sac-cross/seed1"]
    capsys.readouterr()
    assert main(["sweep", str(path), "--only", "*/ppo-crm/*"]) == 2
    err = capsys.readouterr().err
    assert "--only '*/ppo-crm/*' matches no run" in err and "Point1D-Task1-v0/sac-crm/seed0" in err


def test_a_finished_run_whose_checkpoints_were_deleted_is_finished(tmp_path, capsys):
    import shutil

    path = write_study(tmp_path)
    assert main(["sweep", str(path), "--only", "*/sac-crm/seed0", "--no-progress", "--workers", "1"]) == 0
    run = tmp_path / "runs" / "Point1D-Task1-v0" / "sac-crm" / "seed0"
    shutil.rmtree(run / "checkpoints")  # to save disk; final_model.zip and the logs stay
    capsys.readouterr()
    assert main(["sweep", str(path), "--status"]) == 0
    status = capsys.readouterr().out
    assert "Point1D-Task1-v0/sac-crm/seed0" in status and "done" in status.split("Point1D-Task1-v0/sac-crm/seed0")[1].split("\n")[0]
    assert main(["sweep", str(path), "--only", "*/sac-crm/seed0", "--no-progress"]) == 0
    assert "all 1 runs" in capsys.readouterr().err


def test_a_full_disk_fails_the_run_at_once_without_a_traceback(tmp_path, capsys):
    import errno

    (tmp_path / "tasks").mkdir()
    (tmp_path / "tasks" / "full.rm").write_text(task_text(150, errno.ENOSPC))
    path = write_study(tmp_path, tasks=["tasks/full.rm"], methods=["sac-crm"], seeds=1, steps=300,
                       set=dict(FAST, checkpoint_every=100), retries=2)
    assert main(["sweep", str(path), "--workers", "1", "--no-progress"]) == 1
    out = tmp_path / "runs"
    state = json.loads((out / ".sweep/state.json").read_text())["runs"]["tasks_full/sac-crm/seed0"]
    assert state["state"] == "failed" and state["attempts"] == 1  # a retry cannot free the disk
    assert "No space left on device (/planted/replay_buffer.pkl)" in state["error"]
    assert "Traceback" not in SweepLayout(out).log("tasks_full/sac-crm/seed0").read_text()


def test_a_sweep_refuses_a_folder_with_other_files(tmp_path, capsys):
    path = write_study(tmp_path)
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "thesis.tex").write_text("mine")
    assert main(["sweep", str(path), "--no-progress"]) == 2
    assert "holds other files (thesis.tex) and no sweep" in capsys.readouterr().err
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["thesis.tex"]
