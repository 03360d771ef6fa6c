"""What a (re)run of a sweep does with each run: skip it, resume it, or start it — never mix settings.

A run directory that already exists must have been made with the settings
the study gives it now. Its stored ``config.yaml`` is read through the same
rules as any config (:func:`rmdsl.runs.config.make_config`) and compared
key by key with the run's resolved configuration, except

* ``total_steps``, which may grow (the run resumes and trains longer; a
  smaller count than the run was made for is a change);
* ``progress``, which only decides whether a bar is drawn;
* ``task``, whose *text* is compared instead (the run's ``task.rm`` with
  the task the study names now): a study moved to another folder names its
  task files by other paths, and a task file edited since is a change even
  at the same path.

Every difference is an error naming the run and the key, with both values:
results made with two settings must never be silently mixed in one sweep.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from rmdsl.errors import RmdslError
from rmdsl.runs.run_dir import CONFIG, TASK
from rmdsl.runs.stored import stored_differences
from rmdsl.sweep.layout import SweepLayout
from rmdsl.sweep.status import is_done, run_facts
from rmdsl.sweep.study import RunSpec

START, RESUME, SKIP = "start", "resume", "skip"
#: The most differences listed in one error.
MAX_LISTED = 12


@dataclass(frozen=True)
class Planned:
    """A run and what this sweep does with it (``start``, ``resume`` or ``skip``)."""

    spec: RunSpec
    action: str
    steps: int  # where it stands now


def differences(spec: RunSpec, run_dir: Path) -> list[str]:
    """How the run in ``run_dir`` differs from ``spec`` (one line per key; empty: the same run).

    The rule is :func:`rmdsl.runs.stored.stored_differences`, the
    one that resuming a run checks too.
    """

    try:
        found = stored_differences(run_dir, spec.config, spec.task_source)
    except RmdslError as exc:
        return [f"{spec.id}: its stored run cannot be read ({exc})"]
    out = []
    for key, was, now in found:
        if key == TASK:  # texts, not paths
            out.append(f"{spec.id}: task: the run's {TASK} differs from the text of {spec.config.task} "
                       "(the task file was edited, or another task has this label)")
        elif key == "total_steps":
            out.append(f"{spec.id}: total_steps is {was} in the run, the study now says {now} "
                       "(a run may train longer, not shorter)")
        else:
            out.append(f"{spec.id}: {key} is {was!r} in the run, the study now says {now!r}")
    return out


def plan_study(study) -> list[Planned]:
    """What to do with each run of ``study``.

    Raises:
        RmdslError: Existing runs were made with other settings (every
            difference listed, naming the run and the key), or a run's
            folder is a file.
    """

    layout = SweepLayout(study.out)
    if study.out.exists() and not study.out.is_dir():
        raise RmdslError(f"the sweep directory {study.out} is a file")
    planned: list[Planned] = []
    problems: list[str] = []
    for spec in study.runs:
        run_dir = layout.run_dir(spec.id)
        if run_dir.exists() and not run_dir.is_dir():
            problems.append(f"{spec.id}: {run_dir} is a file, not a run directory")
            continue
        if not (run_dir / CONFIG).is_file():
            if run_dir.is_dir() and any(run_dir.iterdir()):
                problems.append(f"{spec.id}: {run_dir} holds files but no run (no {CONFIG}); move them away")
                continue
            planned.append(Planned(spec, START, 0))
            continue
        diff = differences(spec, run_dir)
        if diff:
            problems.extend(diff)
            continue
        facts = run_facts(run_dir)
        planned.append(Planned(spec, SKIP if is_done(facts, spec.total_steps, spec.config.stop_when_solved) else RESUME, facts.checkpoint_step))
    if problems:
        shown = problems[:MAX_LISTED]
        more = f"\n  ... and {len(problems) - MAX_LISTED} more" if len(problems) > MAX_LISTED else ""
        raise RmdslError(
            f"{study.path}: existing runs in {study.out} do not match the study:\n  " + "\n  ".join(shown) + more
            + "\n  change the study back, or move those run directories away to make them again"
        )
    return planned
