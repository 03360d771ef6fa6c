"""YAML alias bombs: refused quickly, in little memory, with a short message, wherever rmdsl reads YAML.

A 9-level ``[*a, *a, ...]`` bomb is a few hundred bytes and expands to 9**9
values; before the budget, a study file with one hung ``rmc sweep --status``.
"""

from __future__ import annotations

import time

import pytest

from rmdsl.cli import main
from rmdsl.runs.bounded_yaml import MAX_EXPANDED, TooLarge, expanded_size, safe_load

import yaml


def bomb(levels: int = 9, key: str = "x") -> str:
    lines = ['a0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    lines += [f"a{i}: &a{i} [" + ",".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, levels)]
    return "\n".join(lines) + f"\n{key}: *a{levels - 1}\n"


def test_the_expanded_size_counts_aliases_as_often_as_they_are_used():
    node = yaml.compose("a: &a [1, 22]\nb: [*a, *a, *a]\n")
    # root 1 + keys a, b (1 + 1 char each) + the list at a (1 + 2 + 3) counted 4 times + the list at b (1)
    assert expanded_size(node) == 1 + 2 * 2 + 4 * 6 + 1
    assert safe_load("a: &a [1, 22]\nb: [*a, *a]\n") == {"a": [1, 22], "b": [[1, 22], [1, 22]]}


def test_a_bomb_is_refused_in_a_fraction_of_a_second():
    t0 = time.perf_counter()
    with pytest.raises(TooLarge):
        safe_load(bomb())
    assert time.perf_counter() - t0 < 2.0
    assert expanded_size(yaml.compose(bomb()), MAX_EXPANDED) == MAX_EXPANDED + 1


STUDY = "tasks: [rmdsl/Point1D-Task1-v0]\nmethods: [sac-crm]\nseeds: 1\nsteps: 100\nout: o\n"


@pytest.mark.parametrize("where", ["description", "name", "steps", "set"])
def test_a_study_file_with_a_bomb_exits_2_with_a_short_message(tmp_path, capsys, where):
    text = bomb(key=where) + STUDY.replace("steps: 100\n", "") if where == "steps" else bomb(key=where) + STUDY
    path = tmp_path / "study.yaml"
    path.write_text(text)
    assert main(["sweep", str(path), "--status"]) == 2
    err = capsys.readouterr().err
    assert "alias bomb" in err and len(err) < 2000


def test_a_config_file_and_a_set_value_with_a_bomb_exit_2(tmp_path, capsys):
    path = tmp_path / "c.yaml"
    path.write_text(bomb(key="net_arch"))
    assert main(["train", "rmdsl/Point1D-Task1-v0", "--config", str(path), "--out", str(tmp_path / "r")]) == 2
    assert "alias bomb" in capsys.readouterr().err
    flow = "[" + ",".join(["&a [1,1,1,1,1,1,1,1,1,1]"] + ["*a"] * 5) + "]"
    assert main(["train", "rmdsl/Point1D-Task1-v0", "--set", f"net_arch={flow}", "--out", str(tmp_path / "r")]) == 2
    assert not (tmp_path / "r").exists()


def test_a_stored_config_with_a_bomb_is_a_clean_error(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text(bomb(key="seed"))
    (run / "task.rm").write_text("")
    assert main(["train", "--resume", str(run)]) == 2
    assert "alias bomb" in capsys.readouterr().err


@pytest.mark.parametrize("text", ["&a [*a]", "a: &a {b: *a}", "&a [1, [2, *a]]"])
def test_a_document_that_contains_itself_is_refused(text):
    with pytest.raises(TooLarge):
        safe_load(text)
