"""``rmc sweep``: a study's grid of runs (tasks × methods × seeds), on local worker processes or Ray.

* :mod:`rmdsl.sweep.study` — study files, validated with line numbers;
* :mod:`rmdsl.sweep.plan` — skip finished runs, resume started ones, refuse changed settings;
* :mod:`rmdsl.sweep.runner` — :func:`run_sweep`: retries, Ctrl-C, the state file;
* :mod:`rmdsl.sweep.local`, :mod:`rmdsl.sweep.ray_backend` — the two backends;
* :mod:`rmdsl.sweep.worker` — one run inside a worker (logs, heartbeats, stop requests);
* :mod:`rmdsl.sweep.status` — ``--status``, from the files on disk;
* :mod:`rmdsl.sweep.layout` — where everything lives in the sweep directory.

Each run is an ordinary ``rmc train`` run directory made by
:func:`rmdsl.learners.training`. Importing this package imports no torch; the
worker processes do.
"""

from __future__ import annotations

from rmdsl.sweep.runner import SweepResult, run_sweep
from rmdsl.sweep.status import sweep_status
from rmdsl.sweep.study import RunSpec, Study, load_study

__all__ = ["RunSpec", "Study", "SweepResult", "load_study", "run_sweep", "sweep_status"]
