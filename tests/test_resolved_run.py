"""A run resolved once: what it resolves to, the stored-run rule, and resume refusing another run."""

from __future__ import annotations

import numpy as np
import pytest

from rmdsl.compiler.shipped import load_shipped
from rmdsl.errors import RmdslError
from rmdsl.runs.config import make_config
from rmdsl.learners.resolved_run import ResolvedRun
from rmdsl.runs.stored import RESUMABLE_KEYS, stored_differences
from rmdsl.learners.shaping import potentials
from rmdsl.learners.training import train

TINY = {
    "task": "rmdsl/Point1D-Task1-v0", "algo": "sac", "total_steps": 200, "net_arch": [16], "learning_starts": 100,
    "max_episode_steps": 50, "buffer_size": 1000, "eval_every": 0, "checkpoint_every": 0, "progress": False,
}


def test_a_registered_id_resolves_to_its_task_environment_and_potentials():
    run = ResolvedRun.resolve(make_config(TINY))
    assert run.task == load_shipped("rmdsl/Point1D-Task1-v0")
    assert run.env_id == "rmdsl/PointMass1D-v0" and run.potentials is None
    shaped = ResolvedRun.resolve(make_config(TINY, {"shaping": True, "rs_gamma": 0.8}))
    assert np.array_equal(shaped.potentials, potentials(shaped.task.machine.tables, 0.8, -1))
    env = shaped.make_env()
    try:
        assert env.adapter.env_id == "rmdsl/PointMass1D-v0"  # the task's own binding is HalfCheetah-v5
        assert env.spec.max_episode_steps == 50
    finally:
        env.close()


def test_stored_runs_and_their_differences(tmp_path):
    out = tmp_path / "run"
    result = train(make_config(TINY), out)
    assert result.steps == 200
    stored = ResolvedRun.stored(out)
    assert stored.config == make_config(TINY) and stored.task == load_shipped("rmdsl/Point1D-Task1-v0")
    assert stored_differences(out, stored.config, stored.task.source) == []
    # Only the resumable keys may change, and the step budget only upwards.
    assert set(RESUMABLE_KEYS) == {"total_steps", "progress", "stop_when_solved", "keep_models"}
    assert ResolvedRun.stored(out, total_steps=400).config.total_steps == 400
    with pytest.raises(RmdslError, match="seed cannot change"):
        ResolvedRun.stored(out, seed=3)
    other = make_config(TINY, {"gamma": 0.9, "total_steps": 100})
    found = {key: (was, now) for key, was, now in stored_differences(out, other, stored.task.source)}
    assert found == {"gamma": (0.99, 0.9), "total_steps": (200, 100)}
    edited = stored.task.source + "\n# edited\n"
    assert [k for k, _, _ in stored_differences(out, stored.config, edited)] == ["task.rm"]
    # Resuming with a run that is not the stored one is refused, naming the keys.
    with pytest.raises(RmdslError, match=r"another run than this one: gamma was 0.99, now 0.9"):
        train(ResolvedRun.resolve(make_config(TINY, {"gamma": 0.9, "total_steps": 300})), out, resume=True)
    # The stored one resumes, and the run now says it trains to 300.
    assert train(ResolvedRun.stored(out, total_steps=300), out, resume=True).steps == 300
    assert ResolvedRun.stored(out).config.total_steps == 300 and (out / "final_model.zip").is_file()
    # A run older than task.rm is compared by the task its config names.
    (out / "task.rm").unlink()
    assert stored_differences(out, ResolvedRun.stored(out).config, edited) == []
    moved = make_config(TINY, {"total_steps": 300, "task": "rmdsl/Point1D-Task2-v0"})
    assert stored_differences(out, moved, edited) == [("task", "rmdsl/Point1D-Task1-v0", "rmdsl/Point1D-Task2-v0")]


def test_extending_a_run_records_the_new_budget_and_unfinalises_the_old_model(tmp_path):
    from rmdsl.runs.run_dir import RunDir

    out = tmp_path / "run"
    train(make_config(TINY), out)
    run = RunDir(out)
    longer = make_config(TINY, {"total_steps": 500})
    run.extend(make_config(TINY, {"total_steps": 100}).to_yaml(), 100)  # never shrinks
    assert run.read_config()["total_steps"] == 200 and (out / "final_model.zip").is_file()
    # What a resume to 500 leaves behind when it is killed before the end:
    run.extend(longer.to_yaml(), 500)
    assert run.read_config()["total_steps"] == 500
    assert not (out / "final_model.zip").exists()
    assert run.latest_checkpoint() is not None  # the 200-step model is still there, as a checkpoint
    from rmdsl.learners.evaluation import evaluate_run

    report = evaluate_run(out, episodes=1)
    assert report["model"].endswith("step-000000200/model.zip")
