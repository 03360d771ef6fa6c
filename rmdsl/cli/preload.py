"""Importing a command's heavy libraries before it runs, with Ctrl-C deferred.

The commands that step environments or train import torch, Gymnasium,
MuJoCo and stable-baselines3 lazily, so that ``rmc compile`` stays fast.
A Ctrl-C that lands inside a C extension's module initialisation does not
always come out as ``KeyboardInterrupt``: numpy's C API turns the failure
into an ``ImportError``, and a half-imported module stays behind. Gymnasium
then reported "MuJoCo is not installed" (exit 2) for a Ctrl-C during
MuJoCo's import. So before such a command runs, the CLI imports its
libraries with SIGINT blocked, as the entry point (:mod:`rmdsl_launch`)
imports the CLI: a Ctrl-C waits for the imports to finish and is raised
then, as ``KeyboardInterrupt``, which the CLI reports as an interruption.

A library that is not installed, or fails to import, is skipped here:
importing it later, where the command needs it, fails with the error the
CLI turns into a message (a missing extra's pip command).
"""

from __future__ import annotations

import importlib
import importlib.util
import signal
from collections.abc import Iterable

#: What stepping an environment needs.
ENV_LIBRARIES = ("gymnasium", "mujoco")
#: What training or running a learned policy needs.
LEARNER_LIBRARIES = (*ENV_LIBRARIES, "torch", "stable_baselines3")
#: What the SBX (JAX) backend needs beside them.
JAX_LIBRARIES = ("jax", "sbx")

#: Per subcommand, the libraries imported before it runs. The sweep and the
#: tuner train in worker processes of their own, which import there.
COMMAND_LIBRARIES: dict[str, tuple[str, ...]] = {
    "env": ENV_LIBRARIES,
    "train": LEARNER_LIBRARIES,
    "eval": LEARNER_LIBRARIES,
    "skills": LEARNER_LIBRARIES,
    "solve": LEARNER_LIBRARIES,
}


def libraries_for(command: str, backend: str | None = None) -> tuple[str, ...]:
    """The libraries :func:`preload_libraries` imports for ``rmc COMMAND`` (with ``--backend BACKEND``)."""
    libraries = COMMAND_LIBRARIES.get(command, ())
    return (*libraries, *JAX_LIBRARIES) if libraries and backend == "sbx" else libraries


def preload_libraries(modules: Iterable[str]) -> None:
    """Imports the installed ones of ``modules`` with SIGINT blocked (see the module docstring).

    Raises:
        KeyboardInterrupt: After the imports, for a Ctrl-C that arrived during them.
    """
    wanted = [m for m in modules if importlib.util.find_spec(m) is not None]
    if not wanted:
        return
    blocked = hasattr(signal, "pthread_sigmask")  # POSIX; elsewhere an import can still be interrupted
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT}) if blocked else None
    try:
        for module in wanted:
            try:
                importlib.import_module(module)
            except ImportError:
                pass  # a broken install fails again, with its message, where the command needs it
    finally:
        if blocked:
            signal.pthread_sigmask(signal.SIG_SETMASK, previous)  # a pending Ctrl-C is raised here
