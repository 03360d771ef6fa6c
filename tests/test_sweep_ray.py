"""``rmc sweep --backend ray`` on a local Ray instance (127.0.0.1) that the sweep starts and shuts down itself.

One run's worker process is killed (SIGKILL, by the pid its heartbeat
records) after its first checkpoints: Ray retries the task, the retry
resumes from the checkpoint, and the run ends with every step once in its
``episodes.csv`` and replay buffer. Like ``tests/test_sweep.py``, the runs
take no gradient step (this tests running, not learning).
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
from tests.test_sweep import FAST, _checkpoint_step, assert_no_gap_or_repeat, write_study

ray = pytest.importorskip("ray")


def test_ray_backend_makes_every_run_and_a_killed_worker_resumes_from_its_checkpoint(tmp_path):
    total = 1500
    path = write_study(tmp_path, methods=["sac-crm"], steps=total, set=dict(FAST, checkpoint_every=100))
    out = tmp_path / "runs"
    layout = SweepLayout(out)
    victim = "Point1D-Task1-v0/sac-crm/seed0"
    killed: dict = {}

    def kill_the_victim() -> None:
        deadline = time.time() + 240
        while time.time() < deadline and "pid" not in killed:
            step = _checkpoint_step(out / victim)
            if step >= 200:
                beat = json.loads(layout.heartbeat(victim).read_text())
                os.kill(beat["pid"], signal.SIGKILL)  # exactly the worker process running the victim
                killed.update(pid=beat["pid"], step=step)
            time.sleep(0.02)

    assert not ray.is_initialized()
    killer = threading.Thread(target=kill_the_victim, daemon=True)
    killer.start()
    try:
        result = run_sweep(load_study(path), backend="ray", workers=2, live=False, stream=io.StringIO())
        assert not ray.is_initialized()  # the sweep shut down the instance it started
    finally:
        ray.shutdown()
    killer.join(5)
    assert "pid" in killed, "the victim finished before it could be killed"
    assert sorted(result.done) == [f"Point1D-Task1-v0/sac-crm/seed{s}" for s in (0, 1)] and not result.failed
    for s in (0, 1):
        assert_no_gap_or_repeat(out / f"Point1D-Task1-v0/sac-crm/seed{s}", total)
    log = layout.log(victim).read_text()
    assert log.count(f"=== rmc sweep: {victim}, attempt 1") == 2  # Ray's retry of the same task
    assert f"pid {killed['pid']} " in log and "resuming from checkpoint step-" in log
    resumed = int(log.split("resuming from checkpoint step-")[1][:9])
    assert resumed >= killed["step"]  # the newest checkpoint there was when the worker died
    assert json.loads(layout.heartbeat(victim).read_text())["pid"] != killed["pid"]
