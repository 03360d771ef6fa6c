"""A Ctrl-C during a command's heavy imports waits for them to finish, then is an interruption.

The libraries are stood in for by a module written for the test that sends
its own process SIGINT halfway through its body, deterministically, as a
Ctrl-C inside MuJoCo's or torch's import would land.
"""

from __future__ import annotations

import signal
import sys
import threading

import pytest

from rmdsl.cli import main
from rmdsl.cli import preload as preload_module
from rmdsl.cli.preload import LEARNER_LIBRARIES, libraries_for, preload_libraries

INTERRUPTING_MODULE = """
import os, signal
os.kill(os.getpid(), signal.SIGINT)
for _ in range(10_000):  # plenty of bytecode boundaries at which Python would raise it
    pass
finished = True
"""


@pytest.fixture
def interrupting_module(tmp_path, monkeypatch):
    name = f"rmdsl_test_interrupting_{id(tmp_path)}"
    (tmp_path / f"{name}.py").write_text(INTERRUPTING_MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    # As from a terminal: a suite started in the background (nohup) ignores SIGINT.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield name
    signal.signal(signal.SIGINT, previous)
    sys.modules.pop(name, None)


def test_a_ctrl_c_inside_the_import_is_raised_after_it_finishes(interrupting_module):
    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt):
        preload_libraries([interrupting_module])
    assert sys.modules[interrupting_module].finished is True
    assert signal.getsignal(signal.SIGINT) is before  # the handler is put back


@pytest.mark.parametrize("attempt", range(3))
def test_another_thread_does_not_let_the_ctrl_c_into_the_import(interrupting_module, attempt):
    # The kernel may hand a process-wide SIGINT to any thread that does not block it.
    stop = threading.Event()
    other = threading.Thread(target=stop.wait, daemon=True)
    other.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            preload_libraries([interrupting_module])
    finally:
        stop.set()
        other.join()
    assert sys.modules[interrupting_module].finished is True


def test_where_sigint_is_ignored_a_ctrl_c_during_the_imports_stays_ignored(interrupting_module):
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # as under nohup; the fixture puts the default back
    preload_libraries([interrupting_module])
    assert sys.modules[interrupting_module].finished is True
    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN


def test_without_preloading_the_same_import_is_cut_short(interrupting_module):
    # The reference: what an unprotected import of the module does.
    with pytest.raises(KeyboardInterrupt):
        __import__(interrupting_module)
    assert interrupting_module not in sys.modules


def test_rmc_reports_a_ctrl_c_during_the_preloads_as_an_interruption(interrupting_module, monkeypatch, capsys):
    monkeypatch.setitem(preload_module.COMMAND_LIBRARIES, "env", (interrupting_module,))
    assert main(["env", "rmdsl/Point1D-Task1-v0", "--steps", "10", "--quiet"]) == 130
    assert "rmc: interrupted" in capsys.readouterr().err
    assert sys.modules[interrupting_module].finished is True


def test_missing_and_broken_libraries_are_left_to_the_command(tmp_path, monkeypatch):
    (tmp_path / "rmdsl_test_broken_library.py").write_text("raise ImportError('broken on purpose')\n")
    (tmp_path / "rmdsl_test_failing_library.py").write_text("raise RuntimeError('MUJOCO_GL=bogus, say')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    # None raises here:
    preload_libraries(["rmdsl_test_no_such_library", "rmdsl_test_broken_library", "rmdsl_test_failing_library"])
    assert "rmdsl_test_broken_library" not in sys.modules and "rmdsl_test_failing_library" not in sys.modules


def test_each_command_preloads_what_it_needs():
    assert libraries_for("train") == LEARNER_LIBRARIES
    assert set(libraries_for("train", "sbx")) >= {"torch", "jax", "sbx"}
    assert "torch" not in libraries_for("env") and "mujoco" in libraries_for("env")
    assert libraries_for("compile") == () and libraries_for("sweep") == ()
    # A video: MuJoCo must be imported after the offscreen renderer is chosen, so the command imports it.
    assert "mujoco" not in libraries_for("eval", video=True) and "torch" in libraries_for("solve", video=True)
