"""Printed forms do not depend on what else the process compiled.

Guards live in one process-wide BDD whose variable order is the order names
were first used; every printed form (JSON, DOT, legacy export, summaries,
``rmc check`` findings, equivalence counterexamples) must nevertheless be the
same. Each case prints a task in a fresh process, once as the only thing
compiled and once after formulas that introduce its propositions (and others)
in the reverse order, and compares the outputs byte for byte.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

from tests.conftest import ROOT

TASK = """\
task canonical "guards over several propositions"
env "Ant-v5"
point A = (2, 0)
point B = (0, 2)
prop a = near(A, 0.8)
prop b = near(B, 0.8)
prop c = x >= 1
prop d = y <= -1
spec (a | c) then (b & !d | d & !c) then (a & c | b)
reward complete 10
"""

# An explicit machine with overlapping edges: `rmc check` prints witnesses.
LINT = """\
task lint
env "HalfCheetah-v5"
prop a = x >= 1
prop b = x_velocity >= 1
prop c = x_velocity <= -1
machine {
    initial u0
    terminal u1
    u0 -> u1 : a | b reward 1
    u0 -> u0 : !a | c
}
"""

SCRIPT = textwrap.dedent(
    """
    import sys
    from pathlib import Path

    import rmdsl
    from rmdsl.cli import main
    from rmdsl.compiler.legacy import to_legacy

    if sys.argv[1] == "scrambled":
        # Declare the task's names (and others) first, in the reverse order.
        for name in ["zz", "d", "c", "b", "a", "at_b"]:
            rmdsl.Guard.var(name)
        rmdsl.compile_formula("F(d & X c) | G(b -> a) & F zz")
    task_file, lint_file = sys.argv[2], sys.argv[3]
    task = rmdsl.load_task(task_file)
    m = task.machine
    print(m.to_json())
    print(rmdsl.render.to_dot(m))
    print(to_legacy(m))
    print(m.domain.to_formula(order=m.propositions), m.domain, [e.guard.witness() for e in m.edges])
    sys.stdout.flush()
    main(["compile", "--summary", task_file])
    main(["check", lint_file])
    other = rmdsl.compile_formula("F(a & X b)")
    diff = rmdsl.find_difference(rmdsl.compile_formula("F(b & X a)"), other)
    print(diff.describe())
    """
)


def _run(mode: str, tmp_path) -> str:
    task = tmp_path / "task.rm"
    lint = tmp_path / "lint.rm"
    task.write_text(TASK)
    lint.write_text(LINT)
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, mode, str(task), str(lint)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_printing_does_not_depend_on_earlier_compilations(tmp_path):
    plain = _run("plain", tmp_path)
    scrambled = _run("scrambled", tmp_path)
    assert "overlap" in plain and "distinguishing trace" in plain  # the forms are all there
    assert scrambled == plain
