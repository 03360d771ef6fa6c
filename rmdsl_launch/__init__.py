"""The ``rmc`` command's entry point, kept outside the ``rmdsl`` package on purpose.

A console script imports its target's package before it calls anything, and
importing ``rmdsl`` and its CLI takes about half a second (numpy, lark, the
compiler; several seconds on a first, uncompiled run). A Ctrl-C in that
window would raise ``KeyboardInterrupt`` inside an import, where no handler
of rmdsl's can catch it, and print a traceback; inside a C extension's
import it can even come out as another error (numpy reports an
``ImportError`` of ``datetime``) or leave a half-imported module behind.
This module imports nothing of rmdsl's at import time, and :func:`main`
imports the CLI with SIGINT blocked: a Ctrl-C during the import waits until
it is done and is delivered then, inside the handler, so an interruption at
any moment ends the same way (``rmc: interrupted``, exit status 130).
"""

from __future__ import annotations

import signal
import sys

#: The exit status of an interrupted command (128 + SIGINT), as rmdsl.cli's.
EXIT_INTERRUPTED = 130


def main() -> int:
    """Runs ``rmc`` on the process arguments; returns its exit status."""
    try:
        blocked = hasattr(signal, "pthread_sigmask")  # POSIX; elsewhere an import can still be interrupted
        previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT}) if blocked else None
        try:
            from rmdsl.cli import main as rmc
        finally:
            if blocked:
                signal.pthread_sigmask(signal.SIG_SETMASK, previous)  # a pending Ctrl-C is raised here
        return rmc()
    except KeyboardInterrupt:
        print("rmc: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
