"""Damaged run directories: resume verifies checkpoints, falls back to the newest intact one, or says what is damaged.

Also: the episode in progress at a checkpoint is logged (``interrupted`` = 1)
when a resume cuts it short, so ``episodes.csv`` has no gap and no repeat.

One short run (checkpoints at steps 150 and 300, 100-step episodes, so the
checkpoint at 150 is in the middle of an episode) is trained once and copied
for each case.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rmdsl.cli import main
from rmdsl.runs.checkpoint_manifest import MANIFEST, CheckpointDamaged, verify
from rmdsl.runs.run_dir import RunDir
from tests.test_train import FAST as TRAIN_FAST

FAST = [*TRAIN_FAST, "--set", "eval_every=0"]
OLD, NEW = "step-000000150", "step-000000300"


@pytest.fixture(scope="module")
def pristine(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("pristine") / "run"
    code = main(["train", "rmdsl/Point1D-Task1-v0", "--algo", "sac", "--method", "crm", "--steps", "300",
                 "--out", str(out), "--no-progress", *FAST, "--set", "checkpoint_every=150"])
    assert code == 0
    assert [p.name for p in RunDir(out).checkpoint_dirs()] == [NEW, OLD]
    return out


@pytest.fixture
def run(pristine, tmp_path) -> Path:
    out = tmp_path / "run"
    shutil.copytree(pristine, out)
    return out


def _resume(run: Path, capsys, *extra: str) -> tuple[int, str]:
    capsys.readouterr()
    code = main(["train", "--resume", str(run), "--no-progress", *extra])
    err = capsys.readouterr().err
    assert "internal error" not in err and "Traceback" not in err, err
    return code, err


def _truncate(path: Path, keep: float = 0.5) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def _garble(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[: min(8, len(data))] = b"\x00garble!"[: min(8, len(data))]  # same size: only the checksum tells
    path.write_bytes(bytes(data))


def _assert_fell_back(run: Path, err: str, damaged_file: str, reason: str) -> None:
    ckpts = run / "checkpoints"
    assert f"checkpoint {NEW} is damaged: {ckpts / NEW / damaged_file}: {reason}" in err, err
    assert f"resuming from checkpoint {OLD} (step 150)" in err, err
    assert (ckpts / f"damaged-{NEW}" / "state.json").exists()  # set aside, not deleted
    # Trained again from 150 to 300: a fresh, intact checkpoint.
    assert verify(ckpts / NEW) and RunDir(run).latest_checkpoint().name == NEW


# -- item 9: each kind of damage ---------------------------------------------------
def test_manifest_written_last_lists_every_file(pristine):
    for ckpt in RunDir(pristine).checkpoint_dirs():
        manifest = json.loads((ckpt / MANIFEST).read_text())
        assert set(manifest["files"]) == {"model.zip", "replay_buffer.pkl", "state.json"}
        assert all(e["size"] == (ckpt / n).stat().st_size for n, e in manifest["files"].items())
        assert verify(ckpt) is True


def test_truncated_model_falls_back_to_the_older_checkpoint(run, capsys):
    _truncate(run / "checkpoints" / NEW / "model.zip")
    code, err = _resume(run, capsys)
    assert code == 0
    _assert_fell_back(run, err, "model.zip", "size mismatch (")


def test_truncated_replay_buffer_falls_back(run, capsys):
    _truncate(run / "checkpoints" / NEW / "replay_buffer.pkl", keep=0.9)
    code, err = _resume(run, capsys)
    assert code == 0
    _assert_fell_back(run, err, "replay_buffer.pkl", "size mismatch (")
    with open(run / "checkpoints" / NEW / "replay_buffer.pkl", "rb") as f:
        assert pickle.load(f).pos == 300  # 150 restored + 150 new, none lost or doubled


def test_garbled_state_falls_back(run, capsys):
    _garble(run / "checkpoints" / NEW / "state.json")
    code, err = _resume(run, capsys)
    assert code == 0
    _assert_fell_back(run, err, "state.json", "checksum mismatch")


def test_missing_replay_buffer_falls_back(run, capsys):
    (run / "checkpoints" / NEW / "replay_buffer.pkl").unlink()
    code, err = _resume(run, capsys)
    assert code == 0
    _assert_fell_back(run, err, "replay_buffer.pkl", "missing")


def test_garbled_manifest_falls_back(run, capsys):
    (run / "checkpoints" / NEW / MANIFEST).write_text('{"format": 1, "files": {"model.zip": ')
    code, err = _resume(run, capsys)
    assert code == 0
    _assert_fell_back(run, err, MANIFEST, "unparseable (")


@pytest.mark.parametrize("target", ["/dev/zero", "fifo"])
def test_manifest_that_is_no_regular_file_is_never_read(run, capsys, target):
    manifest = run / "checkpoints" / NEW / MANIFEST
    manifest.unlink()
    if target == "fifo":
        os.mkfifo(manifest)
    else:
        manifest.symlink_to(target)  # reading it would never end
    code, err = _resume(run, capsys)
    assert code == 0
    _assert_fell_back(run, err, MANIFEST, "not a regular file")


@pytest.mark.parametrize("content", ["", "\n", "garbage\n", "step-000000999\n"])
def test_empty_or_wrong_latest_does_not_hide_the_checkpoints(run, capsys, content):
    (run / "checkpoints" / "LATEST").write_text(content)
    assert RunDir(run).latest_checkpoint().name == NEW
    code, err = _resume(run, capsys)
    assert code == 0 and f"resuming from checkpoint {NEW} (step 300)" in err
    assert (run / "checkpoints" / "LATEST").read_text().strip() == NEW  # repaired


def test_every_checkpoint_damaged_is_a_clear_error(run, capsys):
    ckpts = run / "checkpoints"
    _truncate(ckpts / NEW / "model.zip")
    _garble(ckpts / OLD / "replay_buffer.pkl")
    code, err = _resume(run, capsys)
    assert code == 2
    assert "every checkpoint is damaged" in err
    assert f"{ckpts / NEW / 'model.zip'}: size mismatch" in err
    assert f"{ckpts / OLD / 'replay_buffer.pkl'}: checksum mismatch" in err
    assert sorted(p.name for p in ckpts.iterdir()) == ["LATEST", OLD, NEW]  # nothing moved on failure


def test_no_checkpoint_at_all_is_a_clear_error(run, capsys):
    for ckpt in RunDir(run).checkpoint_dirs():
        shutil.rmtree(ckpt)
    code, err = _resume(run, capsys)
    assert code == 2 and "no complete checkpoint to resume from" in err


def test_garbled_config_is_a_clear_error(run, capsys):
    (run / "config.yaml").write_text("task: [unclosed\n")
    code, err = _resume(run, capsys)
    assert code == 2 and "config.yaml: unparseable" in err


def test_checkpoints_without_manifest_are_tried_and_fall_back_on_load_errors(run, capsys):
    ckpts = run / "checkpoints"
    for name in (NEW, OLD):
        (ckpts / name / MANIFEST).unlink()  # as written before manifests existed
    _truncate(ckpts / NEW / "model.zip")
    code, err = _resume(run, capsys)
    assert code == 0
    assert f"checkpoint {NEW} is damaged: {ckpts / NEW / 'model.zip'}: cannot be loaded (" in err
    assert f"resuming from checkpoint {OLD} (step 150) (written before checkpoint manifests: unverified" in err


def test_unmanifested_garbled_state_is_reported_as_unparseable(run, capsys):
    ckpts = run / "checkpoints"
    for name in (NEW, OLD):
        (ckpts / name / MANIFEST).unlink()
        (ckpts / name / "state.json").write_text("{not json")
    code, err = _resume(run, capsys)
    assert code == 2
    assert f"{ckpts / NEW / 'state.json'}: unparseable (" in err and f"{ckpts / OLD / 'state.json'}: unparseable (" in err


def test_a_verified_checkpoint_that_fails_to_load_is_a_clear_error(run, capsys, monkeypatch):
    import importlib

    train_module = importlib.import_module("rmdsl.learners.training")

    def broken(*args, **kwargs):
        raise ValueError("unexpected layout")

    monkeypatch.setattr(train_module, "load_model", broken)
    code, err = _resume(run, capsys)
    assert code == 2
    assert "model.zip: cannot be loaded (ValueError: unexpected layout); it matches its manifest" in err


def test_eval_skips_a_damaged_final_model(run, capsys):
    _truncate(run / "final_model.zip")
    capsys.readouterr()
    assert main(["eval", str(run), "--episodes", "1"]) == 0
    captured = capsys.readouterr()
    assert "final_model.zip: cannot be loaded" in captured.err
    assert f"{NEW}/model.zip" in captured.out


def test_verify_names_each_file(tmp_path):
    from rmdsl.runs import checkpoint_manifest

    ckpt = tmp_path / "step-000000001"
    ckpt.mkdir()
    for name in ("model.zip", "state.json", "replay_buffer.pkl"):
        (ckpt / name).write_bytes(name.encode() * 10)
    checkpoint_manifest.write(ckpt)
    assert verify(ckpt)
    (ckpt / "model.zip").write_bytes(b"short")
    (ckpt / "replay_buffer.pkl").unlink()
    with pytest.raises(CheckpointDamaged) as info:
        verify(ckpt)
    assert dict(info.value.problems) == {
        "model.zip": "size mismatch (5 bytes, the manifest says 90)",
        "replay_buffer.pkl": "missing",
    }
    assert verify(ckpt, only=["state.json"])  # evaluation checks only the model it loads


# -- item 10: the episode in progress at the checkpoint --------------------------------
def _assert_every_step_in_one_row(run: Path, total: int) -> list[dict]:
    rows = RunDir(run).read_rows("episodes.csv")
    assert [int(r["episode"]) for r in rows] == list(range(1, len(rows) + 1))  # no gap, no repeat
    steps = [int(r["step"]) for r in rows]
    assert steps == sorted(steps)
    # Every env step is in exactly one row, or in the episode still running at the last checkpoint.
    state = RunDir(run).read_state(RunDir(run).latest_checkpoint())
    assert state["step"] == total
    assert sum(int(r["length"]) for r in rows) + sum(e["length"] for e in state["in_progress"]) == total
    return rows


def test_resume_logs_the_cut_episode_once(run, capsys):
    _truncate(run / "checkpoints" / NEW / "model.zip")
    assert _resume(run, capsys)[0] == 0  # from 150, in the middle of the second episode
    rows = _assert_every_step_in_one_row(run, 300)
    cut = [r for r in rows if r["interrupted"] == "1"]
    assert [(r["step"], r["length"], r["terminated"]) for r in cut] == [("150", "50", "0")]
    assert all(r["interrupted"] == "0" for r in rows if r is not cut[0])
    # Resuming from the same checkpoint again (e.g. killed before the next one) logs it once, not twice.
    shutil.rmtree(run / "checkpoints" / NEW)
    assert _resume(run, capsys)[0] == 0
    rows = _assert_every_step_in_one_row(run, 300)
    assert sum(r["interrupted"] == "1" for r in rows) == 1


def test_old_logs_gain_the_interrupted_column(tmp_path):
    run = RunDir(tmp_path)
    (tmp_path / "episodes.csv").write_text("step,episode,return\n100,1,-3.5\n200,2,-4.0\n250,3,-1")  # last row unfinished
    assert run.truncate_log("episodes.csv", 300, max_episode=5) == 2
    run.append_row("episodes.csv", {"step": 300, "episode": 3, "return": -2.0, "interrupted": 1})
    rows = run.read_rows("episodes.csv")
    assert [(r["episode"], r["interrupted"]) for r in rows] == [("1", "0"), ("2", "0"), ("3", "1")]


def _start(out: Path, steps: int) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "rmdsl", "train", "rmdsl/Point1D-Task1-v0", "--algo", "sac", "--method", "crm",
           "--steps", str(steps), "--out", str(out), "--no-progress", *FAST, "--set", "checkpoint_every=330"]
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env)


def test_killed_run_logs_the_episode_cut_at_the_checkpoint(tmp_path, capsys):
    out = tmp_path / "run"
    proc = _start(out, 1000)
    deadline = time.time() + 240
    while (ckpt := RunDir(out).latest_checkpoint()) is None or int(ckpt.name.split("-")[1]) < 330:
        if proc.poll() is not None:
            raise AssertionError(proc.stdout.read().decode())
        assert time.time() < deadline, "no checkpoint in time"
        time.sleep(0.1)
    time.sleep(0.3)  # let it log past the checkpoint, so those rows must be dropped
    proc.kill()
    proc.wait()
    ckpt_step = int(RunDir(out).latest_checkpoint().name.split("-")[1])
    assert ckpt_step < 1000 and ckpt_step % 100  # a checkpoint in the middle of an episode
    code, err = _resume(out, capsys)
    assert code == 0 and f"(step {ckpt_step})" in err
    rows = _assert_every_step_in_one_row(out, 1000)
    cut = [(int(r["step"]), int(r["length"])) for r in rows if r["interrupted"] == "1"]
    assert cut == [(ckpt_step, ckpt_step % 100)]
    with open(RunDir(out).latest_checkpoint() / "replay_buffer.pkl", "rb") as f:
        assert pickle.load(f).pos == 1000
