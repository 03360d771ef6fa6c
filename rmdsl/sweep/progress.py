"""The sweep's live progress on stderr: runs done / running / failed and aggregate steps/s.

On a terminal, one tqdm bar counts finished runs, with the rest in its
postfix, and events (a run done, crashed, failed) print above it. Anywhere
else (a log file, CI) there is no bar: events are plain lines, and a
summary line comes every :data:`PLAIN_EVERY` seconds.
"""

from __future__ import annotations

import sys
import time

#: Seconds between summary lines when stderr is not a terminal.
PLAIN_EVERY = 30.0


class SweepProgress:
    """Progress of a sweep of ``total`` runs, ``done`` of them finished already."""

    def __init__(self, total: int, done: int, stream=None, live: bool | None = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.total = total
        self.live = self.stream.isatty() if live is None else live
        self._bar = None
        self._last_plain = time.monotonic()
        self._last = ""
        if self.live:
            from tqdm import tqdm

            self._bar = tqdm(total=total, initial=done, desc="rmc sweep", file=self.stream, dynamic_ncols=True,
                             leave=True, bar_format="{desc}: {n_fmt}/{total_fmt} runs done |{bar}| {elapsed}{postfix}")

    def event(self, text: str) -> None:
        """One line about one run."""
        if self._bar is not None:
            self._bar.write(text, file=self.stream)
        else:
            print(text, file=self.stream, flush=True)

    def update(self, done: int, running: int, failed: int, steps_per_s: float) -> None:
        """The counts now (``steps_per_s``: the sum over running runs)."""
        summary = f"{done}/{self.total} done, {running} running, {failed} failed, {steps_per_s:.0f} steps/s"
        if self._bar is not None:
            self._bar.n = done
            self._bar.set_postfix_str(f"{running} running, {failed} failed, {steps_per_s:.0f} steps/s", refresh=False)
            self._bar.refresh()
        elif time.monotonic() - self._last_plain >= PLAIN_EVERY and summary != self._last:
            print(f"rmc sweep: {summary}", file=self.stream, flush=True)
            self._last_plain = time.monotonic()
            self._last = summary

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
