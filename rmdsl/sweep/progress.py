"""The sweep's live progress on stderr: runs done / running / failed and aggregate steps/s.

On a terminal, one tqdm bar counts finished runs, with the rest in its
postfix, and events (a run done, crashed, failed) print above it. Anywhere
else (a log file, CI) there is no bar: events are plain lines, and a
summary line comes every :data:`PLAIN_EVERY` seconds.
"""

from __future__ import annotations

import sys
import time
from collections import deque

#: Seconds between summary lines when stderr is not a terminal.
PLAIN_EVERY = 30.0
#: The window over which a run's steps/s is measured.
RATE_WINDOW = 60.0


class StepRates:
    """Steps/s of running runs, measured from the steps the sweep sees them reach over time.

    A run's logs record the average speed of its process so far, which at
    first is the speed of the random warm-up before learning starts (and
    after a resume, the previous process's). The sweep's progress line
    measures instead: each look at a run notes the step it has logged and
    when; its rate is the steps gained over the last :data:`RATE_WINDOW`
    seconds of looks. A run seen at one step only has no rate yet.
    """

    def __init__(self, window: float = RATE_WINDOW) -> None:
        self.window = window
        self._seen: dict[str, deque[tuple[float, int]]] = {}

    def observe(self, run_id: str, step: int, now: float) -> None:
        """Notes that ``run_id`` has logged ``step`` at time ``now`` (seconds, monotonic)."""
        seen = self._seen.setdefault(run_id, deque())
        if seen and step < seen[-1][1]:  # the run restarted from a checkpoint: measure afresh
            seen.clear()
        if not seen or step != seen[-1][1]:
            seen.append((now, step))
        while len(seen) > 2 and now - seen[1][0] >= self.window:
            seen.popleft()

    def forget(self, keep) -> None:
        """Drops every run not in ``keep`` (runs that ended)."""
        for run_id in [r for r in self._seen if r not in keep]:
            del self._seen[run_id]

    def total(self, now: float) -> float:
        """The sum of the runs' rates (0 while no run has one)."""
        total = 0.0
        for seen in self._seen.values():
            if len(seen) >= 2:
                (t0, s0), (t1, s1) = seen[0], seen[-1]
                # Up to now: a run that stopped gaining steps slows down in the figure too.
                total += (s1 - s0) / max(now - t0, t1 - t0, 1e-9)
        return total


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
