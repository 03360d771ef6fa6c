"""The ``rmc`` command's entry point, kept outside the ``rmdsl`` package on purpose.

A console script imports its target's package before it calls anything, and
importing ``rmdsl`` and its CLI takes about half a second (numpy, lark, the
compiler). A Ctrl-C in that window would raise ``KeyboardInterrupt`` in an
import, where no handler of rmdsl's can catch it, and print a traceback.
This module imports nothing of rmdsl's at import time: it imports the CLI
inside :func:`main`'s handler, so an interruption at any moment ends the
same way (``rmc: interrupted``, exit status 130).
"""

from __future__ import annotations

import sys

#: The exit status of an interrupted command (128 + SIGINT), as rmdsl.cli's.
EXIT_INTERRUPTED = 130


def main() -> int:
    """Runs ``rmc`` on the process arguments; returns its exit status."""
    try:
        from rmdsl.cli import main as rmc
    except KeyboardInterrupt:
        print("rmc: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    return rmc()
