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
from rmdsl.runs.config import make_config
from rmdsl.runs.skill_config import RESUMABLE as SKILL_RESUMABLE, is_skill_config
from rmdsl.runs.stored import stored_differences

__all__ = ["EVIDENCE_FILES", "collect"]

#: The files of a run that are evidence (small); everything else (models, buffers, tb/) is not copied.
EVIDENCE_FILES = (CONFIG, TASK, VERSIONS, EPISODES, EVAL, SOLVED)


def collect(source: Path, dest: Path, stream=None) -> list[Path]:
    """Copies the evidence files of every run under ``source`` to the same place under ``dest``.

    A copy already in ``dest`` is replaced by the run's files when the run
    continues it (the copy's evaluations are the first of the run's) or
    finished where the copy did not; it is kept, with a warning, when it
    finished (its budget trained, or ``solved.json``) and the run has not, or
    when it logged more steps. A run started again from scratch on a new
    machine, with the id of one collected in an earlier session, would
    otherwise replace the longer evidence with its own first steps, while a
    run that stopped at its solved evaluation (``stop_when_solved``)
    replaces an unfinished copy even when it stopped sooner. A copy of a
    run with other settings (:func:`rmdsl.runs.stored.stored_differences`,
    the rule ``--resume`` applies) is another run, and is kept too.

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
            why = _keep_copy(run, target)
            if why:
                print(f"collect: kept {target} over {run}: {why}", file=stream)
                continue
        target.mkdir(parents=True, exist_ok=True)
        for name in EVIDENCE_FILES:
            if (run / name).is_file():
                shutil.copyfile(run / name, target / name)
            else:  # the run as it is now: e.g. solved.json goes when the run trained on past its solve
                (target / name).unlink(missing_ok=True)
        copied.append(target)
    return copied


def _keep_copy(run: Path, copy: Path) -> str | None:
    """Why the copy is worth more than the run's files (``None``: replace it)."""
    (run_done, run_steps), (copy_done, copy_steps) = _progress(run), _progress(copy)
    if _continues(run, copy) and run_steps >= copy_steps:
        return None
    if run_done != copy_done:
        return None if run_done else f"it finished ({copy_steps} steps), the run has not ({run_steps} steps)"
    if copy_steps > run_steps:
        return f"it got further ({copy_steps} steps, the run {run_steps})"
    return None


def _progress(run: Path) -> tuple[bool, int]:
    """(finished: its budget trained or ``solved.json``, steps logged)."""
    steps = read_progress(RunDir(run)).steps
    try:
        budget = int(RunDir(run).read_config().get("total_steps", 0))
    except (RmdslError, TypeError, ValueError):
        budget = 0
    return (run / SOLVED).is_file() or 0 < budget <= steps, steps


def _continues(run: Path, copy: Path) -> bool:
    """Whether the copy's evaluations (at least one) are the first ones of the run: the same run, further on."""
    try:
        ours = (run / EVAL).read_text(encoding="utf-8").splitlines()
        theirs = (copy / EVAL).read_text(encoding="utf-8").splitlines()
    except (OSError, ValueError):
        return False
    return len(theirs) > 1 and ours[:len(theirs)] == theirs


def _other_settings(run: Path, copy: Path) -> list[str]:
    """The settings (and ``task.rm``) in which the copy is another run than the run, by ``--resume``'s rule.

    A key only one of them stores is a setting added to rmdsl between the two,
    at its default; a budget may differ (a resumed run may train longer).
    Skill runs, which have a configuration of their own, compare the keys
    both store, except those a resumed skill run may change.
    """
    try:
        ours, theirs = RunDir(run).read_config(), RunDir(copy).read_config()
        if is_skill_config(ours) or is_skill_config(theirs):
            return sorted(k for k in set(ours) & set(theirs)
                          if k not in SKILL_RESUMABLE and ours[k] != theirs[k])
        task = (run / TASK).read_text(encoding="utf-8") if (run / TASK).is_file() else ""
        found = stored_differences(copy, make_config(ours), task)
    except RmdslError:
        return []  # an unreadable copy (or run) is not protected: the run's files are the evidence now
    return [key for key, _, _ in found if key != "total_steps"]
