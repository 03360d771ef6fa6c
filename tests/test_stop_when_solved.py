"""``stop_when_solved``: training ends at the first evaluation that meets the solved criterion.

The runs here are on tasks that every policy solves: two marks that hold
everywhere on the 1-D point mass, so a repeating task completes a cycle
every two steps and a terminating one succeeds on its second step. The
first evaluation is then solved whatever was learned, and the runs take no
gradient step (``learning_starts`` beyond the budget): these tests are about
where training stops and what it leaves behind, at a second or two a run.
Whether an evaluation is solved is decided here from the criterion's
definition (``benchmarks/time_to_solve.py``: every episode >= 3 cycles, or
>= 80% of the episodes end in the success state), not by the code under test.
"""

from __future__ import annotations

import math
import pickle

import pytest
import yaml

from rmdsl.cli import main
from rmdsl.errors import RmdslError
from rmdsl.learners import make_config, train
from rmdsl.learners.callbacks import SolvedStop, TrainingCallback
from rmdsl.learners.resolved_run import ResolvedRun
from rmdsl.report.evidence import collect
from rmdsl.report.runs import read_run
from rmdsl.runs.run_dir import SOLVED, RunDir
from rmdsl.sweep import load_study
from rmdsl.sweep.plan import RESUME, SKIP, plan_study
from rmdsl.tune.objective import Objective

MARKS = """task {name} "Two marks that hold everywhere: any policy meets them at once."
env "rmdsl/PointMass1D-v0"
max_steps 20
prop p = x >= -100
prop q = x <= 100
spec {spec}
reward {reward} 1
"""
#: The repeating task completes a cycle every two steps (10 per 20-step episode); the terminating one ends in
#: its success state on its second step.
TASKS = {"repeating": MARKS.format(name="marks_forever", spec="forever(p then q)", reward="cycle"),
         "terminating": MARKS.format(name="marks_once", spec="p then q", reward="complete")}
EPISODES = 2
FAST = {"algo": "sac", "net_arch": [16, 16], "learning_starts": 1_000_000, "buffer_size": 3000, "eval_every": 100,
        "eval_episodes": EPISODES, "checkpoint_every": 0, "total_steps": 1000, "progress": False}


def _task(tmp_path, kind: str):
    path = tmp_path / f"{kind}.rm"
    path.write_text(TASKS[kind], encoding="utf-8")
    return str(path)


def _solved_by_definition(row: dict, kind: str) -> bool:
    if kind == "repeating":
        return int(row["min_completions"]) >= 3
    return int(row["successes"]) >= math.ceil(0.8 * EPISODES)


def _buffer_size(ckpt) -> int:
    with open(ckpt / "replay_buffer.pkl", "rb") as f:
        return pickle.load(f).pos


@pytest.mark.parametrize("kind", ["repeating", "terminating"])
def test_a_run_stops_at_its_first_solved_evaluation_and_is_done(tmp_path, kind):
    out = tmp_path / "run"
    result = train(make_config(FAST, {"task": _task(tmp_path, kind), "stop_when_solved": True}), out)
    rows = RunDir(out).read_rows("eval.csv")
    first = next(int(r["step"]) for r in rows if _solved_by_definition(r, kind))
    assert first == 100  # the first evaluation: every policy solves these tasks
    assert [int(r["step"]) for r in rows] == [first], rows  # nothing evaluated after it
    assert result.solved_at == result.steps == first and not result.interrupted
    # Done, not interrupted: its final model, and a checkpoint whose buffer holds exactly its steps.
    assert (out / "final_model.zip").is_file()
    ckpt = RunDir(out).latest_checkpoint()
    assert ckpt.name == f"step-{first:09d}" and _buffer_size(ckpt) == first
    assert read_run(out).complete


@pytest.mark.parametrize("algo,method,settings", [
    ("ddpg", "hrm", {"learning_starts": 1_000_000, "buffer_size": 3000}),
    ("ppo", "crm", {"n_steps": 64}),
])
def test_hrm_and_ppo_stop_there_too(tmp_path, algo, method, settings):
    # Their loops end a rollout elsewhere (HRM steps the env itself; PPO's rollouts are n_steps long).
    base = {k: v for k, v in FAST.items() if k not in ("learning_starts", "buffer_size")}
    out = tmp_path / "run"
    result = train(make_config(base, settings, {"task": _task(tmp_path, "repeating"), "algo": algo, "method": method,
                                                "stop_when_solved": True}), out)
    (row,) = RunDir(out).read_rows("eval.csv")
    assert _solved_by_definition(row, "repeating")
    assert result.solved_at == result.steps == int(row["step"]) < 1000 and (out / "final_model.zip").is_file()
    assert RunDir(out).latest_checkpoint().name == f"step-{result.steps:09d}"


def test_without_it_the_run_trains_its_budget(tmp_path):
    out = tmp_path / "run"
    result = train(make_config(FAST, {"task": _task(tmp_path, "repeating")}), out)
    rows = RunDir(out).read_rows("eval.csv")
    assert result.steps == 1000 and result.solved_at is None
    assert len(rows) == 10 and all(_solved_by_definition(r, "repeating") for r in rows)


def test_resuming_a_solved_run_ends_at_once_and_turned_off_it_trains_on(tmp_path):
    out = tmp_path / "run"
    train(make_config(FAST, {"task": _task(tmp_path, "repeating"), "stop_when_solved": True}), out)
    # Resumed as stored: its evaluations are solved already, so it ends where it is, evaluating nothing new.
    again = train(ResolvedRun.stored(out), out, resume=True)
    assert (again.steps, again.solved_at) == (100, 100)
    assert len(RunDir(out).read_rows("eval.csv")) == 1 and (out / "final_model.zip").is_file()
    # Turned off, it trains on to its budget, and the run says so (sweeps, reports and later resumes read it).
    on = train(ResolvedRun.stored(out, stop_when_solved=False), out, resume=True)
    assert (on.steps, on.solved_at) == (1000, None)
    assert RunDir(out).read_config()["stop_when_solved"] is False
    assert [int(r["step"]) for r in RunDir(out).read_rows("eval.csv")] == list(range(100, 1001, 100))
    assert RunDir(out).latest_checkpoint().name == "step-000001000"


def test_turned_off_the_final_model_of_the_solved_step_stops_being_final(tmp_path):
    out = tmp_path / "run"
    train(make_config(FAST, {"task": _task(tmp_path, "repeating"), "stop_when_solved": True}), out)
    RunDir(out).set_stop_when_solved(make_config(FAST, {"task": _task(tmp_path, "repeating")}).to_yaml(), False)
    # As a longer budget does: until the run ends again, rmc eval uses the newest checkpoint (the same model).
    assert not (out / "final_model.zip").exists() and RunDir(out).latest_checkpoint().name == "step-000000100"
    assert not read_run(out).complete


def test_a_sweep_counts_a_run_stopped_when_solved_as_done(tmp_path):
    study = {"tasks": [_task(tmp_path, "repeating")], "methods": ["sac-crm"], "seeds": 1, "steps": 1000,
             "set": {k: v for k, v in FAST.items() if k not in ("algo", "total_steps", "progress")}, "out": "runs"}
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump({**study, "set": {**study["set"], "stop_when_solved": True}}), encoding="utf-8")
    (spec,) = load_study(path).runs
    train(ResolvedRun.resolve(spec.config, task=spec.task_source), tmp_path / "runs" / spec.id)
    assert [p.action for p in plan_study(load_study(path))] == [SKIP]
    # The same study without it: the run has 900 steps of its budget to go.
    path.write_text(yaml.safe_dump(study), encoding="utf-8")
    assert [p.action for p in plan_study(load_study(path))] == [RESUME]


def test_an_unsolved_run_trains_its_budget_and_a_longer_budget_resumes_it(tmp_path):
    # A mark outside the arena: no evaluation is ever solved, so the setting never stops the run.
    task = tmp_path / "never.rm"
    task.write_text(MARKS.format(name="never", spec="forever(p then q)", reward="cycle").replace("x >= -100", "x >= 50"))
    study = {"tasks": [str(task)], "methods": ["sac-crm"], "seeds": 1, "steps": 300,
             "set": {**{k: v for k, v in FAST.items() if k not in ("algo", "total_steps", "progress")},
                     "stop_when_solved": True}, "out": "runs"}
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump(study), encoding="utf-8")
    (spec,) = load_study(path).runs
    out = tmp_path / "runs" / spec.id
    result = train(ResolvedRun.resolve(spec.config, task=spec.task_source), out)
    rows = RunDir(out).read_rows("eval.csv")
    assert (result.steps, result.solved_at) == (300, None) and len(rows) == 3
    assert not any(_solved_by_definition(r, "repeating") for r in rows) and not (out / SOLVED).exists()
    assert [p.action for p in plan_study(load_study(path))] == [SKIP]
    # Its final model is the one of a budget it trained unsolved: with more steps it is not done.
    path.write_text(yaml.safe_dump({**study, "steps": 600}), encoding="utf-8")
    assert [p.action for p in plan_study(load_study(path))] == [RESUME]


def test_the_evidence_of_a_solved_run_says_it_is_complete_without_its_models(tmp_path):
    out = tmp_path / "runs" / "run"
    train(make_config(FAST, {"task": _task(tmp_path, "repeating"), "stop_when_solved": True}), out)
    assert RunDir(out).solved_step() == 100
    copied = collect(tmp_path / "runs", tmp_path / "results")
    assert copied == [tmp_path / "results" / "run"] and not (tmp_path / "results" / "run" / "final_model.zip").exists()
    assert read_run(tmp_path / "results" / "run").complete
    # Trained on past its solve, the run's evidence no longer says it stopped there.
    train(ResolvedRun.stored(out, stop_when_solved=False), out, resume=True)
    collect(tmp_path / "runs", tmp_path / "results")
    assert not (tmp_path / "results" / "run" / SOLVED).exists()
    assert read_run(tmp_path / "results" / "run").complete  # at its budget


def test_a_kill_while_the_setting_is_turned_off_leaves_no_stale_solved_marker(tmp_path):
    out = tmp_path / "run"
    train(make_config(FAST, {"task": _task(tmp_path, "repeating"), "stop_when_solved": True}), out)
    # As if killed after config.yaml said "off" and before solved.json went: the next resume removes it.
    config = ResolvedRun.stored(out, stop_when_solved=False).config
    (out / "config.yaml").write_text(config.to_yaml(), encoding="utf-8")
    assert (out / SOLVED).is_file()
    result = train(ResolvedRun.stored(out), out, resume=True)
    assert result.steps == 1000 and not (out / SOLVED).exists()


def test_a_solved_evaluation_wins_over_a_stop_asked_for_at_the_same_time(tmp_path):
    # The tuner may ask a run to stop as it sees the solved row: the run must still end done, not interrupted.
    callback = TrainingCallback(RunDir(tmp_path), 2, None, 1000, 0, 0, None, False)
    callback.solved_at, callback.stop_requested = 100, True
    with pytest.raises(SolvedStop):
        callback._on_rollout_end()


def test_the_tuner_stops_training_only_on_the_criterion_training_applies():
    assert Objective("solved").stops_training
    assert not Objective("solved", completions=5).stops_training
    assert not Objective("solved", success_share=1.0).stops_training
    assert not Objective("final").stops_training and not Objective("auc").stops_training


def test_it_needs_evaluations(tmp_path):
    with pytest.raises(RmdslError, match="stop_when_solved stops at an evaluation: give eval_every"):
        make_config(FAST, {"task": _task(tmp_path, "repeating"), "stop_when_solved": True, "eval_every": 0})


def test_a_resumed_run_that_never_evaluates_is_told_what_to_do_instead(tmp_path, capsys):
    out = tmp_path / "run"
    sets = [f"--set={k}={v}" for k, v in {**FAST, "eval_every": 0}.items() if k not in ("algo", "total_steps", "progress")]
    assert main(["train", _task(tmp_path, "repeating"), "--algo", "sac", "--steps", "100", "--out", str(out),
                 "--no-progress", *sets]) == 0
    capsys.readouterr()
    before = (out / "config.yaml").read_text()
    assert main(["train", "--resume", str(out), "--stop-when-solved", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "never evaluates (eval_every 0)" in err and "train a new run" in err and "Traceback" not in err, err
    assert (out / "config.yaml").read_text() == before


def test_the_cli_flag_stops_a_run_and_with_resume_turns_it_off(tmp_path, capsys):
    out = tmp_path / "run"
    sets = [f"--set={k}={v}" for k, v in FAST.items() if k not in ("algo", "total_steps", "progress")]
    assert main(["train", _task(tmp_path, "repeating"), "--algo", "sac", "--steps", "300", "--out", str(out),
                 "--no-progress", "--stop-when-solved", *sets]) == 0
    assert "solved, so stopped (stop_when_solved): done at step 100" in capsys.readouterr().err
    assert main(["train", "--resume", str(out), "--no-stop-when-solved", "--no-progress"]) == 0
    assert "done at step 300" in capsys.readouterr().err
