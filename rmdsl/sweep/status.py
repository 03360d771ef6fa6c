"""The state of each run of a sweep, read from the files on disk only.

So ``rmc sweep --status`` works from another shell while a sweep runs, after
it ended or was killed, and on any node that sees the sweep directory. A
run is

* ``done`` — its ``final_model.zip`` exists and its newest checkpoint has
  reached the study's step count, or ``stop_when_solved`` ended it below
  that count at a solved evaluation (``solved.json``);
* ``running`` — a worker's heartbeat for it is fresh and says it has not
  ended;
* ``failed`` — the last sweep gave up on it (``state.json`` says so; the
  message and the log are shown);
* ``pending`` — anything else: not started, or stopped with a checkpoint
  to resume from (its steps say how far it got).

Steps come from :func:`~rmdsl.runs.run_dir.read_progress` (the newest
checkpoint and the ends of the logs); last return and steps/s from the newest
row of the run's ``episodes.csv`` (read from the end of the file).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

from rmdsl.runs.run_dir import CONFIG, FINAL_MODEL, SOLVED, Progress, RunDir, read_progress
from rmdsl.sweep.layout import SweepLayout
from rmdsl.sweep.worker import HEARTBEAT_STALE, read_json

PENDING, RUNNING, DONE, FAILED = "pending", "running", "done", "failed"


@dataclass(frozen=True)
class RunFacts:
    """What a run directory says about its progress."""

    exists: bool  # it holds a run (config.yaml)
    progress: Progress  # how far it got (all 0 when it holds no run)
    final: bool  # final_model.zip exists
    last_return: float | None
    steps_per_s: float | None
    solved: bool = False  # solved.json exists: stop_when_solved ended its training

    @property
    def checkpoint_step(self) -> int:
        """The newest checkpoint's step (0: none, or a damaged one): where a resume starts."""
        return self.progress.checkpoint_step

    @property
    def steps(self) -> int:
        """The steps the run reached, by its checkpoints or its logs."""
        return self.progress.steps


def _float(text: str | None) -> float | None:
    """A log cell as a finite number, or ``None`` (empty, garbage, NaN or infinite: shown as ``-``)."""
    try:
        value = float(text) if text not in (None, "") else None
    except ValueError:
        return None
    return value if value is not None and math.isfinite(value) else None


def run_facts(run_dir: Path) -> RunFacts:
    """Reads a run directory's progress (missing files mean no progress)."""
    exists = (run_dir / CONFIG).is_file()
    progress = read_progress(RunDir(run_dir)) if exists else Progress(0, 0, None)
    row = progress.last_episode
    return RunFacts(
        exists,
        progress,
        (run_dir / FINAL_MODEL).is_file(),
        _float(row.get("return")) if row else None,
        _float(row.get("steps_per_s")) if row else None,
        (run_dir / SOLVED).is_file(),
    )


def is_done(facts: RunFacts, total_steps: int, stop_when_solved: bool = False) -> bool:
    """Whether a run has finished: its final model written, and its logs or checkpoints at the study's step count.

    With ``stop_when_solved`` (the study's setting) a run that the setting
    stopped at a solved evaluation (``solved.json``) is finished too, below
    its budget; one that trained an earlier, shorter budget unsolved is not.
    """
    return facts.final and (facts.steps >= total_steps or (stop_when_solved and facts.solved))


def heartbeat_alive(layout: SweepLayout, run_id: str, now: float | None = None) -> dict | None:
    """The heartbeat of a run's worker if it is fresh and not ended, else ``None``."""
    beat = read_json(layout.heartbeat(run_id))
    if beat is None or "ended" in beat:
        return None
    updated = beat.get("updated")
    if not isinstance(updated, (int, float)) or (now or time.time()) - updated > HEARTBEAT_STALE:
        return None
    return beat


@dataclass(frozen=True)
class RunStatus:
    """One row of the status table."""

    run_id: str
    state: str
    steps: int
    total_steps: int
    last_return: float | None
    steps_per_s: float | None
    message: str = ""  # why it failed
    log: str = ""


def sweep_status(study) -> list[RunStatus]:
    """The state of every run of ``study`` (a :class:`~rmdsl.sweep.study.Study`), from disk."""
    layout = SweepLayout(study.out)
    state = read_json(layout.state) or {}
    recorded = state.get("runs") if isinstance(state.get("runs"), dict) else {}
    now = time.time()
    rows = []
    for spec in study.runs:
        facts = run_facts(layout.run_dir(spec.id))
        entry = recorded.get(spec.id) if isinstance(recorded.get(spec.id), dict) else {}
        message = ""
        if is_done(facts, spec.total_steps, spec.config.stop_when_solved):
            s = DONE
        elif heartbeat_alive(layout, spec.id, now) is not None:
            s = RUNNING
        elif entry.get("state") == FAILED:
            s, message = FAILED, str(entry.get("error", ""))
        else:
            s = PENDING
        speed = facts.steps_per_s if s == RUNNING or s == DONE else None
        rows.append(RunStatus(spec.id, s, facts.steps, spec.total_steps, facts.last_return, speed, message,
                              str(layout.log(spec.id))))
    return rows


def format_table(rows: list[RunStatus]) -> str:
    """The status table: run, state, steps, last return, steps/s; then counts and failures."""
    header = ("run", "state", "steps", "last return", "steps/s")
    body = [
        (
            r.run_id,
            r.state,
            f"{r.steps}/{r.total_steps}",
            "-" if r.last_return is None else f"{r.last_return:.1f}",
            "-" if r.steps_per_s is None else f"{r.steps_per_s:.0f}",
        )
        for r in rows
    ]
    widths = [max(len(str(x)) for x in col) for col in zip(header, *body)]
    right = {2, 3, 4}

    def line(cells) -> str:
        return "  ".join(str(c).rjust(w) if i in right else str(c).ljust(w) for i, (c, w) in enumerate(zip(cells, widths))).rstrip()

    out = [line(header)] + [line(b) for b in body]
    counts = {s: sum(r.state == s for r in rows) for s in (DONE, RUNNING, PENDING, FAILED)}
    out.append(f"{len(rows)} runs: " + ", ".join(f"{n} {s}" for s, n in counts.items()))
    for r in rows:
        if r.state == FAILED:
            out.append(f"failed {r.run_id}: {r.message.splitlines()[0] if r.message else 'see its log'} (log: {r.log})")
    return "\n".join(out)
