"""Fuzzing the task-file front end: whatever the text, ``rmc compile`` answers 0 or 2, quickly.

Texts are the shipped task files and the bad-input corpus, mutated (slices
deleted, duplicated or moved; tokens of the language, huge or odd numbers,
reserved words and stray bytes inserted), and small task files generated from
the grammar's pieces. Each goes through ``rmdsl.cli.main(["compile", file])``:
the exit code is 0 (compiled) or 2 (a located user error), never 3 ("internal
error"), no traceback is printed, and each example finishes within a few
seconds (hypothesis's deadline). ``RMDSL_FUZZ_EXAMPLES`` sets the number of
examples per test (150 by default; 1500 each ran clean when this was written).
"""

from __future__ import annotations

import os
import tempfile

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rmdsl.cli import main
from tests.conftest import ROOT

SEEDS = sorted((ROOT / "tasks").rglob("*.rm")) + sorted((ROOT / "tests" / "bad_inputs").glob("*.rm"))
SEED_TEXTS = [p.read_bytes() for p in SEEDS]

TOKENS = [
    "task", "env", "max_steps", "start", "point", "prop", "exclusive", "assume", "spec", "reward",
    "machine", "initial", "terminal", "else", "complete", "cycle", "step", "fail", "then", "either",
    "forever", "true", "false", "X", "WX", "F", "G", "U", "R", "!", "&", "|", "->", "<->", "(", ")",
    "{", "}", ",", "=", "~", ":", "<", "<=", ">=", "==", "!=", "+", "-", "*", "/", "near", "dist",
    "uniform", "x", "y", "at_a", "at_b", "A", "B", "0", "1", "-2", "0.8", "1e309", "1e308",
    "9" * 40, "1e-400", ".5", '"Ant-v5"', '"HalfCheetah-v5"', '"x"', "#", "\n", " ", "\ufeff", "\t",
]

SETTINGS = dict(
    deadline=10_000,  # ms per example: nothing may take long (generous: CI machines are shared and noisy)
    max_examples=int(os.environ.get("RMDSL_FUZZ_EXAMPLES", "150")),
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


@st.composite
def mutated(draw) -> bytes:
    data = bytearray(draw(st.sampled_from(SEED_TEXTS)))
    for _ in range(draw(st.integers(1, 4))):
        n = len(data)
        i = draw(st.integers(0, n))
        j = draw(st.integers(i, min(n, i + 40)))
        kind = draw(st.sampled_from(["delete", "duplicate", "insert", "insert", "byte", "move"]))
        if kind == "delete":
            del data[i:j]
        elif kind == "duplicate":
            data[j:j] = data[i:j]
        elif kind == "insert":
            token = draw(st.sampled_from(TOKENS))
            data[i:i] = f" {token} ".encode()
        elif kind == "byte":
            data[i:i] = bytes([draw(st.integers(0, 255))])
        else:
            piece = bytes(data[i:j])
            del data[i:j]
            k = draw(st.integers(0, len(data)))
            data[k:k] = piece
    return bytes(data)


@st.composite
def generated(draw) -> bytes:
    names = ["at_a", "at_b", "at_c"]
    lines = ["task fuzz", draw(st.sampled_from(['env "HalfCheetah-v5"', 'env "Ant-v5"', 'env "Custom-v0"']))]
    lines += draw(st.lists(st.sampled_from(["point A = 2", "point A = (2, 0)", "point B = -1", "max_steps 10"]), max_size=2))
    for n in names[: draw(st.integers(1, 3))]:
        lines.append(f"prop {n} = " + draw(st.sampled_from(["x >= 1", "x <= -1", "near(A, 0.8)", "x >= A", "-1 < x < 1", "!(x > 0)"])))
    goal = st.sampled_from(names + ["true", "!at_a", "at_a & at_b", "at_a | at_c"])
    spec = draw(
        st.one_of(
            st.lists(goal, min_size=1, max_size=5).map(" then ".join),
            st.tuples(goal, goal).map(lambda t: f"forever({t[0]} then {t[1]})"),
            st.tuples(goal, goal).map(lambda t: f"either({t[0]}, {t[1]} then {t[0]})"),
            st.tuples(st.sampled_from(["F", "G", "X", "WX", "!"]), goal, st.sampled_from(["U", "R", "&", "->"]), goal).map(
                lambda t: f"{t[0]} ({t[1]}) {t[2]} {t[3]}"
            ),
        )
    )
    lines.append(f"spec {spec}")
    lines += draw(st.lists(st.sampled_from(["reward complete 10", "reward cycle 5", "reward step reward_ctrl", "reward fail -1"]), max_size=2))
    if draw(st.booleans()):
        lines.append("exclusive " + ", ".join(names[:2]))
    return ("\n".join(lines) + "\n").encode()


def _compile(data: bytes, capsys) -> None:
    fd, path = tempfile.mkstemp(suffix=".rm")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        code = main(["compile", path])
        out = capsys.readouterr()
    finally:
        os.unlink(path)
    assert code in (0, 2), (code, data, out.err)
    assert "internal error" not in out.err, (data, out.err)
    assert "Traceback" not in out.err
    if code == 2:
        assert "error" in out.err


@settings(**SETTINGS)
@given(data=mutated())
def test_mutated_task_files(data, capsys):
    _compile(data, capsys)


@settings(**SETTINGS)
@given(data=generated())
def test_generated_task_files(data, capsys):
    _compile(data, capsys)
