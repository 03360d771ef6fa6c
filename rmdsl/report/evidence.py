"""The evidence of runs: the small files of each run a study commits under ``results/``.

A run's evidence is what a user needs to check its results without
rerunning it: its settings, its task, the versions it ran with, its
logs and, when ``stop_when_solved`` ended it, the step (:data:`EVIDENCE_FILES`); never its models, replay buffers or
TensorBoard files. :func:`collect` copies it from a folder of runs to a
folder of evidence, the same relative paths; ``rmc report`` reads either.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from rmdsl.report.runs import find_runs
from rmdsl.runs.run_dir import CONFIG, EPISODES, EVAL, SOLVED, TASK, VERSIONS, RunDir, read_progress

__all__ = ["EVIDENCE_FILES", "collect"]

#: The files of a run that are evidence (small); everything else (models, buffers, tb/) is not copied.
EVIDENCE_FILES = (CONFIG, TASK, VERSIONS, EPISODES, EVAL, SOLVED)


def collect(source: Path, dest: Path, stream=None) -> list[Path]:
    """Copies the evidence files of every run under ``source`` to the same place under ``dest``.

    A run whose copy in ``dest`` got further (more steps logged) is left
    out, with a warning: a run started again from scratch on a new machine,
    with the id of one collected in an earlier session, would otherwise
    replace the longer evidence with its own first steps.

    Args:
        source: A folder of runs.
        dest: The folder of their evidence.
        stream: Where the warnings go (default: ``sys.stderr``).

    Returns:
        The run folders written under ``dest``.
    """
    source, dest = Path(source), Path(dest)
    stream = sys.stderr if stream is None else stream
    copied = []
    for run in find_runs(source):
        target = dest / run.relative_to(source)
        here, there = read_progress(RunDir(run)).steps, read_progress(RunDir(target)).steps if target.is_dir() else 0
        if there > here:
            print(f"collect: kept {target} ({there} steps) over {run} ({here} steps): it got further", file=stream)
            continue
        target.mkdir(parents=True, exist_ok=True)
        for name in EVIDENCE_FILES:
            if (run / name).is_file():
                shutil.copyfile(run / name, target / name)
            else:  # the run as it is now: e.g. solved.json goes when the run trained on past its solve
                (target / name).unlink(missing_ok=True)
        copied.append(target)
    return copied
