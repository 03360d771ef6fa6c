"""Empty path and name flags are refused at the argparse boundary (exit 2, the flag named)."""

from __future__ import annotations

import pytest

from rmdsl.cli import main

TASK = "tasks/ant/task1.rm"

CASES = [
    (["compile", TASK, "-o", ""], "-o/--output"),
    (["compile", TASK, "--output="], "-o/--output"),
    (["compile", ""], "FILE"),
    (["render", TASK, "-o", ""], "-o/--output"),
    (["render", ""], "FILE"),
    (["check", ""], "FILE"),
    (["check", "--equiv", "", TASK], "--equiv"),
    (["check", "--equiv", TASK, ""], "--equiv"),
    (["env", ""], "TASK_OR_ID"),
    (["train", TASK, "--out", ""], "--out"),
    (["train", TASK, "--config", ""], "--config"),
    (["train", TASK, "--preset", ""], "--preset"),
    (["train", "--resume", ""], "--resume"),
    (["train", ""], "task"),
    (["eval", "runs/nowhere", "--video", ""], "--video"),
    (["eval", ""], "RUN"),
]


@pytest.mark.parametrize("argv,flag", CASES, ids=[" ".join(a) or "empty" for a, _ in CASES])
def test_empty_value_exits_2_naming_the_flag(argv, flag, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {flag}: must not be empty" in err
