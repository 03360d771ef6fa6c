"""The core install works without the ``rl`` extra.

A wheel built from this tree is installed into a fresh virtual environment
without extras (no torch, Gymnasium or SB3); the compiler commands and the
Python compiler API must work there, registered ids included, and the
commands that need the extra must say which one to install. Commands run
outside the checkout, so the wheel's files are what is imported.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest

from tests.conftest import ROOT

def _run(cmd, cwd, **kwargs):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=600, env=env, **kwargs)


@pytest.fixture(scope="module")
def core_venv(tmp_path_factory):
    base = tmp_path_factory.mktemp("core")
    wheels = base / "wheels"
    built = _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(wheels), str(ROOT)], cwd=base)
    assert built.returncode == 0, built.stderr[-3000:]
    (wheel,) = wheels.glob("rmdsl-*.whl")
    env_dir = base / "venv"
    venv.EnvBuilder(with_pip=True, clear=True).create(env_dir)
    py = env_dir / "bin" / "python"
    installed = _run([str(py), "-m", "pip", "install", "-q", str(wheel)], cwd=base)
    assert installed.returncode == 0, installed.stderr[-3000:]
    work = base / "work"
    work.mkdir()
    shutil.copy(ROOT / "tasks" / "half_cheetah" / "task1.rm", work / "task1.rm")
    return py, env_dir / "bin" / "rmc", work


def test_no_rl_stack_in_the_core_venv(core_venv):
    py, _, work = core_venv
    for module in ("torch", "gymnasium", "stable_baselines3", "mujoco"):
        proc = _run([str(py), "-c", f"import {module}"], cwd=work)
        assert proc.returncode != 0, f"{module} is importable in the core venv"


@pytest.mark.parametrize(
    "args",
    [
        ["--help"],
        ["compile", "task1.rm", "--summary"],
        ["compile", "rmdsl/Ant-Task3-v0", "-o", "t3.json"],
        ["check", "task1.rm", "rmdsl/HalfCheetah-Task5-v0"],
        ["render", "rmdsl/Point2D-Task3-v0", "-o", "t3.dot"],
        ["train", "--help"],
        ["train", "--list-presets"],  # presets are YAML
    ],
)
def test_compiler_commands_work(core_venv, args):
    _, rmc, work = core_venv
    proc = _run([str(rmc), *args], cwd=work)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize(
    "args",
    [
        ["train", "rmdsl/Point1D-Task1-v0", "--steps", "10", "--out", "run"],
        ["env", "rmdsl/Point1D-Task1-v0"],
        ["eval", "run"],
    ],
)
def test_rl_commands_name_the_extra(core_venv, args):
    _, rmc, work = core_venv
    proc = _run([str(rmc), *args], cwd=work)
    assert proc.returncode == 2, proc.stderr
    assert 'pip install "rmdsl[rl]"' in proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_sweep_on_the_core_install_is_refused_at_once(core_venv):
    _, rmc, work = core_venv
    (work / "study.yaml").write_text("tasks: [rmdsl/Point1D-Task1-v0]\nmethods: [sac-crm]\nseeds: 2\nsteps: 100\nout: sweep-out\n")
    proc = _run([str(rmc), "sweep", "study.yaml"], cwd=work)
    assert proc.returncode == 2, proc.stderr
    assert 'pip install "rmdsl[rl]"' in proc.stderr and "Traceback" not in proc.stderr
    assert not (work / "sweep-out").exists()  # nothing started, nothing retried


def test_python_compiler_api(core_venv):
    py, _, work = core_venv
    code = (
        "import rmdsl, pickle\n"
        "t = rmdsl.load_task('task1.rm')\n"
        "assert pickle.loads(pickle.dumps(t)) == t\n"
        "m = rmdsl.compile_formula('F a & F b')\n"
        "print(len(t.machine.states), rmdsl.__file__)\n"
    )
    proc = _run([str(py), "-c", code], cwd=work)
    assert proc.returncode == 0, proc.stderr
    count, where = proc.stdout.split()
    assert count == "2"
    assert not Path(where).is_relative_to(ROOT), "imported the checkout instead of the wheel"
