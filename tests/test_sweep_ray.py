"""``rmc sweep --backend ray`` on a local Ray instance (127.0.0.1) that the sweep starts and shuts down itself.

One run's worker process is killed (SIGKILL, by the pid its heartbeat
records) after its first checkpoints: Ray retries the task and the retry
resumes from the checkpoint. Then a Ctrl-C (SIGINT to this process, which
is the sweep's) makes the running runs checkpoint and stop, and the local
backend finishes them from there: the run directories are the same for both
backends. Every run ends with every step once in its ``episodes.csv`` and
replay buffer. Like ``tests/test_sweep.py``, the runs take no gradient step
(this tests running, not learning).
"""

from __future__ import annotations

import io
import json
import os
import signal
import threading
import time

import pytest

from rmdsl.sweep import load_study, run_sweep
from rmdsl.sweep.layout import SweepLayout
from tests.test_sweep import FAST, _checkpoint_step, assert_no_gap_or_repeat, sweep, write_study

ray = pytest.importorskip("ray")


def test_ray_backend_survives_a_killed_worker_and_stops_on_ctrl_c(tmp_path):
    # Long enough that Ray's retry cannot finish before it is seen checkpointing, even on a
    # loaded machine where restarting a worker (importing torch) takes tens of seconds.
    total = 8000
    path = write_study(tmp_path, methods=["sac-crm"], steps=total, set=dict(FAST, checkpoint_every=100))
    out = tmp_path / "runs"
    layout = SweepLayout(out)
    victim = "Point1D-Task1-v0/sac-crm/seed0"
    seen: dict = {}

    def heartbeat() -> dict:
        try:
            return json.loads(layout.heartbeat(victim).read_text())
        except (OSError, ValueError):
            return {}

    def kill_then_interrupt() -> None:
        deadline = time.time() + 240
        while time.time() < deadline and "interrupted_at" not in seen:
            step = _checkpoint_step(out / victim)
            if "pid" not in seen and step >= 200:
                pid = heartbeat()["pid"]
                os.kill(pid, signal.SIGKILL)  # exactly the worker process running the victim
                seen.update(pid=pid, step=step)
            elif ("pid" in seen and heartbeat().get("pid") not in (None, seen["pid"]) and step > seen["step"]
                  and not (out / victim / "final_model.zip").exists()):
                # Ray's retry is training and has checkpointed: now Ctrl-C the sweep (this process).
                seen["interrupted_at"] = step
                os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.02)

    assert not ray.is_initialized()
    helper = threading.Thread(target=kill_then_interrupt, daemon=True)
    helper.start()
    try:
        result = run_sweep(load_study(path), backend="ray", workers=2, live=False, stream=io.StringIO())
        assert not ray.is_initialized()  # the sweep shut down the instance it started
    finally:
        ray.shutdown()
    helper.join(5)
    assert "interrupted_at" in seen, f"the victim finished before it could be killed and stopped: {seen}"
    assert result.interrupted and victim in result.pending and not result.failed
    stopped = _checkpoint_step(out / victim)
    assert seen["interrupted_at"] <= stopped < total and not (out / victim / "final_model.zip").exists()
    log = layout.log(victim).read_text()
    assert log.count(f"=== rmc sweep: {victim}, attempt 1") == 2  # Ray's retry of the same task
    assert f"pid {seen['pid']} " in log
    resumed = int(log.split("resuming from checkpoint step-")[1][:9])
    assert resumed >= seen["step"]  # the newest checkpoint there was when the worker died
    assert "stopping after this step to save a checkpoint" in log and f"interrupted at step {stopped}" in log

    rest = sweep(path, workers=2)  # the local backend finishes what Ray left
    assert victim in rest.done and not rest.failed
    assert sorted(rest.done + [r for r in result.done]) == [f"Point1D-Task1-v0/sac-crm/seed{s}" for s in (0, 1)]
    for s in (0, 1):
        assert_no_gap_or_repeat(out / f"Point1D-Task1-v0/sac-crm/seed{s}", total)
    assert f"resuming from checkpoint step-{stopped:09d}" in layout.log(victim).read_text()


def test_an_address_nobody_answers_is_refused_fast_naming_it(tmp_path, capsys):
    import time as _time

    from rmdsl.cli import main

    study = tmp_path / "s.yaml"
    study.write_text("tasks: [rmdsl/Point1D-Task1-v0]\nmethods: [sac-crm]\nseeds: 1\nsteps: 100\nout: o\n")
    t0 = _time.perf_counter()
    assert main(["sweep", str(study), "--backend", "ray", "--address", "127.0.0.1:1", "--no-progress"]) == 2
    assert _time.perf_counter() - t0 < 30
    err = capsys.readouterr().err
    assert "--address 127.0.0.1:1: nothing answers there" in err
    assert not (tmp_path / "o").exists()
    assert main(["sweep", str(study), "--backend", "ray", "--address", "nonsense", "--no-progress"]) == 2
    assert "give host:port" in capsys.readouterr().err
