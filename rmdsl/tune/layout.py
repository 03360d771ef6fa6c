"""Where a search keeps things: its storage, the trials' run directories and the driver's own files.

Layout of a search directory ``OUT``::

    OUT/study.db                              the Optuna storage (the default; any Optuna URL may be given instead)
    OUT/trials/<n>/<task>/seed<k>/            trial n's runs: ordinary `rmc train` run directories
    OUT/confirm/<n>/<task>/seed<k>/           --confirm's runs of trial n on fresh seeds (an `rmc sweep` directory)
    OUT/.tune/tuning.yaml                     the tuning file of the last search started here
    OUT/.tune/claims/<n>.lock                 held (flock) by the driver running trial n
    OUT/.tune/stops/trials/<n>/<task>/seed<k> a stop request for one run (pruned, or Ctrl-C)
    OUT/.tune/logs/trials/<n>/<task>/seed<k>.log         a run's worker output, every attempt appended
    OUT/.tune/heartbeats/trials/<n>/<task>/seed<k>.json  a running run's worker: pid, host, last beat

As in a sweep directory (:mod:`rmdsl.sweep.layout`, whose logs and
heartbeats these are), run directories hold only what ``rmc train``
writes, so ``rmc eval``, ``rmc train --resume`` and ``rmc report`` read a
trial's runs unchanged.
"""

from __future__ import annotations

from pathlib import Path

from rmdsl.sweep.layout import SweepLayout

__all__ = ["TRIALS", "CONFIRM", "TuneLayout"]

TUNE_DIR = ".tune"
TRIALS = "trials"
CONFIRM = "confirm"
STORAGE_FILE = "study.db"


class TuneLayout(SweepLayout):
    """The paths of one search directory (see the module docstring); logs and heartbeats as a sweep's."""

    @property
    def meta(self) -> Path:
        return self.out / TUNE_DIR

    @property
    def tuning_copy(self) -> Path:
        return self.meta / "tuning.yaml"

    @property
    def storage_file(self) -> Path:
        return self.out / STORAGE_FILE

    @property
    def confirm(self) -> Path:
        """The ``rmc sweep`` directory of ``--confirm``'s runs."""
        return self.out / CONFIRM

    def claim(self, number: int) -> Path:
        return self.meta / "claims" / f"{number}.lock"

    def stop_request(self, run_id: str) -> Path:
        """The stop file of one run (each run has its own, so one trial can be pruned while others go on)."""
        return self.meta / "stops" / run_id

    @staticmethod
    def trial_prefix(number: int) -> str:
        """The run ids of trial ``number`` start with this (``trials/<n>``)."""
        return f"{TRIALS}/{number}"
