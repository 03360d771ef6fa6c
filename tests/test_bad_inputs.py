"""Broken task files give a clear located error and exit code 2 (1 for findings)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from rmdsl.cli import main
from tests.conftest import ROOT

BAD = ROOT / "tests" / "bad_inputs"

# file -> (exit code of `rmc compile`, text the message must contain, line)
CASES = {
    "truncated.rm": ("unexpected end of input", 5),
    "unknown_operator.rm": ("unexpected token '~'", 5),
    "undefined_prop.rm": ("undefined proposition 'at_c'", 5),
    "overlapping_edges.rm": ("overlap", 10),
    "incomplete_machine.rm": ("no edge for valuation", 8),
    "duplicate_name.rm": ("duplicate name 'at_b'", 4),
    "unknown_quantity.rm": ("unknown name 'y'", 3),
    "type_error.rm": ("type error", 4),
    "not_boolean.rm": ("must be a Boolean", 3),
    "unknown_reward_term.rm": ("unknown reward term 'reward_control'", 5),
    "misplaced_forever.rm": ("forever(...)", 5),
    "binary_garbage.rm": ("not a text file", None),
    "png_bytes.rm": ("not a text file", None),
}


def test_corpus_is_complete():
    assert {p.name for p in BAD.glob("*.rm")} == set(CASES)


@pytest.mark.parametrize("name", sorted(CASES))
def test_compile_reports_located_error(name, capsys):
    text, line = CASES[name]
    code = main(["compile", str(BAD / name)])
    err = capsys.readouterr().err
    assert code == 2
    assert text in err
    assert "Traceback" not in err
    if line is not None:
        assert f"{name}:{line}:" in err
        assert "^" in err  # the caret under the culprit


@pytest.mark.parametrize("name", ["overlapping_edges.rm", "incomplete_machine.rm"])
def test_check_reports_findings_with_exit_1(name, capsys):
    code = main(["check", str(BAD / name)])
    out = capsys.readouterr().out
    assert code == 1
    assert f"{name}:" in out and "error" in out


def test_check_parse_error_exits_2(capsys):
    assert main(["check", str(BAD / "truncated.rm")]) == 2


def test_ten_megabyte_file_is_refused_fast(tmp_path, capsys):
    big = tmp_path / "big.rm"
    big.write_text("task big\n" + "# padding padding padding\n" * 400_000)
    assert big.stat().st_size > 10_000_000
    assert main(["compile", str(big)]) == 2
    assert "limit" in capsys.readouterr().err


def test_deep_nesting_is_refused(tmp_path, capsys):
    f = tmp_path / "deep.rm"
    f.write_text('task deep\nenv "HalfCheetah-v5"\nprop a = x >= 1\nspec ' + "F(" * 5000 + "a" + ")" * 5000 + "\n")
    assert main(["compile", str(f)]) == 2
    assert "nested" in capsys.readouterr().err
    # Redundant parentheses add no depth and are fine.
    f.write_text('task deep\nenv "HalfCheetah-v5"\nprop a = x >= 1\nspec F' + "(" * 5000 + "a" + ")" * 5000 + "\n")
    assert main(["compile", "--summary", str(f)]) == 0


def test_missing_file(capsys):
    assert main(["compile", "does/not/exist.rm"]) == 2
    assert "cannot read file" in capsys.readouterr().err


def test_console_script_exit_code():
    proc = subprocess.run(
        [sys.executable, "-m", "rmdsl", "compile", str(BAD / "undefined_prop.rm")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "undefined_prop.rm:5:16: error: undefined proposition 'at_c'" in proc.stderr
    assert "Traceback" not in proc.stderr
