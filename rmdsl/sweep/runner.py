"""Running a sweep: plan, hand the runs to a backend, retry crashes, record the state, stop cleanly.

:func:`run_sweep` is what ``rmc sweep STUDY`` does:

1. **Plan** (:mod:`rmdsl.sweep.plan`): finished runs are skipped, started
   ones resumed, new ones started; an existing run made with other
   settings stops the sweep before anything runs.
2. **Lock** ``OUT/.sweep/lock``, so two sweeps never train the same run at
   once (a second one is refused, naming the first's pid).
3. **Run** the jobs on the backend (:class:`~rmdsl.sweep.local.LocalPool`
   or :class:`~rmdsl.sweep.ray_backend.RayPool`). A run that crashes (an
   exception, a killed worker) is retried up to the study's ``retries``
   times, each retry resuming from its last checkpoint; then it is failed,
   with the tail of its log, and the other runs go on. A run that
   ``rmc train`` refuses (a setting that cannot work with its task) fails
   at once: retrying cannot change that.
4. **Record** every change in ``OUT/.sweep/state.json`` (atomically), which
   with the run directories and heartbeats is what ``--status`` reads.

**Ctrl-C** (SIGINT): the first one writes the stop file; every running run
saves a checkpoint and stops, no new run starts, and the sweep returns with
``interrupted`` set (``rmc sweep`` exits 130). Rerunning the same command
resumes. A second Ctrl-C makes the runs abort at once (each still saving a
checkpoint); a third stops waiting for them.
"""

from __future__ import annotations

import os
import secrets
import socket
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

from rmdsl.errors import RmdslError
from rmdsl.fileio import write_text
from rmdsl.locks import exclusive_lock
from rmdsl.runs.csv_log import last_row
from rmdsl.runs.run_dir import EPISODES
from rmdsl.sweep.layout import SweepLayout
from rmdsl.sweep.plan import SKIP, plan_study
from rmdsl.sweep.progress import StepRates, SweepProgress
from rmdsl.sweep.status import DONE, FAILED, PENDING, RUNNING, heartbeat_alive
from rmdsl.sweep.worker import CRASH, ERROR, INTERRUPTED, SKIPPED, Job, Outcome, log_tail, read_json, write_json
from rmdsl.sweep.interrupts import InterruptCounter

#: Lines of a failed run's log shown with its failure.
TAIL_LINES = 15
#: Seconds between looks at the backend (and at the runs' progress).
POLL = 0.5


@dataclass
class SweepResult:
    """How a sweep ended.

    Attributes:
        done: Runs finished by this sweep.
        skipped: Runs that were finished already.
        failed: Run -> what went wrong, with the tail of its log.
        pending: Runs left unfinished (the sweep was interrupted).
        interrupted: Stopped by Ctrl-C (or a stop request).
        seconds: The sweep's wall-clock time, planning included.
        train_seconds: Time the workers spent in ``rmc train``'s function, summed over jobs.
        jobs: Jobs executed (attempts, retries included).
    """

    done: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    pending: list[str] = field(default_factory=list)
    interrupted: bool = False
    seconds: float = 0.0
    train_seconds: float = 0.0
    jobs: int = 0


def _check_out(study) -> None:
    """Refuses a sweep directory that holds someone else's files (``rmc train --out`` refuses them too).

    A folder is the sweep's when it is missing or empty, holds ``.sweep/``
    (a sweep used it), or holds only this study's task folders.

    Raises:
        RmdslError: Naming the folder and a few of its files.
    """
    out = study.out
    if not out.exists():
        return
    if not out.is_dir():
        raise RmdslError(f"the sweep directory {out} is a file; give another out (or --out)")
    entries = sorted(p.name for p in out.iterdir())
    labels = {r.task_label for r in study.runs}
    if not entries or ".sweep" in entries or set(entries) <= labels:
        return
    shown = ", ".join(entries[:5]) + (", ..." if len(entries) > 5 else "")
    raise RmdslError(f"{out} holds other files ({shown}) and no sweep: pick an empty or new folder for out (or --out)")


def _locked(layout: SweepLayout):
    """Holds ``OUT/.sweep/lock`` (see :mod:`rmdsl.locks`): one sweep per directory."""
    layout.meta.mkdir(parents=True, exist_ok=True)
    return exclusive_lock(layout.lock, lambda holder: (
        f"a sweep is already running in {layout.out} ({holder}); watch it with rmc sweep STUDY --status, or stop it first"))


def make_backend(name: str, *, workers: int, address: str | None, gpus_per_run: float | None, retries: int,
                 cpus: tuple[int, ...] | None = None):
    """The backend called ``name`` (``local`` or ``ray``); ``cpus`` pins the local workers (:mod:`rmdsl.sweep.cpus`).

    Raises:
        ModuleNotFoundError: ``ray`` without the ``ray`` extra (the CLI names the pip command).
        RmdslError: An unknown backend.
    """
    if name == "local":
        from rmdsl.sweep.local import LocalPool

        return LocalPool(workers, cpus)
    if cpus:
        raise RmdslError("--cpus applies to the local backend only (Ray places its own tasks)")
    if name == "ray":
        from rmdsl.sweep.ray_backend import RayPool

        return RayPool(address, workers, gpus_per_run, retries)
    raise RmdslError(f"unknown backend {name!r}: local or ray")


def run_sweep(
    study,
    *,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    gpus_per_run: float | None = None,
    retries: int | None = None,
    stream=None,
    live: bool | None = None,
    cpus: tuple[int, ...] | None = None,
) -> SweepResult:
    """Makes every run of ``study`` that is not finished (see the module docstring).

    Args:
        study: A :class:`~rmdsl.sweep.study.Study`.
        backend: ``local`` (worker processes) or ``ray``.
        workers: Local worker processes, or the CPUs of a local Ray
            instance (default: the number of cores).
        address: A Ray cluster's address, or ``auto``; ``None`` starts a local instance.
        gpus_per_run: GPUs per Ray task.
        retries: Attempts after a crash (default: the study's ``retries``).
        stream: Where progress goes (default: stderr).
        live: Draw a live bar (default: when ``stream`` is a terminal).
        cpus: Pin the local workers to these CPUs (:mod:`rmdsl.sweep.cpus`).

    Raises:
        RmdslError: Existing runs that do not match the study, another
            sweep running in the same directory, a bad backend setting.
    """
    t0 = time.perf_counter()
    _check_out(study)
    retries = study.retries if retries is None else retries
    workers = workers or os.cpu_count() or 1
    plan = plan_study(study)
    layout = SweepLayout(study.out)
    result = SweepResult()
    todo = [p for p in plan if p.action != SKIP]
    result.skipped = [p.spec.id for p in plan if p.action == SKIP]
    progress = SweepProgress(len(plan), len(result.skipped), stream, live)
    if not todo:
        progress.event(f"rmc sweep: all {len(plan)} runs of {study.path} are finished in {study.out}")
        progress.close()
        result.seconds = time.perf_counter() - t0
        return result

    session = secrets.token_hex(8)
    runs_state = {p.spec.id: {"state": DONE if p.action == SKIP else PENDING, "attempts": 0} for p in plan}
    state = {
        "study": str(study.path.resolve()),
        "session": session,
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "backend": backend,
        "started": time.time(),
        "runs": runs_state,
    }

    def save(**extra) -> None:
        state.update(extra, updated=time.time())
        write_json(layout.state, state)

    def job(spec, attempt: int) -> Job:
        return Job(
            spec.id, str(layout.run_dir(spec.id).resolve()), spec.config.to_dict(), spec.task_source,
            str(layout.log(spec.id).resolve()), str(layout.heartbeat(spec.id).resolve()), str(layout.stop.resolve()),
            session, attempt, watch_parent=backend == "local",
        )

    with _locked(layout):

        layout.stop.unlink(missing_ok=True)  # a stale request of an earlier sweep
        write_text(layout.study_copy, study.text)
        save()
        counts = {v: sum(p.action == v for p in todo) for v in ("start", "resume")}
        progress.event(f"rmc sweep: {len(plan)} runs in {study.out}: {len(result.skipped)} finished, "
                       f"{counts['resume']} to resume, {counts['start']} to start; backend {backend}, "
                       f"{workers} worker{'s' if workers != 1 else ''}")
        queue = deque(job(p.spec, 1) for p in todo)
        active: dict[str, Job] = {}
        try:
            # A Ctrl-C while the backend starts (ray.init can wait long for a cluster) ends the sweep at once.
            pool = make_backend(backend, workers=workers, address=address, gpus_per_run=gpus_per_run, retries=retries,
                                cpus=cpus)
        except BaseException:
            progress.close()
            raise
        with InterruptCounter() as interrupts:
            try:
                seen_interrupts = 0
                last_look = 0.0
                running, speed = 0, 0.0
                rates = StepRates()
                while queue or active:
                    if interrupts.count > seen_interrupts:
                        if seen_interrupts == 0:
                            write_text(layout.stop, session + "\n")
                            progress.event("rmc sweep: stopping: every running run saves a checkpoint "
                                           "(Ctrl-C again to abort them)")
                        else:
                            pool.interrupt()
                        seen_interrupts = interrupts.count
                    stopping = seen_interrupts > 0
                    while queue and not stopping and pool.free() > 0:
                        j = queue.popleft()
                        pool.submit(j)
                        active[j.run_id] = j
                        runs_state[j.run_id].update(state=RUNNING, attempts=j.attempt)
                        save()
                    if stopping and queue:
                        result.pending.extend(j.run_id for j in queue)
                        queue.clear()
                    for outcome in pool.wait(POLL):
                        j = active.pop(outcome.run_id)
                        result.jobs += outcome.status != SKIPPED
                        result.train_seconds += outcome.seconds
                        retry = _handle(outcome, j, retries, stopping, runs_state, result, progress, layout)
                        if retry is not None:
                            queue.appendleft(job(study.run(j.run_id), j.attempt + 1))
                        save()
                    now = time.monotonic()
                    if now - last_look >= 1.0:
                        running, speed = _training_now(layout, active, session, rates, now)
                        last_look = now
                    done = sum(s["state"] == DONE for s in runs_state.values())
                    progress.update(done, min(running, len(active)), len(result.failed), speed)
                result.interrupted = seen_interrupts > 0
            finally:
                pool.close()
                layout.stop.unlink(missing_ok=True)
                for s in runs_state.values():
                    if s["state"] == RUNNING:  # the sweep ends under it (a third Ctrl-C, an error)
                        s["state"] = PENDING
                save(finished=time.time(), interrupted=result.interrupted or interrupts.count > 0)
                progress.close()
    result.seconds = time.perf_counter() - t0
    return result


def _handle(outcome: Outcome, job: Job, retries: int, stopping: bool, runs_state: dict, result: SweepResult,
            progress: SweepProgress, layout: SweepLayout):
    """Records one outcome; returns the job to retry, if any."""
    from rmdsl.sweep.ray_backend import LOST

    run_id = outcome.run_id
    entry = runs_state[run_id]
    if outcome.status == "done":
        entry.update(state=DONE, error="")
        result.done.append(run_id)
        progress.event(f"rmc sweep: done {run_id} ({outcome.steps} steps, {outcome.seconds:.1f} s)")
        return None
    if outcome.status in (INTERRUPTED, SKIPPED):
        entry.update(state=PENDING)
        result.pending.append(run_id)
        if outcome.status == INTERRUPTED:
            progress.event(f"rmc sweep: stopped {run_id} at step {outcome.steps}; checkpoint saved")
        return None
    log = layout.log(run_id)
    if outcome.status == CRASH and job.attempt <= retries and not stopping:
        entry.update(state=PENDING, error=outcome.message)
        progress.event(f"rmc sweep: {run_id} crashed (attempt {job.attempt} of {retries + 1}): {outcome.message}; "
                       "retrying from its last checkpoint")
        return job
    if outcome.status == CRASH and stopping:
        entry.update(state=PENDING, error=outcome.message)
        result.pending.append(run_id)
        progress.event(f"rmc sweep: {run_id} crashed while stopping: {outcome.message}")
        return None
    # ERROR (retrying cannot help), LOST (the backend's retries are spent), or CRASH with none left.
    tail = log_tail(log, TAIL_LINES)
    why = {ERROR: "", CRASH: f" after {job.attempt} attempt{'s' if job.attempt != 1 else ''}", LOST: ""}.get(outcome.status, "")
    message = f"{outcome.message}{why}"
    entry.update(state=FAILED, error=message)
    result.failed[run_id] = message + (f"\n  last lines of {log}:\n" + _indent(tail, "    ") if tail else "")
    progress.event(f"rmc sweep: FAILED {run_id}: {result.failed[run_id]}")
    return None


def _indent(text: str, prefix: str) -> str:
    return "\n".join(prefix + line for line in text.splitlines())


def _training_now(layout: SweepLayout, active: dict[str, Job], session: str, rates: StepRates,
                  now: float) -> tuple[int, float]:
    """How many runs train now (a live heartbeat of this sweep: Ray's queued tasks do not count), and
    the sum of their steps/s as the sweep measures it (:class:`~rmdsl.sweep.progress.StepRates`, from
    the newest step each run's episodes.csv holds)."""
    running = 0
    wall = time.time()
    training = set()
    for run_id in active:
        beat = heartbeat_alive(layout, run_id, wall)
        if beat is None or beat.get("session") != session:
            continue
        running += 1
        training.add(run_id)
        row = last_row(layout.run_dir(run_id) / EPISODES)
        try:
            step = int(row["step"]) if row else None
        except (KeyError, TypeError, ValueError):
            step = None
        if step is not None:
            rates.observe(run_id, step, now)
    rates.forget(training)
    return running, rates.total(now)


def read_state(out: str | Path) -> dict:
    """The state file of the sweep directory ``out`` (empty when there is none)."""
    return read_json(SweepLayout(out).state) or {}
