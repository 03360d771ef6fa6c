"""Run directories whose files were replaced by devices, FIFOs or links: every command ends quickly and cleanly.

Issue: ``episodes.csv``, ``eval.csv``, ``config.yaml``, ``task.rm``,
``checkpoints/LATEST``, a checkpoint's ``state.json``, heartbeats and
``.sweep/state.json`` linked to ``/dev/zero``, ``/dev/urandom`` or a FIFO made
``--status``, sweep reruns, ``rmc report``, ``rmc eval`` and ``train
--resume`` use 13-16 GB, die of MemoryError (exit 3) or hang.
"""

from __future__ import annotations

import os
import resource
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from rmdsl.cli import main
from rmdsl.runs.run_dir import RunDir

RUN = "Point1D-Task1-v0/sac-crm/seed0"
STUDY = """\
tasks: [rmdsl/Point1D-Task1-v0]
methods: [sac-crm]
seeds: 1
steps: 300
set: {net_arch: [16, 16], learning_starts: 100, max_episode_steps: 100, eval_every: 150, eval_episodes: 1,
      checkpoint_every: 150, buffer_size: 1000}
out: sweep
"""


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    folder = tmp_path_factory.mktemp("hostile")
    (folder / "study.yaml").write_text(STUDY)
    assert main(["sweep", str(folder / "study.yaml"), "--no-progress", "--workers", "1"]) == 0
    return folder


def _limit_memory():  # a reader that slurps /dev/zero fails fast instead of taking the machine
    resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))


def _rmc(args, cwd) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    return subprocess.run([sys.executable, "-m", "rmdsl", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=120, env=env, preexec_fn=_limit_memory)


def _plant(path: Path, kind: str) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()
    if kind == "fifo":
        os.mkfifo(path)
    else:
        path.symlink_to(kind)


CASES = [
    ("config.yaml", "/dev/zero", ["report", "eval", "resume", "status"]),
    ("task.rm", "/dev/urandom", ["eval", "resume", "status"]),
    ("episodes.csv", "fifo", ["report", "resume", "status"]),
    ("eval.csv", "/dev/zero", ["report", "resume", "status"]),
    ("checkpoints/LATEST", "fifo", ["eval", "resume"]),
    ("STATE", "/dev/zero", ["eval", "resume", "report"]),
    (".sweep/state.json", "/dev/urandom", ["status"]),
    (".sweep/heartbeats", "/dev/zero", ["status"]),
]


@pytest.mark.parametrize("name, target, commands", CASES, ids=[c[0] for c in CASES])
def test_planted_files_end_every_command_cleanly(made, tmp_path, name, target, commands):
    folder = tmp_path / "copy"
    shutil.copytree(made, folder, symlinks=True)
    run = folder / "sweep" / RUN
    if name == "STATE":
        path = RunDir(run).latest_checkpoint() / "state.json"
    elif name.startswith(".sweep/heartbeats"):
        beats = sorted((folder / "sweep" / ".sweep").rglob("*.json"))
        beats = [b for b in beats if b.name != "state.json"]
        assert beats, "the sweep writes heartbeats"
        path = beats[0]
    elif name.startswith(".sweep"):
        path = folder / "sweep" / name
    else:
        path = run / name
    _plant(path, target)
    args = {
        "report": ["report", str(folder / "sweep"), "-o", str(tmp_path / "rep")],
        "eval": ["eval", str(run), "--episodes", "1"],
        "resume": ["train", "--resume", str(run), "--steps", "450", "--no-progress"],
        "status": ["sweep", str(folder / "study.yaml"), "--status"],
    }
    for command in commands:
        proc = _rmc(args[command], cwd=folder)
        assert proc.returncode in (0, 1, 2), (command, proc.returncode, proc.stderr[-2000:])
        assert "Traceback" not in proc.stderr and "internal error" not in proc.stderr, (command, proc.stderr[-2000:])
