"""A Ctrl-C at any moment of ``rmc``'s start is an interruption, never a traceback.

The console script's target (``pyproject.toml``'s ``[project.scripts]``) is
run the way the installed script runs it, and interrupted at several
moments of its first second: while Python and rmdsl import, while the
subcommands are built, and once the command runs.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _script_target() -> tuple[str, str]:
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    module, _, function = scripts["rmc"].partition(":")
    return module, function


def test_the_entry_point_imports_no_rmdsl_before_it_runs():
    module, _ = _script_target()
    code = f"import sys, {module}; assert not [m for m in sys.modules if m.split('.')[0] == 'rmdsl'], sorted(sys.modules)"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


@pytest.mark.parametrize("delay", [0.05, 0.15, 0.3, 0.5, 0.8])
def test_ctrl_c_early_is_an_interruption(tmp_path, delay):
    module, function = _script_target()
    code = f"import sys; from {module} import {function}; sys.argv[0] = 'rmc'; sys.exit({function}())"
    task = ROOT / "tasks" / "half_cheetah" / "task1.rm"
    # `rmc env` steps an environment for a while after its imports: every delay lands in a run.
    proc = subprocess.Popen(
        [sys.executable, "-c", code, "env", str(task), "--steps", "100000", "--quiet"],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        # As from a terminal: a suite started in the background (nohup, `cmd &`) ignores SIGINT, and a
        # child inherits that, so Python would never see the Ctrl-C this test sends.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert "Traceback" not in err, err
    assert proc.returncode == 130, (proc.returncode, err)
    assert "interrupted" in err
