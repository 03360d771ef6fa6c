"""Broken task files give a clear located error and exit code 2 (1 for findings)."""

from __future__ import annotations

import os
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
    # Language edges: reserved words at their definition, repeated names.
    "operator_as_prop.rm": ("'F' is an operator of the task language", 4),
    "operator_as_prop_unused.rm": ("'WX' is an operator of the task language", 4),
    "duplicate_exclusive.rm": ("'at_a' is listed twice in 'exclusive'", 7),
    "bom_then_error.rm": ("undefined proposition 'at_c'", 4),
    # Statements the task's form would silently ignore.
    "cycle_reward_without_forever.rm": ("'reward cycle' is paid only by specs ending in forever", 5),
    "complete_reward_with_forever.rm": ("'reward complete' is never paid", 6),
    "spec_reward_in_machine.rm": ("does nothing in a task with a machine block", 10),
    "initial_terminal.rm": ("the initial state u0 is terminal", 6),
    # Numbers out of range, at the literal or the statement.
    "infinite_reward.rm": ("number 1e309 is too large", 5),
    "overflowing_reward.rm": ("the reward's constant is not a finite number", 5),
    "infinite_point.rm": ("number 2e400 is too large", 3),
    "huge_max_steps.rm": ("max_steps must be a whole number from 1 to 1_000_000_000", 3),
    "huge_env_int.rm": ("too large for an env argument", 3),
    "wide_start.rm": ("too wide", 3),
    # Inputs far below the size limit that would explode or recurse.
    "too_many_props.rm": ("too many propositions: a task may define at most 64", 67),
    "deep_prop_chain.rm": ("nests 206 levels deep, counting the propositions it uses", 20),
    "exploding_spec.rm": ("the spec is too complex to compile", 16),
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


def test_byte_order_mark_is_accepted(tmp_path, capsys):
    f = tmp_path / "bom.rm"
    f.write_bytes(b"\xef\xbb\xbf" + (ROOT / "tasks" / "half_cheetah" / "task1.rm").read_bytes())
    assert main(["compile", "--summary", str(f)]) == 0
    # The error columns of line 1 count from after the mark.
    f.write_bytes(b"\xef\xbb\xbftask 1x\n")
    assert main(["compile", str(f)]) == 2
    assert "bom.rm:1:6:" in capsys.readouterr().err


def test_fifo_and_devices_are_refused_without_reading(tmp_path, capsys):
    # A FIFO nobody writes to would block a plain open() forever, /dev/zero
    # would never end: both are refused up front (see read_source).
    fifo = tmp_path / "task.rm"
    os.mkfifo(fifo)
    assert main(["compile", str(fifo)]) == 2
    assert "is a FIFO" in capsys.readouterr().err
    assert main(["compile", "/dev/zero"]) == 2
    assert "is a character device" in capsys.readouterr().err
    assert main(["compile", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err


def test_read_is_bounded_whatever_the_reported_size(tmp_path, monkeypatch):
    # /proc files report size 0: the limit must hold on what is read.
    from rmdsl.errors import InputLimitError
    from rmdsl.syntax import parser

    f = tmp_path / "grown.rm"
    f.write_text("# " + "x" * 200 + "\n")
    monkeypatch.setattr(parser, "MAX_SOURCE_BYTES", 100)
    real_fstat = os.fstat
    monkeypatch.setattr(os, "fstat", lambda fd: os.stat_result(real_fstat(fd)[:6] + (0,) + real_fstat(fd)[7:]))
    with pytest.raises(InputLimitError, match="limit"):
        parser.read_source(f)


def test_accepts_refuses_strings_as_label_sets():
    import rmdsl

    m = rmdsl.compile_formula("F(a & b)")
    with pytest.raises(TypeError, match="set of proposition names"):
        m.accepts(["ab"])
    with pytest.raises(TypeError, match="sequence of label sets"):
        m.accepts("ab")
    assert m.accepts([{"a", "b"}])


def test_issue_prop_chain_is_refused_not_a_recursion_error(tmp_path, capsys):
    # The 26 KB file of 1000 propositions, each using the previous one.
    f = tmp_path / "chain.rm"
    f.write_text(
        'task chain\nenv "HalfCheetah-v5"\nprop p0 = x >= 0\n'
        + "".join(f"prop p{i} = p{i - 1} & x >= {i}\n" for i in range(1, 1000))
        + "spec F p999\n"
    )
    assert main(["compile", str(f)]) == 2
    err = capsys.readouterr().err
    assert "too many propositions" in err and "chain.rm:67:" in err
    assert "internal error" not in err


def test_many_points_compile_in_linear_time(tmp_path, capsys):
    # Tens of thousands of points used to take quadratic time (a dict of all
    # earlier names rebuilt per statement).
    import time

    f = tmp_path / "points.rm"
    f.write_text(
        'task points\nenv "HalfCheetah-v5"\n'
        + "".join(f"point P{i} = {i}\n" for i in range(10_000))
        + "prop at = x >= P9999\nspec F at\n"
    )
    t0 = time.process_time()
    assert main(["compile", "--summary", str(f)]) == 0
    assert time.process_time() - t0 < 20  # about 1.5 s; quadratic took minutes
    capsys.readouterr()


def test_machine_edge_limit(tmp_path, capsys, monkeypatch):
    from rmdsl.compiler import task

    monkeypatch.setattr(task, "MAX_MACHINE_EDGES", 100)  # the real one is 10000: same code, less parsing
    edges = "".join(f"  u{i} -> u{i + 1} : a\n  u{i} -> u{i} : else\n" for i in range(51))
    f = tmp_path / "big_machine.rm"
    f.write_text(f'task big\nenv "HalfCheetah-v5"\nprop a = x >= 1\nmachine {{\n  initial u0\n  terminal u51\n{edges}}}\n')
    assert main(["compile", "--summary", str(f)]) == 2
    err = capsys.readouterr().err
    assert "too many edges" in err and "big_machine.rm:107:" in err


def test_a_proposition_that_can_never_hold_is_a_finding(tmp_path, capsys):
    # Reported at its definition, not folded into the domain: the spec still
    # compiles (it never completes) instead of failing far from the culprit.
    f = tmp_path / "never.rm"
    f.write_text('task never\nenv "HalfCheetah-v5"\nprop between = x >= 2 & x <= 1\nspec F between\n')
    assert main(["compile", "--summary", str(f)]) == 0
    capsys.readouterr()
    assert main(["check", str(f)]) == 1
    out = capsys.readouterr().out
    assert "never.rm:3:6: warning: proposition between can never hold" in out and "[never-holds]" in out


def test_many_overlapping_edges_are_reported_briefly_and_fast(tmp_path, capsys):
    import time

    lines = ["task t", 'env "HalfCheetah-v5"', "prop p = x >= 1", "machine {", " initial u0", " terminal u1"]
    lines += [f" u0 -> u1 : p reward {i}" for i in range(2000)] + [" u0 -> u0 : else", "}"]
    f = tmp_path / "overlaps.rm"
    f.write_text("\n".join(lines) + "\n")
    t0 = time.process_time()
    assert main(["check", str(f)]) == 1
    assert time.process_time() - t0 < 10
    out = capsys.readouterr().out
    assert out.count("[nondeterministic]") == 21  # 20 listed, then one line counting the rest
    assert "1979 more edges overlap earlier ones" in out


def test_rmc_check_fails_a_task_with_more_propositions_than_tables_hold(tmp_path, capsys):
    """Issue: a 21-proposition chain compiled and passed rmc check, then rmc env refused it."""
    def chain(n: int) -> str:
        props = "".join(f"prop p{i} = x >= {i}\n" for i in range(n))
        return 'task chain\nenv "rmdsl/PointMass1D-v0"\n' + props + "spec " + " then ".join(f"p{i}" for i in range(n)) + "\n"

    ok, too_many = tmp_path / "ok.rm", tmp_path / "big.rm"
    ok.write_text(chain(20))
    too_many.write_text(chain(21))
    assert main(["check", str(too_many)]) == 1
    err = capsys.readouterr()
    text = err.out + err.err
    assert f"{too_many}:23:6: error: 21 propositions" in text and "[too-many-for-tables]" in text
    assert main(["check", str(ok)]) == 0
    assert main(["env", str(ok), "--steps", "5"]) == 0


@pytest.mark.parametrize("predicate, column, why", [
    ("x >= 1/0", 15, "divides by zero"),
    ("x >= 0/0", 15, "divides by zero"),
    ("x >= 1/(2-2)", 15, "divides by zero"),
    ("near(B, 1/0)", 18, "divides by zero"),
    ("x >= 1e308*10", 15, "overflows"),
    ("x - 1e308 * 1e308 > 0", 14, "overflows"),
])
def test_a_constant_that_is_not_finite_is_a_located_error(tmp_path, capsys, predicate, column, why):
    path = tmp_path / "c.rm"
    path.write_text(f'task t\nenv "rmdsl/PointMass2D-v0"\npoint B = (1, 1)\nprop p = {predicate}\nspec F p\n')
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"{path}:4:{column}: error: this constant {why}" in err


def test_constant_arithmetic_is_folded_to_what_the_run_would_compute(tmp_path):
    import rmdsl

    path = tmp_path / "c.rm"
    path.write_text('task t\nenv "rmdsl/PointMass1D-v0"\npoint A = 3\nprop p = x >= A / 3 + 0.1 * 2\nprop q = x / 0 > 1\nspec F p & F q\n')
    task = rmdsl.load_task(path)
    import numpy as np

    # numpy floats: IEEE division, as the environments evaluate predicates (x / 0 is +inf).
    with np.errstate(divide="ignore"):
        assert task.labels({"x": np.float64(1.2)}) == {"p", "q"} and task.labels({"x": np.float64(1.1)}) == {"q"}
        assert task.labels({"x": np.float64(-0.5)}) == set()  # only constants are refused, not a division by one
