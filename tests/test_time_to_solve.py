"""benchmarks/time_to_solve.py's reading of a run (first solved evaluation, whether it held), and collecting evidence."""

from __future__ import annotations

import importlib.util
import shutil
import sys
from pathlib import Path

from rmdsl.report.evidence import collect

ROOT = Path(__file__).resolve().parents[1]
RUN = ROOT / "results" / "eight-tasks" / "half_cheetah_task4" / "ddpg-hrm" / "seed0"  # a terminating task, 5 episodes


def _script():
    spec = importlib.util.spec_from_file_location("time_to_solve", ROOT / "benchmarks" / "time_to_solve.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def _write_evaluations(run: Path, successes: list[int]) -> None:
    rows = ["step,mean_return,min_return,max_return,mean_completions,min_completions,successes,hours"]
    rows += [f"{10_000 * (i + 1)},{200.0 * k},0,0,{k / 5},{int(k == 5)},{k},{0.01 * (i + 1)}" for i, k in enumerate(successes)]
    (run / "eval.csv").write_text("\n".join(rows) + "\n")


def _run_with_successes(tmp_path: Path, successes: list[int]) -> Path:
    run = tmp_path / "half_cheetah_task4" / "ddpg-hrm" / "seed0"
    shutil.copytree(RUN, run)
    _write_evaluations(run, successes)
    return run


def test_solved_is_the_first_evaluation_that_meets_the_criterion_and_held_counts_the_rest(tmp_path):
    tts = _script()
    # 4 of 5 episodes done solves a terminating task; 3 does not.
    o = tts.outcome(_run_with_successes(tmp_path, [0, 3, 4, 5, 2, 0, 4, 5]))
    assert o.solved.step == 30_000 and o.solved.hours == 0.03
    assert o.held == (4, 6)  # 30k, 40k, 70k, 80k of the six evaluations from 30k on
    assert "| 4 of 6 |" in tts.table([o], {})


def test_a_run_never_solved_has_nothing_held(tmp_path):
    tts = _script()
    o = tts.outcome(_run_with_successes(tmp_path, [0, 1, 3, 2]))
    assert o.solved is None and o.held == (0, 0)
    row = [line for line in tts.table([o], {}).splitlines() if line.startswith("| half_cheetah_task4")][0]
    assert "not by" in row and "| - |" in row


def test_collect_never_replaces_a_copy_that_got_further(tmp_path, capsys):
    longer = _run_with_successes(tmp_path / "results", [0, 1, 3, 2])  # 40k steps of evaluations
    shorter = _run_with_successes(tmp_path / "runs", [0])  # the same run id, started again: 10k
    (shorter / "episodes.csv").write_text("step,episode,return\n10000,10,-5.0\n")
    (longer / "episodes.csv").write_text("step,episode,return\n40000,40,-5.0\n")
    kept = (longer / "eval.csv").read_text()
    assert collect(tmp_path / "runs", tmp_path / "results") == []
    assert (longer / "eval.csv").read_text() == kept
    assert "kept" in capsys.readouterr().err
    # Once the new run has got further, it is collected.
    (shorter / "episodes.csv").write_text("step,episode,return\n50000,50,-5.0\n")
    assert collect(tmp_path / "runs", tmp_path / "results") == [longer]
    assert (longer / "episodes.csv").read_text().startswith("step,episode,return\n50000")


def test_collect_prefers_a_finished_run_to_a_copy_that_trained_longer_unfinished(tmp_path, capsys):
    # A copy killed at 40k unsolved; the rerun stopped at its solved evaluation at 20k (stop_when_solved).
    unfinished = _run_with_successes(tmp_path / "results", [0, 1, 3, 2])
    solved = _run_with_successes(tmp_path / "runs", [0, 4])
    (unfinished / "episodes.csv").write_text("step,episode,return\n40000,40,-5.0\n")
    (solved / "episodes.csv").write_text("step,episode,return\n20000,20,-5.0\n")
    assert collect(tmp_path / "runs", tmp_path / "results") == []  # unfinished both: the longer copy stays
    (solved / "solved.json").write_text('{"step": 20000}\n')
    assert collect(tmp_path / "runs", tmp_path / "results") == [unfinished]
    assert (unfinished / "solved.json").is_file()
    assert (unfinished / "episodes.csv").read_text().endswith("20000,20,-5.0\n")
    # Trained on past its solve (the same run, further on: its evaluations continue the copy's), it is collected.
    (solved / "solved.json").unlink()
    _write_evaluations(solved, [0, 4, 5])
    (solved / "episodes.csv").write_text("step,episode,return\n30000,30,-5.0\n")
    assert collect(tmp_path / "runs", tmp_path / "results") == [unfinished]
    assert not (unfinished / "solved.json").exists()
    # But a finished copy is not replaced by a rerun from scratch that has not finished yet, however long.
    (unfinished / "solved.json").write_text('{"step": 20000}\n')
    _write_evaluations(solved, [0, 1, 2, 1, 0, 1, 2, 1, 3])
    (solved / "episodes.csv").write_text("step,episode,return\n90000,90,-5.0\n")
    capsys.readouterr()
    assert collect(tmp_path / "runs", tmp_path / "results") == []
    assert "it finished (30000 steps), the run has not (90000 steps)" in capsys.readouterr().err


def test_collect_never_replaces_a_copy_of_another_run(tmp_path, capsys):
    import yaml

    copy = _run_with_successes(tmp_path / "results", [0])
    run = _run_with_successes(tmp_path / "runs", [0, 1])
    (copy / "episodes.csv").write_text("step,episode,return\n10000,10,-5.0\n")
    (run / "episodes.csv").write_text("step,episode,return\n20000,20,-5.0\n")
    config = yaml.safe_load((run / "config.yaml").read_text())
    # Settings a resumed run may change, the task's name and keys rmdsl added since do not make another run.
    # And a key stored at its former default, now at its current one (hrm_r_max: 1000, now null).
    assert config["hrm_r_max"] == 1000.0
    changed = {**config, "total_steps": 10**6, "progress": True, "task": "/elsewhere/task4.rm", "keep_models": False,
               "hrm_r_max": None}
    (run / "config.yaml").write_text(yaml.safe_dump(changed))
    assert collect(tmp_path / "runs", tmp_path / "results") == [copy]
    (run / "config.yaml").write_text(yaml.safe_dump({**changed, "learning_rate": 0.5}))
    (run / "episodes.csv").write_text("step,episode,return\n30000,30,-5.0\n")
    assert collect(tmp_path / "runs", tmp_path / "results") == []
    assert "another run (learning_rate differ)" in capsys.readouterr().err
    (run / "config.yaml").write_text(yaml.safe_dump(changed))
    (run / "task.rm").write_text("task other \"another task\"\n")
    assert collect(tmp_path / "runs", tmp_path / "results") == []
    assert "another run (task.rm differ)" in capsys.readouterr().err


def test_collect_takes_a_finished_copys_continuation_and_keeps_a_longer_finished_copy(tmp_path, capsys):
    import yaml

    copy = _run_with_successes(tmp_path / "results", [0, 1, 2])
    run = _run_with_successes(tmp_path / "runs", [0, 1, 2])
    config = yaml.safe_load((RUN / "config.yaml").read_text())
    for path, steps in ((copy, 30000), (run, 30000)):
        (path / "config.yaml").write_text(yaml.safe_dump({**config, "total_steps": 30000}))
        (path / "episodes.csv").write_text(f"step,episode,return\n{steps},10,-5.0\n")
    # The copy finished its 30k budget; the run, resumed with --steps 60000, went on from there.
    (run / "config.yaml").write_text(yaml.safe_dump({**config, "total_steps": 60000}))
    _write_evaluations(run, [0, 1, 2, 3])
    (run / "episodes.csv").write_text("step,episode,return\n40000,10,-5.0\n")
    assert collect(tmp_path / "runs", tmp_path / "results") == [copy]
    # Both finished, the copy the longer one: a rerun from scratch with a smaller budget does not replace it.
    (copy / "config.yaml").write_text(yaml.safe_dump({**config, "total_steps": 40000}))
    (run / "config.yaml").write_text(yaml.safe_dump({**config, "total_steps": 20000}))
    _write_evaluations(run, [1, 1])
    (run / "episodes.csv").write_text("step,episode,return\n20000,10,-5.0\n")
    assert collect(tmp_path / "runs", tmp_path / "results") == []
    assert "it got further (40000 steps, the run 20000)" in capsys.readouterr().err
