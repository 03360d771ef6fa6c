"""Importing a command's heavy libraries before it runs, with Ctrl-C deferred.

The commands that step environments or train import torch, Gymnasium,
MuJoCo and stable-baselines3 lazily, so that ``rmc compile`` stays fast.
A Ctrl-C that lands inside a C extension's module initialisation does not
always come out as ``KeyboardInterrupt``: numpy's C API turns the failure
into an ``ImportError``, and a half-imported module stays behind. Gymnasium
then reported "MuJoCo is not installed" (exit 2) for a Ctrl-C during
MuJoCo's import. So before such a command runs, the CLI imports its
libraries with a SIGINT handler that only notes the signal; once they are
imported, the previous handler is put back and the signal raised again, so
a Ctrl-C is the interruption it always was (``KeyboardInterrupt``, which
the CLI reports; nothing, where SIGINT is ignored), only later. A Python
handler works whichever thread the kernel delivers the signal to, where
blocking it (:mod:`rmdsl_launch`'s way, at a moment no other thread exists)
would protect the calling thread only.

A library that is not installed, or fails to import, is skipped here:
importing it again where the command needs it fails with the error the CLI
turns into a message (a missing extra's pip command). A command that
records a video preloads no MuJoCo: MuJoCo reads ``MUJOCO_GL`` when it is
imported, and the command picks the offscreen renderer first. JAX is
preloaded when ``--backend sbx`` is on the command line (a backend set in
a config file is not seen here).
"""

from __future__ import annotations

import importlib
import importlib.util
import signal
import threading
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


def libraries_for(command: str, backend: str | None = None, video: bool = False) -> tuple[str, ...]:
    """The libraries :func:`preload_libraries` imports for ``rmc COMMAND`` (``--backend``, ``--video``)."""
    libraries = COMMAND_LIBRARIES.get(command, ())
    if libraries and backend == "sbx":
        libraries = (*libraries, *JAX_LIBRARIES)
    return tuple(m for m in libraries if m != "mujoco") if video else libraries


def preload_libraries(modules: Iterable[str]) -> None:
    """Imports the installed ones of ``modules``, a Ctrl-C during them raised after (see the module docstring).

    Raises:
        KeyboardInterrupt: After the imports, for a Ctrl-C that arrived during them (under Python's default handler).
    """
    wanted = [m for m in modules if importlib.util.find_spec(m) is not None]
    if not wanted:
        return
    # Only the main thread may set handlers; Python runs them there, so elsewhere an import is never interrupted.
    on_main = threading.current_thread() is threading.main_thread()
    noted: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: noted.append(signum)) if on_main else None
    try:
        for module in wanted:
            try:
                importlib.import_module(module)
            except Exception:  # noqa: BLE001 - a broken install fails again, with its message, where it is needed
                pass
    finally:
        if on_main:  # (None: a handler set outside Python, which Python cannot put back; its default is the nearest)
            signal.signal(signal.SIGINT, previous if previous is not None else signal.default_int_handler)
    if noted:
        signal.raise_signal(signal.SIGINT)
