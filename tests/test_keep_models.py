"""``keep_models``: every checkpoint's model kept, and ``rmc eval``/``rmc solve --step N`` to use one.

Only the newest two checkpoints survive (their replay buffers are large),
so without it a learner that solved a task and lost it again keeps only its
later policy. The reference for a kept model is another run of the same seed
that checkpointed at that step and no other before it: training is
deterministic per seed on the CPU, so the two policies must be equal
parameter for parameter. (A checkpoint during training is written at the
end of a rollout, before that rollout's updates; the last one after them.)
"""

from __future__ import annotations

import os

import pytest
import torch

from rmdsl.cli import main
from rmdsl.errors import RmdslError
from rmdsl.learners import make_config, train
from rmdsl.learners.evaluation import evaluate_run
from rmdsl.runs.run_dir import CHECKPOINTS, FINAL_MODEL, KEEP_CHECKPOINTS, MODELS, RunDir

TASK = """task marks "Two marks on the line."
env "rmdsl/PointMass1D-v0"
max_steps 50
prop p = x >= 0.2
prop q = x <= -0.2
spec forever(p then q)
reward cycle 1
"""
FAST = {"algo": "sac", "net_arch": [16], "learning_starts": 50, "batch_size": 32, "buffer_size": 2000,
        "eval_every": 0, "checkpoint_every": 100, "total_steps": 400, "progress": False}


class _Model:
    """Stands in for a learner: ``save`` writes bytes that name the step."""

    def __init__(self) -> None:
        self.step = 0

    def save(self, path) -> None:
        with open(path, "wb") as f:
            f.write(f"model of step {self.step}".encode())


def _checkpoints(run: RunDir, model: _Model, steps, keep: bool) -> None:
    for step in steps:
        model.step = step
        run.save_checkpoint(model, step, {"episodes": 0, "in_progress": []}, save_buffer=False, keep_model=keep)


def test_every_checkpoints_model_is_kept_where_the_checkpoints_go(tmp_path):
    run = RunDir(tmp_path / "run")
    run.path.mkdir()
    _checkpoints(run, _Model(), (100, 200, 300, 400), keep=True)
    assert len(run.checkpoint_dirs()) == KEEP_CHECKPOINTS
    kept = run.kept_models()
    assert list(kept) == [100, 200, 300, 400]
    for step, path in kept.items():
        assert path.read_bytes() == f"model of step {step}".encode()
        assert path.parent == run.path / MODELS
    # A kept model and its checkpoint's are one file, not two copies.
    assert os.path.samefile(kept[400], run.path / CHECKPOINTS / "step-000000400" / "model.zip")
    assert not [p for p in (run.path / MODELS).iterdir() if p.name.startswith(".")]  # no leftovers


def test_the_models_to_try_best_first(tmp_path):
    run = RunDir(tmp_path / "run")
    run.path.mkdir()
    with pytest.raises(RmdslError, match="no final model and no checkpoint"):
        run.models_to_try()
    _checkpoints(run, _Model(), (100, 200, 300), keep=True)
    ckpt = {s: run.path / CHECKPOINTS / f"step-{s:09d}" / "model.zip" for s in (200, 300)}
    assert run.models_to_try() == [ckpt[300], ckpt[200]]
    (run.path / FINAL_MODEL).write_bytes(b"final")
    assert run.models_to_try() == [run.path / FINAL_MODEL, ckpt[300], ckpt[200]]
    assert run.models_to_try(100) == [run.kept_models()[100]]  # its checkpoint is gone
    assert run.models_to_try(300) == [ckpt[300], run.kept_models()[300]]  # the one with a manifest first
    with pytest.raises(RmdslError, match=r"no model at step 150; models at steps: 100, 200, 300$"):
        run.models_to_try(150)


def test_without_keep_models_only_the_checkpoints_steps_are_there_and_the_error_says_how(tmp_path):
    run = RunDir(tmp_path / "run")
    run.path.mkdir()
    _checkpoints(run, _Model(), (100, 200, 300), keep=False)
    assert run.kept_models() == {} and not (run.path / MODELS).exists()
    with pytest.raises(RmdslError, match=r"models at steps: 200, 300 \(keep_models: true keeps every"):
        run.models_to_try(100)


def _params(model) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in model.policy.state_dict().items()}


def test_a_kept_model_is_the_policy_of_its_step(tmp_path, capsys):
    task = tmp_path / "marks.rm"
    task.write_text(TASK, encoding="utf-8")
    long_run = tmp_path / "long"
    train(make_config(FAST, {"task": str(task), "keep_models": True}), long_run)
    assert list(RunDir(long_run).kept_models()) == [100, 200, 300, 400]
    # The reference: the same seed checkpointed at step 200 only (step 200's checkpoint of the long run is gone).
    short_run = tmp_path / "short"
    train(make_config(FAST, {"task": str(task), "total_steps": 300, "checkpoint_every": 200, "keep_models": True}),
          short_run)
    assert 200 not in {int(c.name.split("-")[1]) for c in RunDir(long_run).checkpoint_dirs()}

    from rmdsl.learners.evaluation import _load_best_model  # noqa: PLC2701 - the loader under test
    from rmdsl.learners.factory import build_env
    from rmdsl.learners.resolved_run import ResolvedRun

    resolved = ResolvedRun.stored(long_run, progress=False)
    env = build_env(resolved, shaped=False)
    kept, kept_path = _load_best_model(RunDir(long_run), resolved, env, step=200)
    final, _ = _load_best_model(RunDir(long_run), resolved, env)
    reference, _ = _load_best_model(RunDir(short_run), ResolvedRun.stored(short_run, progress=False), env, step=200)
    env.close()
    assert kept_path == RunDir(long_run).kept_models()[200]
    a, b, c = _params(kept), _params(reference), _params(final)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)  # learning went on after step 200

    report = evaluate_run(long_run, 2, seed=0, step=200)
    assert report["model"] == str(kept_path)
    assert main(["eval", str(long_run), "--step", "200", "--episodes", "1"]) == 0
    assert f"{MODELS}/step-000000200.zip" in capsys.readouterr().out
    assert main(["eval", str(long_run), "--step", "150"]) == 2
    err = capsys.readouterr().err
    assert "no model at step 150; models at steps: 100, 200, 300, 400" in err and "Traceback" not in err, err


@pytest.mark.parametrize("step", ["abc", "-1", "1.5"])
def test_a_step_that_is_no_count_exits_2_with_a_message(tmp_path, capsys, step):
    for command in (["eval", str(tmp_path)], ["solve", "rmdsl/Point1D-Task1-v0", "--skills", str(tmp_path)]):
        assert main([*command, "--step", step]) == 2
        err = capsys.readouterr().err
        assert "--step" in err and "Traceback" not in err, err


def test_a_skill_keeps_its_models_and_rmc_solve_uses_the_one_asked_for(tmp_path, capsys):
    out = tmp_path / "skill"
    sets = ["learning_starts=10000", "net_arch=[8]", "checkpoint_every=100", "eval_every=0", "keep_models=true",
            "max_episode_steps=50"]
    assert main(["skills", "point1d", "--steps", "200", "--out", str(out), "--no-progress",
                 *[f"--set={s}" for s in sets]]) == 0
    assert list(RunDir(out).kept_models()) == [100, 200]
    capsys.readouterr()
    assert main(["solve", "rmdsl/Point1D-Task1-v0", "--skills", str(out), "--step", "100", "--episodes", "1"]) in (0, 1)
    assert "(its model of step 100)" in capsys.readouterr().out
    assert main(["solve", "rmdsl/Point1D-Task1-v0", "--skills", str(out), "--step", "150", "--episodes", "1"]) == 2
    assert "no model at step 150; models at steps: 100, 200" in capsys.readouterr().err
    # A skill run resumed with --no-keep-models: the models kept so far stay, new checkpoints' are not kept.
    assert main(["skills", "--resume", str(out), "--steps", "300", "--no-keep-models", "--no-progress"]) == 0
    assert list(RunDir(out).kept_models()) == [100, 200]


def test_it_can_be_turned_on_when_a_run_resumes_and_keeps_the_checkpoint_resumed_from(tmp_path, capsys):
    task = tmp_path / "marks.rm"
    task.write_text(TASK, encoding="utf-8")
    out = tmp_path / "run"
    sets = [f"--set={k}={v}" for k, v in FAST.items() if k not in ("algo", "total_steps", "progress")]
    assert main(["train", str(task), "--algo", "sac", "--steps", "200", "--out", str(out), "--no-progress", *sets]) == 0
    assert RunDir(out).kept_models() == {}
    assert main(["train", "--resume", str(out), "--steps", "400", "--keep-models", "--no-progress"]) == 0
    assert list(RunDir(out).kept_models()) == [200, 300, 400]
    assert "keep_models: true" in (out / "config.yaml").read_text()
    # A sweep or resume that says nothing keeps the stored setting; --no-keep-models stops keeping new ones.
    assert main(["train", "--resume", str(out), "--steps", "500", "--no-keep-models", "--no-progress"]) == 0
    assert list(RunDir(out).kept_models()) == [200, 300, 400] and "keep_models: false" in (out / "config.yaml").read_text()
    capsys.readouterr()


def test_a_models_entry_that_is_not_the_runs_folder_is_refused(tmp_path):
    run = RunDir(tmp_path / "run")
    run.path.mkdir()
    (tmp_path / "elsewhere").mkdir()
    (run.path / MODELS).symlink_to(tmp_path / "elsewhere")
    with pytest.raises(RmdslError, match="is not a folder of this run's models"):
        _checkpoints(run, _Model(), (100,), keep=True)
    assert list((tmp_path / "elsewhere").iterdir()) == []
