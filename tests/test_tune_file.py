"""Tuning files (rmc tune): what they mean, and every mistake an error at its file:line.

Parsing needs neither Optuna nor torch: these tests train nothing. That
``rmc tune`` turns these errors into exit 2 is in tests/test_tune.py.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from rmdsl.errors import SourceError
from rmdsl.runs.config import load_yaml, make_config
from rmdsl.tune import load_tuning
from rmdsl.tune.objective import Evaluation, Objective, RunEvaluations, trial_value

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples" / "tuning").glob("*.yaml"))

GOOD = """\
tasks: [rmdsl/Point1D-Task1-v0]
method: sac-crm
set: {net_arch: [32, 32], eval_every: 500, checkpoint_every: 500}
space:
  learning_rate: {log_uniform: [1e-5, 1e-2]}
  batch_size: {int: [32, 256], log: true}
  tau: {uniform: [0.005, 0.05], step: 0.005}
objective: final
steps: 3000
trials: 4
out: out
"""


def _with_space(text: str, lines: str) -> str:
    """``text`` with ``lines`` added at the end of its space."""
    return text.replace("objective:", lines + "objective:", 1)


def _error(path: Path) -> str:
    """The rendered error of a bad tuning file (what rmc tune prints before exiting 2)."""
    with pytest.raises(SourceError) as info:
        load_tuning(path)
    return info.value.render()


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "t.yaml"
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


def test_the_shipped_tuning_files_parse():
    assert EXAMPLES, "examples/tuning/ holds the tuning files"
    for path in EXAMPLES:
        tuning = load_tuning(path)
        assert tuning.space and tuning.trials >= 1
        for task in tuning.tasks:  # every trial at the ends of its space is a run rmc train takes
            for d in tuning.space:
                for value in d.corners():
                    tuning.config(task, tuning.seeds[0], {d.key: value})


def test_what_a_tuning_file_means(tmp_path):
    path = _write(tmp_path, _with_space(GOOD, "  activation: {categorical: [relu, tanh]}\n"))
    t = load_tuning(path)
    assert t.name == "t" and t.out == (tmp_path / "out").resolve()
    assert t.storage == f"sqlite:///{(tmp_path / 'out' / 'study.db').resolve()}"
    assert [(d.key, d.kind, d.log) for d in t.space] == [
        ("learning_rate", "log_uniform", True), ("batch_size", "int", True), ("tau", "uniform", False),
        ("activation", "categorical", False)]
    assert t.seeds == (0,) and t.objective == Objective("final") and t.objective.direction == "maximize"
    assert t.pruner.name == "median" and t.pruner.warmup_steps == 1000  # a third of the budget
    assert t.sampler.name == "tpe" and t.sampler.seed is None
    config = t.config(t.tasks[0], 3, {"learning_rate": 1e-3, "batch_size": 64})
    assert (config.algo, config.method, config.seed, config.total_steps, config.progress) == ("sac", "crm", 3, 3000, False)
    assert (config.learning_rate, config.batch_size, config.net_arch, config.torch_threads) == (1e-3, 64, [32, 32], 1)
    runs = t.runs("trials/7", {"learning_rate": 1e-3})
    assert [r.id for r in runs] == ["trials/7/Point1D-Task1-v0/seed0"]


def test_categorical_values_that_optuna_cannot_store_go_by_their_yaml_text(tmp_path):
    path = _write(tmp_path, _with_space(GOOD, "  net_arch: {categorical: [[64, 64], [256, 256]]}\n")
                  .replace("set: {net_arch: [32, 32], ", "set: {"))
    d = load_tuning(path).dimension("net_arch")
    assert d.labels() == ("[64, 64]", "[256, 256]")
    assert d.value("[256, 256]") == [256, 256] and d.param([64, 64]) == "[64, 64]"


def test_a_relative_sqlite_storage_is_relative_to_the_file(tmp_path):
    path = _write(tmp_path, GOOD + "storage: sqlite:///db/search.db\n")
    assert load_tuning(path).storage == f"sqlite:///{(tmp_path / 'db' / 'search.db').resolve()}"
    path = _write(tmp_path, GOOD + "storage: postgresql://tuner@db.example/rmdsl\n")
    assert load_tuning(path).storage == "postgresql://tuner@db.example/rmdsl"


def test_the_identity_ignores_what_may_change_between_reruns(tmp_path):
    a = load_tuning(_write(tmp_path, GOOD))
    b = load_tuning(_write(tmp_path, GOOD.replace("trials: 4", "trials: 40") + "pruner: none\nretries: 5\n"))
    assert a.identity() == b.identity()
    c = load_tuning(_write(tmp_path, GOOD.replace("[1e-5, 1e-2]", "[1e-5, 1e-1]")))
    assert c.identity()["space"] != a.identity()["space"]


# -- objectives ---------------------------------------------------------------------
def _run(rows, budget=300, finished=True, repeating=True, episodes=5):
    evals = tuple(Evaluation(s, r, c, k) for s, r, c, k in rows)
    return RunEvaluations(evals, budget, finished, repeating, episodes)


def test_objectives_read_the_evaluations():
    run = _run([(100, 10.0, 0, 0), (200, 30.0, 3, 0), (300, 20.0, 4, 0)])
    assert Objective("final").run_value(run) == 20.0
    assert Objective("final").run_value(run, 250) == 30.0
    assert Objective("auc").run_value(run) == 20.0
    assert Objective("solved").run_value(run) == 200.0  # the first evaluation with every episode >= 3 cycles
    assert Objective("solved", completions=5).run_value(run) == 600.0  # never: twice the budget
    terminating = _run([(100, 0.0, 0, 3), (200, 0.0, 0, 4)], repeating=False)
    assert Objective("solved").run_value(terminating) == 200.0  # 4 of 5 episodes succeed (80%)
    assert Objective("final").run_value(_run([])) is None
    assert trial_value(Objective("final"), [run, _run([(300, 40.0, 0, 0)])]) == 30.0


def test_a_value_is_settled_once_no_later_evaluation_can_change_it():
    from dataclasses import replace

    unsolved = _run([(100, 10.0, 2, 0), (200, 30.0, 2, 0)], budget=500, finished=False)
    solved = _run([(100, 10.0, 2, 0), (200, 30.0, 3, 0)], budget=500, finished=False)
    # From the definition: a settled value is the one every continuation of the evaluations gives.
    later = [(300, -5.0, 0, 0), (400, 99.0, 9, 5)]
    for name in ("final", "auc", "solved"):
        objective = Objective(name)
        for run in (unsolved, solved):
            if objective.settled(run):
                for tail in (later[:1], later):
                    longer = replace(run, evaluations=run.evaluations + _run(tail).evaluations)
                    assert objective.run_value(longer) == objective.run_value(run), (name, run, tail)
    assert Objective("solved").settled(solved) and not Objective("solved").settled(unsolved)
    assert not Objective("final").settled(solved) and not Objective("auc").settled(solved)
    assert all(Objective(n).settled(replace(unsolved, finished=True)) for n in ("final", "auc", "solved"))
    terminating = _run([(100, 0.0, 0, 4)], finished=False, repeating=False)
    assert Objective("solved").settled(terminating)


def test_a_trial_is_valued_at_a_step_only_once_every_run_got_there():
    a = _run([(100, 10.0, 0, 0), (200, 30.0, 0, 0)], finished=False)
    b = _run([(100, 20.0, 0, 0)], finished=False)
    final = Objective("final")
    assert final.value_at([a, b], 100) == 15.0
    assert final.value_at([a, b], 200) is None  # b has not evaluated at 200 yet
    short = _run([(100, 20.0, 0, 0)], budget=100, finished=True)  # a task with a smaller budget: done
    assert final.value_at([a, short], 200) == 25.0


# -- mistakes: errors at file:line -----------------------------------------------------------
BAD = {
    "unknown key": ("trails: 4\n", 12, "unknown tuning key 'trails'; did you mean 'trials'"),
    "unknown config key": ("space: {learning_rat: {uniform: [0.1, 0.2]}}", 4, "did you mean 'learning_rate'"),
    "grid key": ("space: {seed: {int: [0, 9]}}", 4, "seed cannot be searched"),
    "distribution of another kind": ("space: {batch_size: {log_uniform: [32, 256]}}", 4, "use int: [LOW, HIGH]"),
    "bound outside the rule": ("space:\n  learning_rate: {log_uniform: [1e-5, 2]}", 5,
                               "learning_rate must be a finite number in (0, 1]"),
    "integer never rounded": ("space:\n  batch_size: {int: [32, 64.5]}", 5, "never rounded"),
    "empty range": ("space:\n  learning_rate: {uniform: [0.01, 0.001]}", 5, "low must be below high"),
    "log from 0": ("space:\n  action_noise: {log_uniform: [0, 1]}", 5, "a logarithmic range needs a low above 0"),
    "step with log": ("space:\n  batch_size: {int: [32, 256], log: true, step: 32}", 5, "step and a logarithmic range"),
    "unknown option": ("space:\n  learning_rate: {uniform: [0.001, 0.01], lg: true}", 5, "unknown option 'lg'"),
    "two distributions": ("space:\n  learning_rate: {uniform: [0.001, 0.01], log_uniform: [0.001, 0.01]}", 5,
                          "2 distributions"),
    "duplicate choice": ("space:\n  activation:\n    categorical: [relu, tanh, relu]", 6, "'relu' is listed twice"),
    "searched and fixed": ("space: {net_arch: {categorical: [[8], [16]]}}", 4, "fixed by set: on line 3"),
    "a combination rmc train refuses": ("method: sbx-crossq-crm\nspace: {batch_size: {int: [1, 8]}}", 4,
                                        "batch_size = 1"),
}


def _bad_text(change: str) -> str:
    """GOOD with ``change``: a replacement for its method and space lines, or a line added at its end."""
    base = GOOD
    if change.startswith("space:") or change.startswith("method:"):
        head, _, rest = base.partition("space:\n")
        _, _, tail = rest.partition("objective:")
        if change.startswith("method:"):
            method, _, change = change.partition("\n")
            head = head.replace("method: sac-crm", method)
        return head + change + "\nobjective:" + tail
    return base + change


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_tuning_files_are_errors_at_file_line(tmp_path, name):
    change, line, message = BAD[name]
    path = _write(tmp_path, _bad_text(change))
    err = _error(path)
    assert f"{path}:{line}:" in err, err
    assert message in err, err


#: (old line of GOOD or None to append, the new text, the line of the error, its message)
MORE_BAD = [
    ("objective: final\n", "objective: finall\n", 8, "did you mean 'final'"),
    (None, "pruner: {name: median, warmup: 100}\n", 12, "unknown pruner option 'warmup'"),
    (None, "sampler: grid\n", 12, "unknown sampler 'grid'"),
    ("trials: 4\n", "trials: 0\n", 10, "trials must be an integer in [1, 100000], got 0"),
    ("method: sac-crm\n", "method: sac-crn\n", 2, "unknown method 'sac-crn'"),
    ("set: {net_arch: [32, 32], eval_every: 500, checkpoint_every: 500}\n", "set: {net_arch: [32, 32]}\n", 9,
     "eval_every is 50000, it must be in [1, 3000]"),  # the default: at the budget it exceeds
    ("set: {net_arch: [32, 32], eval_every: 500, checkpoint_every: 500}\n", "set: {net_arch: [32, 32],\n"
     "      eval_every: 5000}\n", 4, "eval_every is 5000, it must be in [1, 3000]"),
    (None, "storage: study.db\n", 12, "storage is an Optuna storage URL"),
    (None, "enqueue:\n  - {learning_rate: 0.5}\n", 13, "lies outside its space"),
    (None, "seeds: [0, 1, 0]\n", 12, "seed 0 is listed twice"),
    (None, "pruner: {name: median, warmup_steps: 5000}\n", 12, "beyond the budget"),
    ("set: {net_arch: [32, 32], eval_every: 500, checkpoint_every: 500}\n",
     "set: {net_arch: [32, 32], eval_every: 500,\n      stop_when_solved: true}\n", 4,
     "stop_when_solved would end the runs where the final objective does not read them"),
]


@pytest.mark.parametrize("old,new,line,message", MORE_BAD)
def test_more_bad_entries_are_located(tmp_path, old, new, line, message):
    base = GOOD
    assert old is None or old in base
    path = _write(tmp_path, base + new if old is None else base.replace(old, new))
    err = _error(path)
    assert f"{path}:{line}:" in err, err
    assert message in err, err


def test_stop_when_solved_is_refused_where_training_stops_on_another_criterion(tmp_path):
    text = GOOD.replace("eval_every: 500,", "eval_every: 500, stop_when_solved: true,")
    err = _error(_write(tmp_path, text.replace("objective: final", "objective: {name: solved, completions: 5}")))
    assert "t.yaml:3:62:" in err and "where the solved objective does not read them as solved" in err, err
    # With the default criterion the tuner turns it on itself; saying so too is harmless.
    assert load_tuning(_write(tmp_path, text.replace("objective: final", "objective: solved"))).objective.stops_training


def test_errors_are_source_errors_with_the_file(tmp_path):
    path = _write(tmp_path, "tasks: [rmdsl/Point1D-Task1-v0]\n")
    with pytest.raises(SourceError) as info:
        load_tuning(path)
    assert "lacks method, space, steps, trials, out" in info.value.message


def test_a_best_config_is_a_config_rmc_train_takes(tmp_path):
    from rmdsl.tune.best import best_config

    import yaml

    t = load_tuning(_write(tmp_path, GOOD))
    text = yaml.safe_dump(best_config(t, {"learning_rate": 1.5e-3, "batch_size": 64, "tau": 0.01}), sort_keys=False)
    (tmp_path / "best.yaml").write_text(text)
    config = make_config(load_yaml(tmp_path / "best.yaml"), {"task": "rmdsl/Point1D-Task1-v0"})
    assert (config.algo, config.method, config.learning_rate, config.batch_size, config.tau, config.net_arch) == (
        "sac", "crm", 1.5e-3, 64, 0.01, [32, 32])
