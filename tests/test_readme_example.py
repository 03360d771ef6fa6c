"""README's "Writing a task for your own environment" ends in a working example: this runs it.

The task file and the commands are taken from the README itself, so the
example cannot drift from what rmdsl does; the error shown for a misspelt
site is the one rmdsl prints.
"""

from __future__ import annotations

import re
import shlex

import numpy as np
import pytest

from rmdsl.cli import main
from rmdsl.compiler.quantities import COMPUTED_PREFIX
from rmdsl.envs import make_env
from tests.conftest import ROOT

SECTION = "## Writing a task for your own environment"


def _section() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    start = text.index(SECTION)
    end = text.index("\n## ", start + len(SECTION))
    return text[start:end]


def _blocks(kind: str) -> list[str]:
    return re.findall(rf"```{kind}\n(.*?)```", _section(), flags=re.S)


@pytest.fixture
def example(tmp_path):
    task = next(b for b in _blocks("text") if b.startswith("task "))
    path = tmp_path / "pendulum.rm"
    path.write_text(task)
    return path


def test_the_example_is_a_task_for_an_env_rmdsl_does_not_know(example):
    from rmdsl import load_task

    task = load_task(example)
    assert task.env_id == "InvertedDoublePendulum-v5" and task.env_info.filename is None  # no shipped domain
    kinds = {s.kind for q in task.declared_quantities.values() for s in q.sources}
    assert kinds == {"body", "site", "obs"} and task.declared_terms == {"distance_penalty", "velocity_penalty"}


def test_the_readme_commands_run(example, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    commands = [shlex.split(line.split("#")[0]) for line in _blocks("sh")[-1].splitlines() if line.strip()]
    assert [c[:2] for c in commands] == [["rmc", "check"], ["rmc", "compile"], ["rmc", "env"], ["rmc", "train"]]
    for argv in commands:
        extra = ["--no-progress", "--set", "net_arch=[32, 32]", "--set", "learning_starts=100"] if argv[1] == "train" else []
        assert main(argv[1:] + extra) == 0, argv
    out = capsys.readouterr().out
    assert "pendulum.rm: ok" in out and 'quantity:    tip_z = site["tip"].z' in out
    assert "task pendulum_shuttle on InvertedDoublePendulum-v5" in out
    assert (tmp_path / "runs" / "pendulum" / "final_model.zip").exists()


def test_the_example_reads_what_it_declares(example):
    env = make_env(example)
    _, info = env.reset(seed=0)
    data = env.unwrapped.data
    assert info[COMPUTED_PREFIX + "cart_x"] == data.body("cart").xpos[0]
    assert -0.05 <= info[COMPUTED_PREFIX + "cart_x"] <= 0.05  # the start was placed through the cart's slide joint
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs, reward, terminated, _, info = env.step(rng.uniform(-0.1, 0.1, 1))
        assert info[COMPUTED_PREFIX + "tip_z"] == data.site("tip").xpos[2]
        assert info[COMPUTED_PREFIX + "sin_a"] == float(info["rm_env_next_obs"][1])
        if terminated:
            break
        assert reward == 0.01 * info["distance_penalty"] + info["velocity_penalty"]


def test_the_error_the_readme_shows_is_rmdsls(example, capsys):
    shown = next(b for b in _blocks("text") if b.startswith("$ rmc env"))
    bad = example.with_name("pendulum.rm")
    bad.write_text(example.read_text().replace('site["tip"]', 'site["top"]'))
    assert main(["env", str(bad), "--steps", "2"]) == 2
    err = capsys.readouterr().err.replace(str(bad), "/path/to/pendulum.rm")
    assert err.strip() == "\n".join(shown.strip().splitlines()[1:])
