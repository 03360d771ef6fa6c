"""Counting Ctrl-C in a driver loop: the loop decides what each interrupt means.

``rmc sweep`` and ``rmc tune`` drive worker pools from a loop: the first
Ctrl-C asks every run to checkpoint and stop, the second interrupts the
workers, and a third raises ``KeyboardInterrupt`` (a driver that no longer
responds can still be stopped).
"""

from __future__ import annotations

import signal
import threading
from typing import Self

__all__ = ["InterruptCounter"]


class InterruptCounter:
    """Counts SIGINTs while installed (main thread only: elsewhere signals cannot be caught)."""

    def __init__(self) -> None:
        self.count = 0
        self._previous = None

    def __enter__(self) -> Self:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum, frame) -> None:
        self.count += 1
        if self.count >= 3:
            raise KeyboardInterrupt

    def __exit__(self, *exc) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
