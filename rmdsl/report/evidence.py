"""The evidence of runs: the small files of each run a study commits under ``results/``.

A run's evidence is what a user needs to check its results without
rerunning it: its settings, its task, the versions it ran with, its
logs and, when ``stop_when_solved`` ended it, the step
(:data:`EVIDENCE_FILES`); never its models, replay buffers or TensorBoard
files. :func:`collect` copies it from a folder of runs to a
folder of evidence, the same relative paths; ``rmc report`` reads either.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from rmdsl.errors import RmdslError
from rmdsl.report.runs import find_runs
from rmdsl.runs.run_dir import CONFIG, EPISODES, EVAL, SOLVED, TASK, VERSIONS, RunDir, read_progress
from rmdsl.runs.stored import RESUMABLE_KEYS

__all__ = ["EVIDENCE_FILES", "collect"]

#: The files of a run that are evidence (small); everything else (models, buffers, tb/) is not copied.
EVIDENCE_FILES = (CONFIG, TASK, VERSIONS, EPISODES, EVAL, SOLVED)


def collect(source: Path, dest: Path, stream=None) -> list[Path]:
    """Copies the evidence files of every run under ``source`` to the same place under ``dest``.

    A copy in ``dest`` is kept, with a warning, when it is further than the
    run: it finished (its budget trained, or ``solved.json``) and the run has
    not, or neither finished and it logged more steps. A run started again
    from scratch on a new machine, with the id of one collected in an earlier
    session, would otherwise replace the longer evidence with its own first
    steps; a finished run replaces an unfinished copy even when it stopped
    sooner (``stop_when_solved``). A copy whose settings differ (other than
    those a resumed run may change) is another run, and is kept too.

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
        if target.is_dir():
            other = _other_settings(run, target)
            if other:
                print(f"collect: kept {target} over {run}: another run ({', '.join(other)} differ)", file=stream)
                continue
            here, there = _how_far(run), _how_far(target)
            if there > here:
                print(f"collect: kept {target} ({_describe(there)}) over {run} ({_describe(here)}): it got further",
                      file=stream)
                continue
        target.mkdir(parents=True, exist_ok=True)
        for name in EVIDENCE_FILES:
            if (run / name).is_file():
                shutil.copyfile(run / name, target / name)
            else:  # the run as it is now: e.g. solved.json goes when the run trained on past its solve
                (target / name).unlink(missing_ok=True)
        copied.append(target)
    return copied


def _how_far(run: Path) -> tuple[bool, int]:
    """(finished, steps): finished runs rank above unfinished ones, which rank by their steps."""
    steps = read_progress(RunDir(run)).steps
    try:
        budget = int(RunDir(run).read_config().get("total_steps", 0))
    except (RmdslError, TypeError, ValueError):
        budget = 0
    finished = (run / SOLVED).is_file() or 0 < budget <= steps
    return (finished, 0 if finished else steps)


def _describe(far: tuple[bool, int]) -> str:
    return "finished" if far[0] else f"{far[1]} steps"


def _other_settings(run: Path, copy: Path) -> list[str]:
    """Where two runs differ: settings both ``config.yaml`` files hold (but those a resumed run may change), the task.

    A key only one of them holds is a setting added to (or gone from) rmdsl
    between the two, at its default; ``task`` names the task where the runs
    were made (a path on each machine), ``task.rm`` is the task itself.
    """
    try:
        a, b = RunDir(run).read_config(), RunDir(copy).read_config()
    except RmdslError:
        return []  # an unreadable copy is replaced
    differ = sorted(k for k in set(a) & set(b) if k not in RESUMABLE_KEYS and k != "task" and a[k] != b[k])
    texts = [p / TASK for p in (run, copy)]
    if all(t.is_file() for t in texts) and texts[0].read_bytes() != texts[1].read_bytes():
        differ.append(TASK)
    return differ
