"""Study files: the grid they make, the settings of each run, and bad files refused at the offending line."""

from __future__ import annotations

import itertools
import sys
from pathlib import Path

import pytest

from rmdsl.cli import main
from rmdsl.errors import SourceError
from rmdsl.runs.names import parse_method
from rmdsl.sweep.study import load_study
from tests.conftest import ROOT

GOOD = """\
name: grid
tasks:
  - rmdsl/Point1D-Task1-v0
  - {task_file}
methods:
  - sac-crm
  - ddpg-crm-shaping
  - name: ddpg-hrm
    preset: original-ddpg-hrm
    set: {{learning_starts: 500, gamma: 0.9}}
seeds: [3, 7]
steps: 3e3
set:
  gamma: 0.95
  net_arch: [64, 64]
out: sweep-out
"""


def _write(tmp_path: Path, text: str, name: str = "study.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_the_grid_is_tasks_by_methods_by_seeds_with_layered_settings(tmp_path):
    (tmp_path / "tasks").mkdir()
    task_file = tmp_path / "tasks" / "task2.rm"
    task_file.write_text((ROOT / "tasks/half_cheetah/task2.rm").read_text())
    study = load_study(_write(tmp_path, GOOD.format(task_file="tasks/task2.rm")))
    assert study.name == "grid" and study.out == (tmp_path / "sweep-out").resolve()
    expected = [
        f"{t}/{m}/seed{s}"
        for t, m, s in itertools.product(["Point1D-Task1-v0", "tasks_task2"], ["sac-crm", "ddpg-crm-shaping", "ddpg-hrm"], [3, 7])
    ]
    assert [r.id for r in study.runs] == expected
    by_id = {r.id: r.config for r in study.runs}
    c = by_id["Point1D-Task1-v0/sac-crm/seed7"]
    assert (c.task, c.algo, c.method, c.shaping, c.seed, c.total_steps) == ("rmdsl/Point1D-Task1-v0", "sac", "crm", False, 7, 3000)
    assert c.gamma == 0.95 and c.net_arch == [64, 64] and c.torch_threads == 1 and c.progress is False
    c = by_id["tasks_task2/ddpg-crm-shaping/seed3"]
    assert c.task == str(task_file.resolve()) and c.algo == "ddpg" and c.shaping is True
    # The method's set beats the study's set, which beats the preset; the preset beats the defaults.
    c = by_id["Point1D-Task1-v0/ddpg-hrm/seed3"]
    assert c.method == "hrm" and c.gamma == 0.9 and c.learning_starts == 500
    assert c.hrm_controller_net_arch == [64, 64] and c.net_arch == [64, 64] and c.critic_l2 == 0.01
    # --out overrides the file's out, relative to the current folder.
    assert load_study(tmp_path / "study.yaml", out=tmp_path / "elsewhere").out == (tmp_path / "elsewhere").resolve()


def test_the_backend_is_part_of_the_method_label(tmp_path):
    text = "tasks: [rmdsl/Point1D-Task1-v0]\nmethods: [sac-crm, sbx-sac-crm]\nseeds: 1\nsteps: 10\nout: o\n"
    runs = load_study(_write(tmp_path, text)).runs
    assert [(r.id, r.config.backend) for r in runs] == [
        ("Point1D-Task1-v0/sac-crm/seed0", "sb3"), ("Point1D-Task1-v0/sbx-sac-crm/seed0", "sbx")]


def test_a_run_seeded_from_skills_is_a_method_of_its_own(tmp_path):
    text = ("tasks: [rmdsl/Point1D-Task1-v0]\nmethods:\n  - sac-crm\n  - name: sac-crm-seeded\n"
            "    set: {init_from_skills: skill1d}\nseeds: 1\nsteps: 10\nout: o\n")
    runs = load_study(_write(tmp_path, text)).runs
    assert [(r.id, r.config.init_from_skills) for r in runs] == [
        ("Point1D-Task1-v0/sac-crm/seed0", None), ("Point1D-Task1-v0/sac-crm-seeded/seed0", "skill1d")]
    assert parse_method("sbx-sac-crm-geoshaping-seeded").label == "sbx-sac-crm-geoshaping-seeded"
    assert parse_method("hrm-ddpg").seeded is False


def test_a_seed_count_means_seeds_from_zero(tmp_path):
    text = "tasks: [rmdsl/Point1D-Task1-v0]\nmethods: [sac-crm]\nseeds: 3\nsteps: 10\nout: o\n"
    assert [r.seed for r in load_study(_write(tmp_path, text)).runs] == [0, 1, 2]


BASE = {
    "tasks": "tasks:\n  - rmdsl/Point1D-Task1-v0\n  - rmdsl/Point1D-Task2-v0\n",
    "methods": "methods:\n  - sac-crm\n  - sac-cross\n",
    "seeds": "seeds: 2\n",
    "steps": "steps: 100\n",
    "set": "set:\n  gamma: 0.9\n",
    "out": "out: o\n",
}

# (what is wrong, the section replaced, its new text with "#<" on the offending line, words of the message)
BAD = [
    ("unknown method", "methods", "methods:\n  - sac-crm\n  - sac-crn  #<\n", ["unknown method 'sac-crn'", "ALGO-METHOD"]),
    ("unknown method in a mapping", "methods", "methods:\n  - sac-crm\n  - name: hrm  #<\n    set: {gamma: 0.9}\n", ["unknown method 'hrm'"]),
    ("unknown task id", "tasks", "tasks:\n  - rmdsl/Point1D-Task1-v0\n  - rmdsl/Point1D-Task9-v0  #<\n", ["unknown task", "Task9"]),
    ("missing task file", "tasks", "tasks:\n  - nowhere/task.rm  #<\n", ["unknown task 'nowhere/task.rm'", "no such file"]),
    ("steps 0", "steps", "steps: 0  #<\n", ["steps must be an integer in [1, 1e12], got 0"]),
    ("negative steps", "steps", "steps: -5  #<\n", ["steps must be", "got -5"]),
    ("steps not a number", "steps", "steps: many  #<\n", ["bad value for steps: 'many'"]),
    ("a method twice", "methods", "methods:\n  - sac-crm\n  - sac-cross\n  - sac-crm  #<\n", ["method sac-crm is listed twice (first on line"]),
    ("a method twice, spelled two ways", "methods", "methods:\n  - sac-crm\n  - crm-sac  #<\n", ["method sac-crm is listed twice"]),
    ("a task twice", "tasks", "tasks:\n  - rmdsl/Point1D-Task1-v0\n  - rmdsl/Point1D-Task1-v0  #<\n", ["task Point1D-Task1-v0 is listed twice"]),
    ("a seed twice", "seeds", "seeds:\n  - 1\n  - 2\n  - 1  #<\n", ["seed 1 is listed twice"]),
    ("a key twice", "steps", "steps: 100\nsteps: 200  #<\n", ["'steps' is given twice"]),
    ("unknown top-level key", "steps", "step: 100  #<\n", ["unknown study key 'step'", "did you mean 'steps'"]),
    ("unknown setting", "set", "set:\n  gamma: 0.9\n  learning_rat: 0.1  #<\n", ["unknown config key 'learning_rat'", "did you mean 'learning_rate'"]),
    ("a grid key in set", "set", "set:\n  seed: 4  #<\n", ["seed is not a setting of a study's set", "seeds:"]),
    ("the backend in set", "methods", "methods:\n  - name: sac-crm\n    set: {backend: sbx}  #<\n", ["backend is not a setting", "sbx-sac-crm"]),
    ("a setting out of range", "set", "set:\n  gamma: 2  #<\n", ["gamma must be a finite number in (0, 1], got 2"]),
    ("unknown method key", "methods", "methods:\n  - name: sac-crm\n    sett: {gamma: 0.9}  #<\n", ["unknown method key 'sett'", "did you mean 'set'"]),
    ("unknown preset", "methods", "methods:\n  - name: ddpg-crm\n    preset: original-ddpg-cr  #<\n", ["unknown preset", "original-ddpg-crm"]),
    ("a preset of another method", "methods", "methods:\n  - name: ddpg-hrm\n    preset: original-ddpg-crm  #<\n", ["trains method crm"]),
    ("settings that do not go together", "methods",
     "methods:\n  - sac-crm\n  - name: ppo-crm  #<\n    set: {normalize_obs: true}\n", ["ppo-crm on Point1D-Task1-v0", "normalize_obs"]),
    ("a seeded label that seeds nothing", "methods", "methods:\n  - sac-crm\n  - sac-crm-seeded  #<\n",
     ["method sac-crm-seeded: its settings make sac-crm runs (seeds nothing)"]),
    ("seeding under an unseeded label", "methods", "methods:\n  - name: sac-crm  #<\n    set: {init_from_skills: sk}\n",
     ["make sac-crm-seeded runs (seeds it from skills)", "name the method sac-crm-seeded"]),
    ("no methods", "methods", "methods: []  #<\n", ["methods: lists at least one method"]),
    ("not YAML", "set", "set: {gamma: [0.9}  #<\n", ["not valid YAML"]),
]


def _study_text(section: str, replacement: str) -> str:
    return "".join(replacement if k == section else v for k, v in BASE.items())


@pytest.mark.parametrize("what, section, replacement, words", BAD, ids=[b[0] for b in BAD])
def test_a_bad_study_file_is_refused_at_the_offending_line(tmp_path, capsys, what, section, replacement, words):
    text = _study_text(section, replacement)
    line = next(i for i, ln in enumerate(text.splitlines(), 1) if "#<" in ln)
    path = _write(tmp_path, text)
    with pytest.raises(SourceError) as info:
        load_study(path)
    assert info.value.span is not None and info.value.span.line == line, info.value.render()
    assert main(["sweep", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"{path}:{line}:" in err and "Traceback" not in err
    for w in words:
        assert w in err, err
    assert not (tmp_path / "o").exists()  # nothing ran


def test_a_study_without_a_required_key_names_it(tmp_path, capsys):
    path = _write(tmp_path, "tasks: [rmdsl/Point1D-Task1-v0]\nmethods: [sac-crm]\nout: o\n")
    assert main(["sweep", str(path)]) == 2
    assert "lacks seeds, steps" in capsys.readouterr().err


def test_a_task_file_that_does_not_compile_is_located_in_both_files(tmp_path, capsys):
    (tmp_path / "bad.rm").write_text("task t\nspec eventually(nope)\n")
    path = _write(tmp_path, _study_text("tasks", "tasks:\n  - bad.rm\n"))
    assert main(["sweep", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"{path}:2:" in err and "bad.rm does not compile" in err and f"{tmp_path / 'bad.rm'}:" in err


def test_cli_flags_are_checked(tmp_path, capsys):
    path = _write(tmp_path, "".join(BASE.values()))
    assert main(["sweep", str(path), "--workers", "0"]) == 2
    assert "--workers must be an integer in [1, 4096], got '0'" in capsys.readouterr().err
    assert main(["sweep", str(path), "--address", "auto"]) == 2
    assert "--address applies to --backend ray only" in capsys.readouterr().err


def test_the_ray_backend_without_ray_names_the_extra(tmp_path, capsys, monkeypatch):
    path = _write(tmp_path, "".join(BASE.values()))
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` fails as if it were not installed
    assert main(["sweep", str(path), "--backend", "ray"]) == 2
    err = capsys.readouterr().err
    assert 'pip install "rmdsl[ray]"' in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_a_second_sweep_in_the_same_directory_is_refused(tmp_path, capsys):
    fcntl = pytest.importorskip("fcntl")
    path = _write(tmp_path, "".join(BASE.values()))
    lock = tmp_path / "o" / ".sweep" / "lock"
    lock.parent.mkdir(parents=True)
    with open(lock, "w") as held:
        held.write("pid 4242 on elsewhere\n")
        held.flush()
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as a running sweep holds it
        assert main(["sweep", str(path)]) == 2
    err = capsys.readouterr().err
    assert "a sweep is already running in" in err and "pid 4242 on elsewhere" in err
    assert not list((tmp_path / "o").glob("Point1D*"))  # nothing ran


def test_ray_tasks_ask_for_the_cpus_and_gpus_of_their_run(tmp_path):
    from rmdsl.sweep.ray_backend import task_resources

    text = _study_text("set", "set:\n  torch_threads: 3\n").replace("methods:\n  - sac-crm\n  - sac-cross\n",
                                                                     "methods:\n  - sac-crm\n  - {name: sac-cross, set: {device: cuda}}\n")
    runs = {r.method_label: r.config.to_dict() for r in load_study(_write(tmp_path, text)).runs}
    assert task_resources(runs["sac-crm"], None) == {"num_cpus": 3, "num_gpus": 0}
    assert task_resources(runs["sac-cross"], None) == {"num_cpus": 3, "num_gpus": 1}
    assert task_resources(runs["sac-crm"], 0.5) == {"num_cpus": 3, "num_gpus": 0.5}


def test_a_task_may_carry_its_own_step_budget(tmp_path):
    text = """\
tasks:
  - {task: rmdsl/Point1D-Task1-v0, steps: 1e4}
  - rmdsl/Point1D-Task3-v0
methods: [sac-crm]
seeds: 1
steps: 3000
out: o
"""
    study = load_study(_write(tmp_path, text))
    assert {r.id: r.total_steps for r in study.runs} == {
        "Point1D-Task1-v0/sac-crm/seed0": 10_000, "Point1D-Task3-v0/sac-crm/seed0": 3000}


@pytest.mark.parametrize(
    "entry, message",
    [
        ("{task: rmdsl/Point1D-Task1-v0, stpes: 10}", ":2:.*unknown task key 'stpes'; did you mean 'steps'"),
        ("{steps: 10}", ":2:.*needs a task:"),
        ("{task: rmdsl/Point1D-Task1-v0, steps: 0}", ":2:.*steps"),
        ("{task: rmdsl/NoSuch-v0, steps: 10}", ":2:.*unknown task 'rmdsl/NoSuch-v0'"),
    ],
)
def test_bad_task_mappings_are_located(tmp_path, entry, message):
    text = f"tasks:\n  - {entry}\nmethods: [sac-crm]\nseeds: 1\nsteps: 3000\nout: o\n"
    with pytest.raises(SourceError, match=message):
        load_study(_write(tmp_path, text))


def test_the_eight_tasks_study_has_the_issue_budgets():
    study = load_study(ROOT / "examples/studies/eight-tasks.yaml")
    budgets = {r.task_label: r.total_steps for r in study.runs}
    assert len(budgets) == 8
    assert all(v == 400_000 for k, v in budgets.items() if "HalfCheetah" in k)
    assert all(v == 1_000_000 for k, v in budgets.items() if "Ant" in k)
    crossq = [r.config for r in study.runs if r.method_label == "sbx-crossq-crm"]
    assert len(crossq) == 16 and all(c.learning_rate == 1e-3 and c.backend == "sbx" for c in crossq)
    hrm = [r.config for r in study.runs if r.method_label == "ddpg-hrm"]  # the preset original-ddpg-hrm
    assert len(hrm) == 16 and all(c.method == "hrm" and c.algo == "ddpg" and c.param_noise == 0.2
                                  and c.hrm_r_max == 1000.0 and c.eval_every == 10_000 for c in hrm)
