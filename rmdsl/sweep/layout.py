"""Where a sweep keeps things: run directories and the sweep's own files.

Layout of a sweep directory ``OUT``::

    OUT/<task>/<method>/seed<k>/          an ordinary `rmc train` run directory
    OUT/.sweep/state.json                 the sweep's state: runs, attempts, failures (the driver writes it)
    OUT/.sweep/study.yaml                 the study file of the last sweep started here
    OUT/.sweep/lock                       held (flock) by the running sweep: one sweep per OUT at a time
    OUT/.sweep/stop                       a stop request: running runs checkpoint and stop
    OUT/.sweep/logs/<task>/<method>/seed<k>.log         a run's worker output, every attempt appended
    OUT/.sweep/heartbeats/<task>/<method>/seed<k>.json  a running run's worker: pid, host, last beat

The run directories hold nothing but what ``rmc train`` writes, so ``rmc
eval``, ``rmc train --resume``, TensorBoard and ``rmc report`` read them
unchanged; the sweep's files live apart, in ``OUT/.sweep`` (a run directory
must be empty or a run when training starts, and a log must exist from the
first line a worker prints). Everything is plain files, so ``rmc sweep
--status`` reads it from any shell, on any node that sees ``OUT``.
"""

from __future__ import annotations

from pathlib import Path

SWEEP_DIR = ".sweep"


class SweepLayout:
    """The paths of one sweep directory (see the module docstring)."""

    def __init__(self, out: str | Path) -> None:
        self.out = Path(out)

    @property
    def meta(self) -> Path:
        return self.out / SWEEP_DIR

    @property
    def state(self) -> Path:
        return self.meta / "state.json"

    @property
    def study_copy(self) -> Path:
        return self.meta / "study.yaml"

    @property
    def lock(self) -> Path:
        return self.meta / "lock"

    @property
    def stop(self) -> Path:
        return self.meta / "stop"

    def run_dir(self, run_id: str) -> Path:
        """The run directory of ``<task>/<method>/seed<k>``."""
        return self.out / run_id

    def log(self, run_id: str) -> Path:
        return self.meta / "logs" / f"{run_id}.log"

    def heartbeat(self, run_id: str) -> Path:
        return self.meta / "heartbeats" / f"{run_id}.json"
