"""Training runs: configuration, run directories, checkpoints, resume, Ctrl-C, rmc train/eval."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from rmdsl.cli import main
from rmdsl.errors import RmdslError
from rmdsl.runs.config import make_config, parse_set
from rmdsl.runs.run_dir import RunDir
from tests.conftest import ROOT

FAST = [
    "--set", "net_arch=[32, 32]",
    "--set", "learning_starts=100",
    "--set", "max_episode_steps=100",
    "--set", "eval_episodes=1",
    "--set", "buffer_size=5000",
]
#: FAST without the replay settings, which PPO refuses (it has no replay buffer).
FAST_ON_POLICY = FAST[:2] + FAST[4:8]


def test_unknown_key_suggests_the_closest():
    with pytest.raises(RmdslError, match="did you mean 'batch_size'"):
        parse_set(["batchsize=3"])
    with pytest.raises(RmdslError, match="did you mean 'learning_starts'"):
        make_config({"task": "x", "learning_start": 5})


def test_a_setting_the_learner_would_ignore_is_refused(tmp_path, capsys):
    """tau with CrossQ (no target networks), a replay setting with PPO, PPO's rollout with SAC: exit 2, named."""
    for algo, key in (("crossq", "tau=0.02"), ("ppo", "buffer_size=5000"), ("sac", "n_steps=64"), ("sac", "action_noise=0.3")):
        code = main(["train", "rmdsl/Point1D-Task1-v0", "--algo", algo, "--steps", "10", "--out", str(tmp_path / algo),
                     "--no-progress", "--set", key])
        err = capsys.readouterr().err
        assert code == 2 and f"{key.split('=')[0]} is read by" in err and f"not by --algo {algo}" in err, err
        assert not (tmp_path / algo).exists()


def test_set_values_are_yaml_scalars_never_code():
    values = parse_set(["batch_size=256", "learning_starts=5e2", "net_arch=[64, 64]", "shaping=true", "env_id=__import__('os')"])
    assert values["batch_size"] == 256 and values["learning_starts"] == 500.0
    assert values["net_arch"] == [64, 64] and values["shaping"] is True
    assert values["env_id"] == "__import__('os')"  # a plain string
    cfg = make_config({"task": "t.rm"}, values)
    assert cfg.learning_starts == 500 and isinstance(cfg.learning_starts, int)
    with pytest.raises(RmdslError, match="bad value for batch_size"):
        make_config({"task": "t.rm", "batch_size": "big"})
    with pytest.raises(RmdslError, match="algo must be one of"):
        make_config({"task": "t.rm", "algo": "a2c"})


def test_defaults_follow_the_study():
    from rmdsl.learners.factory import default_batch_size
    from rmdsl.compiler.task import load_task

    cfg = make_config({"task": "tasks/half_cheetah/task3.rm"})
    assert cfg.total_steps == 3_000_000 and cfg.gamma == 0.99 and cfg.net_arch == [256, 256]
    task = load_task(ROOT / "tasks/half_cheetah/task3.rm")
    assert default_batch_size(cfg, task) == 100 * 6
    assert default_batch_size(make_config({"task": "x", "method": "cross"}), task) == 100


def test_train_eval_and_run_directory(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["train", "rmdsl/Point1D-Task1-v0", "--algo", "sac", "--method", "crm", "--steps", "600",
                 "--seed", "3", "--out", str(out), "--no-progress", *FAST,
                 "--set", "eval_every=300", "--set", "checkpoint_every=300"])
    assert code == 0
    run = RunDir(out)
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["seed"] == 3 and cfg["algo"] == "sac" and cfg["net_arch"] == [32, 32]
    assert "spec forever(at_b then at_a)" in (out / "task.rm").read_text()
    versions = yaml.safe_load((out / "versions.yaml").read_text())
    assert versions["seed"] == 3 and "torch" in versions["versions"]
    rows = run.read_rows("episodes.csv")
    assert len(rows) == 6 and [int(r["episode"]) for r in rows] == list(range(1, 7))
    assert {"return", "completions", "steps_per_s", "visits_u0", "visits_u1"} <= set(rows[0])
    assert len(run.read_rows("eval.csv")) == 2
    assert run.latest_checkpoint().name == "step-000000600"
    assert (out / "final_model.zip").exists() and list((out / "tb").iterdir())
    capsys.readouterr()
    assert main(["eval", str(out), "--episodes", "2"]) == 0
    report = capsys.readouterr().out
    assert "return:" in report and "completions:" in report
    # The same --out again is refused rather than overwritten.
    assert main(["train", "rmdsl/Point1D-Task1-v0", "--steps", "100", "--out", str(out), "--no-progress"]) == 2


def _episodes(out: Path) -> list[dict]:
    with (out / "episodes.csv").open() as f:
        return list(csv.DictReader(f))


def _start(out: Path, steps: int) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "rmdsl", "train", "rmdsl/Point1D-Task1-v0", "--algo", "sac", "--method", "crm",
           "--steps", str(steps), "--out", str(out), "--no-progress", *FAST,
           "--set", "checkpoint_every=400", "--set", "eval_every=0"]
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env)


def _wait_for_checkpoint(out: Path, proc: subprocess.Popen, at_least: int, timeout: float = 240) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline:
        ckpt = RunDir(out).latest_checkpoint()
        if ckpt is not None and int(ckpt.name.split("-")[1]) >= at_least:
            return
        if proc.poll() is not None:
            raise AssertionError(proc.stdout.read().decode())
        time.sleep(0.2)
    proc.kill()
    raise AssertionError("no checkpoint in time")


def test_killed_run_resumes_without_gaps_or_duplicates(tmp_path):
    out = tmp_path / "run"
    proc = _start(out, 2000)
    _wait_for_checkpoint(out, proc, 800)
    time.sleep(1.0)  # let it log past the checkpoint, so those rows must be dropped
    proc.kill()
    proc.wait()
    ckpt = RunDir(out).latest_checkpoint()
    ckpt_step = int(ckpt.name.split("-")[1])
    assert ckpt_step < 2000
    code = main(["train", "--resume", str(out), "--no-progress"])
    assert code == 0
    rows = _episodes(out)
    steps = [int(r["step"]) for r in rows]
    episodes = [int(r["episode"]) for r in rows]
    assert episodes == list(range(1, len(episodes) + 1))  # no gaps, no duplicates
    assert steps == sorted(steps) and len(set(steps)) == len(steps)
    assert steps[-1] <= 2000
    final = RunDir(out).latest_checkpoint()
    assert final.name == "step-000002000"
    import pickle

    with open(final / "replay_buffer.pkl", "rb") as f:
        buf = pickle.load(f)
    assert buf.pos == 2000 and not buf.full  # every real transition once: none lost, none doubled


def test_ctrl_c_saves_a_checkpoint_and_exits_cleanly(tmp_path):
    out = tmp_path / "run"
    proc = _start(out, 100_000)
    _wait_for_checkpoint(out, proc, 400)
    proc.send_signal(signal.SIGINT)
    output = proc.communicate(timeout=120)[0].decode()
    assert proc.returncode == 130, output
    assert "Traceback" not in output
    assert "interrupted; checkpoint saved" in output and "--resume" in output
    ckpt = RunDir(out).latest_checkpoint()
    assert int(ckpt.name.split("-")[1]) >= 400 and (ckpt / "replay_buffer.pkl").exists()


def test_bad_training_input_is_a_clear_error(tmp_path, capsys):
    assert main(["train", "rmdsl/Nope-v0", "--steps", "10", "--out", str(tmp_path / "a"), "--no-progress"]) == 2
    assert "not an rmdsl task id" in capsys.readouterr().err
    assert main(["train", "rmdsl/Point1D-Task1-v0", "--steps", "ten", "--out", str(tmp_path / "b")]) == 2
    assert main(["train", "rmdsl/Point1D-Task1-v0", "--set", "gama=0.9", "--out", str(tmp_path / "c")]) == 2
    assert "did you mean 'gamma'" in capsys.readouterr().err
    assert main(["train", "--resume", str(tmp_path / "missing")]) == 2
    assert main(["eval", str(tmp_path / "missing")]) == 2


@pytest.mark.parametrize("algo,method", [("dqn", "crm"), ("td3", "crm"), ("ddpg", "cross"), ("ppo", "cross")])
def test_other_algorithms_train(tmp_path, algo, method):
    env_id = ["--env-id", "rmdsl/PointMass1DDiscrete-v0"] if algo == "dqn" else []
    extra = ["--set", "n_steps=64", "--set", "batch_size=32"] if algo == "ppo" else []
    out = tmp_path / "run"
    fast = FAST_ON_POLICY if algo == "ppo" else FAST
    code = main(["train", "rmdsl/Point1D-Task1-v0", "--algo", algo, "--method", method, "--steps", "300",
                 "--out", str(out), "--no-progress", *env_id, *fast, *extra, "--set", "eval_every=0"])
    assert code == 0
    assert RunDir(out).latest_checkpoint() is not None and (out / "final_model.zip").exists()
    assert main(["eval", str(out), "--episodes", "1"]) == 0


def test_shaping_runs_and_logs_unshaped_returns(tmp_path):
    out = tmp_path / "run"
    code = main(["train", "rmdsl/Point1D-Task1-v0", "--algo", "sac", "--method", "cross", "--shaping", "--steps", "300",
                 "--out", str(out), "--no-progress", *FAST, "--set", "eval_every=0"])
    assert code == 0
    rows = RunDir(out).read_rows("episodes.csv")
    # Unshaped machine returns: 1000 per completion plus the control penalty (the point
    # mass charges 0.1·|a|² <= 0.1 per step), never the shaping terms (hundreds per step).
    assert rows
    for r in rows:
        penalty = float(r["return"]) - 1000 * int(r["completions"])
        assert -0.1 * int(r["length"]) - 1e-6 <= penalty <= 0, r


def test_eval_records_a_video(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "rmdsl/Point1D-Task1-v0", "--steps", "200", "--out", str(out), "--no-progress", *FAST,
                 "--set", "eval_every=0"]) == 0
    video = tmp_path / "toy.mp4"
    assert main(["eval", str(out), "--episodes", "1", "--video", str(video)]) == 0
    data = video.read_bytes()
    assert len(data) > 1000 and b"ftyp" in data[:64]  # an MP4 container


def test_resume_of_a_run_stopped_after_its_last_checkpoint_saves_the_final_model(tmp_path):
    """A kill (or a Ctrl-C on the last step) between the last checkpoint and final_model.zip: resuming has
    nothing to train, but must leave the final model, or a sweep calls the run unfinished for ever."""
    from rmdsl.runs.run_dir import FINAL_MODEL
    from rmdsl.learners.training import train
    from rmdsl.sweep.status import is_done, run_facts

    cfg = make_config({"task": "rmdsl/Point1D-Task1-v0", "total_steps": 200, "net_arch": [16], "learning_starts": 100,
                       "max_episode_steps": 50, "buffer_size": 1000, "eval_every": 0, "progress": False})
    out = tmp_path / "run"
    train(cfg, out)
    (out / FINAL_MODEL).unlink()
    result = train(cfg, out, resume=True)
    assert result.steps == 200 and not result.interrupted
    assert (out / FINAL_MODEL).is_file()
    assert is_done(run_facts(out), 200)


def test_the_default_run_folder_uses_the_sweep_labels():
    from rmdsl.cli.train_cmd import default_out

    def out(**kw):
        return str(default_out(make_config({"algo": "sac", "method": "crm", "seed": 0, **kw})))

    assert out(task="tasks/half_cheetah/task1.rm") == out(task="rmdsl/HalfCheetah-Task1-v0") == "runs/half_cheetah_task1-sac-crm-0"
    assert out(task="tasks/ant/task3.rm", shaping=True, backend="sbx", seed=2) == "runs/ant_task3-sbx-sac-crm-shaping-2"
    assert out(task="x/t.rm", env_id="rmdsl/PointMass1D-v0") == "runs/x_t-on-PointMass1D-v0-sac-crm-0"
    # A run seeded from skills is another method: it does not take the unseeded run's folder.
    assert out(task="tasks/half_cheetah/task4.rm", init_from_skills="runs/skills") == "runs/half_cheetah_task4-sac-crm-seeded-0"


class _Constant:
    """A policy that always takes the same action."""

    def __init__(self, action: float) -> None:
        self.action = action

    def predict(self, obs, episode_start=None, deterministic=True):
        import numpy as np

        return np.array([self.action], dtype=np.float32), None


@pytest.mark.parametrize("task, action, successes, completions", [
    ("rmdsl/Point1D-Task5-v0", 1.0, 3, 1),   # heads right through B..F: done every time
    ("rmdsl/Point1D-Task5-v0", -1.0, 0, 0),  # heads away: the time limit ends every episode
    ("rmdsl/Point1D-Task1-v0", 1.0, 0, 0),   # a repeating task never ends in success
])
def test_evaluation_counts_episodes_that_end_done(task, action, successes, completions):
    from rmdsl.envs import make_env
    from rmdsl.learners.training import evaluate

    env = make_env(task, max_episode_steps=200)
    stats = evaluate(_Constant(action), env, 3, seed=0)
    assert stats["successes"] == successes
    assert stats["min_completions"] == completions and stats["mean_completions"] == completions


def test_eval_rows_record_hours_trained_across_resumes(tmp_path):
    out = tmp_path / "run"
    base = ["--no-progress", *FAST, "--set", "eval_every=300", "--set", "checkpoint_every=300"]
    assert main(["train", "rmdsl/Point1D-Task1-v0", "--steps", "600", "--out", str(out), *base]) == 0
    first = RunDir(out).read_rows("eval.csv")
    state = RunDir(out).read_state(RunDir(out).latest_checkpoint())
    assert main(["train", "--resume", str(out), "--steps", "900", "--no-progress"]) == 0
    rows = RunDir(out).read_rows("eval.csv")
    hours = [float(r["hours"]) for r in rows]
    assert [int(r["step"]) for r in rows] == [300, 600, 900]
    assert rows[:2] == first  # the resumed process keeps the rows of the work it does not redo
    assert 0 < hours[0] < hours[1] <= state["hours"] < hours[2] < 1  # the second process adds to the first's hours


def test_a_run_has_one_writer_at_a_time(tmp_path, capsys):
    out = tmp_path / "run"
    proc = _start(out, 1500)
    try:
        _wait_for_checkpoint(out, proc, 400)
        before = (out / "episodes.csv").read_text()
        assert main(["train", "--resume", str(out), "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert f"{out} is being trained by pid {proc.pid}" in err and "rmc train" in err
        assert (out / "episodes.csv").read_text().startswith(before)  # nothing written by the refused one
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=120)
    # The holder is gone (its lock went with it): the run resumes.
    assert main(["train", "--resume", str(out), "--no-progress"]) == 0
    rows = _episodes(out)
    assert [int(r["episode"]) for r in rows] == list(range(1, len(rows) + 1))  # no episode twice


def test_a_killed_writer_leaves_no_stale_lock(tmp_path):
    out = tmp_path / "run"
    proc = _start(out, 1200)
    _wait_for_checkpoint(out, proc, 400)
    proc.kill()
    proc.wait()
    assert (out / ".writer.lock").exists()
    assert main(["train", "--resume", str(out), "--no-progress"]) == 0


def test_a_failed_new_run_leaves_no_folder(tmp_path):
    out = tmp_path / "new"
    assert main(["train", "rmdsl/Point1D-Task1-v0", "--out", str(out), "--set", "batch_size=10000000",
                 "--set", "buffer_size=100", "--no-progress"]) == 2
    assert not out.exists()


def test_a_lock_file_that_is_not_a_regular_file_is_named(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "rmdsl/Point1D-Task1-v0", "--steps", "200", "--out", str(out), "--no-progress", *FAST]) == 0
    (out / ".writer.lock").unlink()
    (out / ".writer.lock").symlink_to("/dev/zero")
    capsys.readouterr()
    assert main(["train", "--resume", str(out), "--steps", "300", "--no-progress"]) == 2
    assert f"lock file {out / '.writer.lock'}" in capsys.readouterr().err


def test_resuming_with_fewer_steps_says_what_to_do(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "rmdsl/Point1D-Task1-v0", "--steps", "300", "--out", str(out), "--no-progress", *FAST]) == 0
    capsys.readouterr()
    assert main(["train", "--resume", str(out), "--steps", "200", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "it trains to 300 steps, and resuming may only train longer (asked for 200)" in err
    assert "ResolvedRun" not in err


@pytest.mark.parametrize("method, key", [("hrm", "crm_prune=true"), ("crm", "hrm_r_max=10"), ("cross", "crm_max_counterfactuals=3")])
def test_settings_of_another_method_are_refused(tmp_path, capsys, method, key):
    """Issue: rmc train accepted crm_prune with HRM (ignoring it) where the sweep refused it."""
    assert main(["train", "rmdsl/Point1D-Task1-v0", "--method", method, "--set", key, "--steps", "10",
                 "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert f"{key.split('=')[0]} applies to --method" in err and f"not {method}" in err
    assert not (tmp_path / "r").exists()
