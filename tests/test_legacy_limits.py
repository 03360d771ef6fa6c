"""Legacy machine files with over-long integers are refused with a located error."""

from __future__ import annotations

import pytest

from rmdsl.cli import main

HUGE = "1" * 5000
EDGE = "(0,0,'a',ConstantRewardFunction(0))"
CASES = {
    "initial": (f"{HUGE}\n[]\n{EDGE}\n", ":1:1:", "initial state"),
    "terminal": (f"0\n[{HUGE}]\n{EDGE}\n", ":2:2:", "terminal state"),
    "edge-target": (f"0\n[]\n(0,{HUGE},'a',ConstantRewardFunction(0))\n", ":3:4:", "state"),
    "edge-source": (f"0\n[]\n({HUGE},0,'a',ConstantRewardFunction(0))\n", ":3:2:", "state"),
    "ten-digits": ("0\n[]\n(0,1234567890,'a',ConstantRewardFunction(0))\n", ":3:4:", "state 1234567890 (10 digits)"),
}


@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("command", ["compile", "check-equiv"])
def test_overlong_state_id_is_a_located_error(name, command, tmp_path, capsys):
    text, where, what = CASES[name]
    bad = tmp_path / "bad.txt"
    bad.write_text(text, encoding="utf-8")
    good = tmp_path / "good.txt"
    good.write_text(f"0\n[]\n{EDGE}\n", encoding="utf-8")
    argv = ["compile", str(bad)] if command == "compile" else ["check", "--equiv", str(good), str(bad)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"{bad}{where} error: {what}" in err
    assert "state ids have at most 9 digits" in err
    assert "internal error" not in err


def test_nine_digit_state_id_still_reads(tmp_path):
    from rmdsl.compiler.legacy import load_legacy

    path = tmp_path / "ok.txt"
    path.write_text("0\n[]\n(0,123456789,'a',ConstantRewardFunction(0))\n(123456789,0,'True',ConstantRewardFunction(1))\n(0,0,'!a',ConstantRewardFunction(0))\n")
    load_legacy(path)


def test_huge_reward_constant_is_refused(tmp_path, capsys):
    path = tmp_path / "r.txt"
    path.write_text(f"0\n[]\n(0,0,'a',ConstantRewardFunction({HUGE}))\n")
    assert main(["compile", str(path)]) == 2
    assert "not a finite number" in capsys.readouterr().err
