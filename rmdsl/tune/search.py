"""Running a search: ask trials, train their runs on the sweep's workers, prune from their evaluations, tell.

:func:`run_tuning` is what ``rmc tune FILE`` does:

1. **Open** the Optuna study of the tuning file (:mod:`rmdsl.tune.optuna_study`),
   creating it on the first run; a study made from another tuning file is
   refused.
2. **Claim trials** while workers are free: first any trial another driver
   left running (it was killed, or stopped by Ctrl-C), which is *resumed*
   with its number, parameters and run directories; then new trials
   (enqueued ones first), until ``trials`` trials are finished (complete or
   pruned) or running. A driver holds ``OUT/.tune/claims/<n>.lock`` for
   each trial it runs, so two drivers sharing a search never run one trial.
3. **Train** each trial's runs (tasks × seeds) as sweep jobs
   (:func:`rmdsl.sweep.worker.execute` on the :class:`~rmdsl.sweep.local.LocalPool`
   or the Ray backend): ordinary run directories ``OUT/trials/<n>/<task>/seed<k>``
   that start, or resume from their last checkpoint, by themselves. A run
   that crashes is retried (``retries``) from its checkpoint; a run ``rmc
   train`` refuses fails its trial at once.
4. **Prune**: every :data:`LOOK_EVERY` seconds the driver reads the runs'
   ``eval.csv`` (whole rows only) and reports each new evaluation step, once
   every run of the trial has reached it, as the trial's intermediate value
   (:meth:`~rmdsl.tune.objective.Objective.value_at`). When the pruner says
   so, the trial's runs get their own stop request: each saves a checkpoint
   and stops, exactly as a Ctrl-C of ``rmc train`` does, and the trial is
   told ``PRUNED`` (its run directories end early, with that checkpoint).
   A run whose value is *settled* (:meth:`~rmdsl.tune.objective.Objective.settled`:
   for ``solved``, its first solved evaluation) is stopped the same way, on
   its own, and counts as finished: the trial completes with the value it
   would have had at the budget, without the steps. A resumed trial does not
   train its settled runs again. With ``solved`` and the default criterion
   the runs also train with ``stop_when_solved``, so each stops at that
   evaluation by itself, even where a stop request cannot reach it (a Ray
   worker off its process's main thread).
5. **Tell** a trial whose runs all finished its value
   (:func:`~rmdsl.tune.objective.trial_value`); one whose runs failed, ``FAIL``
   with the reason (it does not count towards ``trials``; after
   :data:`MAX_FAILED_IN_A_ROW` failed trials in a row the search stops).

**Ctrl-C** (SIGINT): the first one stops every running run with a checkpoint
(no new trial starts) and leaves their trials ``RUNNING`` with no owner, so
the same command resumes them; ``rmc tune`` exits 130. A second Ctrl-C makes
the runs abort at once (each still saving a checkpoint); a third stops
waiting. A driver killed outright leaves its trials the same way (their
owner's process is gone), and its local workers checkpoint and stop by
themselves (they watch the driver).
"""

from __future__ import annotations

import contextlib
import os
import secrets
import sys
import time
from collections import deque
from dataclasses import dataclass, field

from rmdsl.errors import RmdslError
from rmdsl.fileio import write_text
from rmdsl.locks import exclusive_lock
from rmdsl.runs.run_dir import SOLVED
from rmdsl.sweep.plan import differences
from rmdsl.sweep.runner import make_backend
from rmdsl.sweep.status import heartbeat_alive, is_done, run_facts
from rmdsl.sweep.study import RunSpec
from rmdsl.sweep.worker import CRASH, DONE, INTERRUPTED, SKIPPED, Job, Outcome, log_tail
from rmdsl.tune.objective import RunEvaluations, read_evaluations, trial_value
from rmdsl.tune.optuna_study import OWNER_BEAT, RUNNING, Search, TrialInfo, open_search
from rmdsl.tune.tuning_file import Tuning
from rmdsl.sweep.interrupts import InterruptCounter

__all__ = ["TuneResult", "format_values", "run_tuning"]

#: Seconds between looks at the backend, and between reads of the running trials' evaluations.
POLL = 0.5
LOOK_EVERY = 1.0
#: Failed trials in a row after which the search stops (a setting every trial fails on, not bad luck).
MAX_FAILED_IN_A_ROW = 3
#: Lines of a failed run's log shown with its failure.
TAIL_LINES = 15

_QUEUED, _ACTIVE, _DONE, _STOPPED, _FAILED = "queued", "active", "done", "stopped", "failed"
#: Stopped (or never started again) because its value is settled: finished, for the search.
_SETTLED = "settled"
_ENDED = (_DONE, _SETTLED)


@dataclass
class TuneResult:
    """How a search (one ``rmc tune`` process) ended.

    Attributes:
        complete: Trials this process completed.
        pruned: Trials this process pruned.
        failed: Trial -> why it failed.
        left: Trials stopped unfinished (Ctrl-C): the next run resumes them.
        interrupted: Stopped by Ctrl-C.
        gave_up: Why the search stopped before ``trials`` (failures in a row), or ``""``.
        finished: Finished (complete or pruned) trials in the study at the end.
        seconds: Wall-clock time.
    """

    complete: list[int] = field(default_factory=list)
    pruned: list[int] = field(default_factory=list)
    failed: dict[int, str] = field(default_factory=dict)
    left: list[int] = field(default_factory=list)
    interrupted: bool = False
    gave_up: str = ""
    finished: int = 0
    seconds: float = 0.0


@dataclass
class _Run:
    spec: RunSpec
    state: str = _QUEUED
    attempt: int = 0
    message: str = ""
    size: int = -1  # eval.csv's size when last read
    evaluations: tuple = ()
    settling: bool = False  # asked to stop because its value is settled


@dataclass
class _Trial:
    trial: object  # optuna.trial.Trial
    number: int
    values: dict
    runs: dict[str, _Run]
    claim: contextlib.ExitStack
    reported: set = field(default_factory=set)
    prune_step: int | None = None
    failed: str = ""
    beat: float = 0.0


def format_values(values: dict) -> str:
    """``learning_rate=0.00123, batch_size=256``: a trial's values, short."""
    def one(v) -> str:
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    return ", ".join(f"{k}={one(v)}" for k, v in values.items())


def _check_out(tuning: Tuning) -> None:
    """Refuses a search directory holding someone else's files (as ``rmc sweep`` and ``rmc train --out`` do).

    Raises:
        RmdslError: Naming the folder and a few of its files.
    """
    out = tuning.out
    if not out.exists():
        return
    if not out.is_dir():
        raise RmdslError(f"the search directory {out} is a file; give another out (or --out)")
    entries = sorted(p.name for p in out.iterdir())
    ours = {".tune", "study.db", "study.db-journal", "trials", "confirm"}
    if ".tune" in entries or set(entries) <= ours:
        return
    shown = ", ".join(entries[:5]) + (", ..." if len(entries) > 5 else "")
    raise RmdslError(f"{out} holds other files ({shown}) and no search: pick an empty or new folder for out (or --out)")


class _Driver:
    """The state of one :func:`run_tuning` (see the module docstring)."""

    def __init__(self, tuning: Tuning, search: Search, pool, workers: int, backend: str, stream) -> None:
        self.tuning = tuning
        self.layout = tuning.layout
        self.search = search
        self.pool = pool
        self.workers = workers
        self.backend = backend
        self.stream = stream
        self.session = secrets.token_hex(8)
        self.active: dict[int, _Trial] = {}
        self.queue: deque[str] = deque()  # run ids waiting for a worker
        self.jobs: dict[str, int] = {}  # run id -> trial number, while a worker has it
        self.result = TuneResult()
        self.stopping = False
        self.failed_in_a_row = 0
        self.more = True  # whether _fill may find more work
        self._next_fill = 0.0

    # -- messages -------------------------------------------------------------------
    def say(self, message: str) -> None:
        print(f"rmc tune: {message}", file=self.stream, flush=True)

    # -- claiming trials -----------------------------------------------------------------
    def _claim(self, number: int) -> contextlib.ExitStack | None:
        """Holds trial ``number``'s claim lock, or ``None`` when another driver holds it."""
        path = self.layout.claim(number)
        path.parent.mkdir(parents=True, exist_ok=True)
        stack = contextlib.ExitStack()
        try:
            stack.enter_context(exclusive_lock(path, lambda holder: holder))
        except RmdslError:
            stack.close()
            return None
        return stack

    def fill(self) -> None:
        """Claims trials (left ones first, then new ones) while workers are free (see the module docstring)."""
        capacity = self.workers - len(self.jobs) - len(self.queue)
        now = time.monotonic()
        if capacity <= 0 or self.stopping or self.result.gave_up or now < self._next_fill:
            return
        infos = self.search.trials()
        finished = sum(t.state in ("complete", "pruned") for t in infos)
        running = [t for t in infos if t.state == RUNNING]
        waiting_for_others = False
        for info in sorted(running, key=lambda t: t.number):
            if capacity <= 0:
                break
            if info.number in self.active:
                continue
            if not info.owner_gone() or self._runs_alive(info):
                waiting_for_others = True
                continue
            claim = self._claim(info.number)
            if claim is None:  # another driver here took it just now
                waiting_for_others = True
                continue
            trial = self.search.attach(info.number)
            # A trial with nothing left to train still takes a slot this round: it is told at once.
            capacity -= max(1, self._start(trial, info.number, info.values, claim, resumed=True,
                                           reported=info.intermediate))
        started = len(running)
        while capacity > 0 and finished + started < self.tuning.trials and not self.result.gave_up:
            trial, values = self.search.ask()
            claim = self._claim(trial.number)
            if claim is None:  # impossible for a new number, unless someone holds a stale lock file open
                raise RmdslError(f"trial {trial.number}'s claim {self.layout.claim(trial.number)} is held by another process")
            capacity -= max(1, self._start(trial, trial.number, values, claim, resumed=False))
            started += 1
        self.more = waiting_for_others or finished + started < self.tuning.trials
        # Nothing to claim: look again in a while, not every poll (each look queries the storage).
        self._next_fill = 0.0 if capacity > 0 and self.more and not waiting_for_others else now + 2.0

    def _runs_alive(self, info: TrialInfo) -> bool:
        """Whether a worker of an earlier driver still runs one of this trial's runs (it is checkpointing)."""
        prefix = self.layout.trial_prefix(info.number)
        now = time.time()
        return any(heartbeat_alive(self.layout, f"{prefix}/{t.label}/seed{s}", now) is not None
                   for t in self.tuning.tasks for s in self.tuning.seeds)

    def _start(self, trial, number: int, values: dict, claim, resumed: bool, reported: dict | None = None) -> int:
        """Sets a claimed trial going; returns the worker slots it takes (its runs still to train)."""
        self.search.own(trial, self.session)
        t = _Trial(trial, number, values, {}, claim, set(reported or {}), beat=time.monotonic())
        self.active[number] = t
        try:
            specs = self.tuning.runs(self.layout.trial_prefix(number), values,
                                     stop_when_solved=self.tuning.objective.stops_training)
        except RmdslError as exc:  # a drawn combination rmc train refuses (the corners passed at parse time)
            t.failed = f"its settings are refused: {exc}"
            return 0
        todo = 0
        for spec in specs:
            run = _Run(spec)
            t.runs[spec.id] = run
            run_dir = self.layout.run_dir(spec.id)
            if run_dir.is_dir() and (run_dir / "config.yaml").is_file():
                diff = differences(spec, run_dir)
                if diff:
                    raise RmdslError(f"trial {number}'s run {run_dir} does not match the tuning file:\n  " + "\n  ".join(diff))
                if is_done(run_facts(run_dir), spec.total_steps, spec.config.stop_when_solved):
                    run.state = _DONE
                    continue
                if self.tuning.objective.settled(self._run_evaluations(run)):
                    run.state = _SETTLED
                    continue
            self.queue.append(spec.id)
            todo += 1
        verb = "resumed" if resumed else "started"
        self.say(f"trial {number} {verb}: {format_values(values)}" + (f" ({todo} of {len(specs)} runs to train)"
                                                                        if resumed else ""))
        return todo

    # -- running -----------------------------------------------------------------------
    def _job(self, run: _Run) -> Job:
        spec = self.layout.run_dir(run.spec.id)
        stop = self.layout.stop_request(run.spec.id)
        stop.unlink(missing_ok=True)  # a request of an earlier driver
        return Job(run.spec.id, str(spec.resolve()), run.spec.config.to_dict(), run.spec.task_source,
                   str(self.layout.log(run.spec.id).resolve()), str(self.layout.heartbeat(run.spec.id).resolve()),
                   str(stop.resolve()), self.session, run.attempt, watch_parent=self.backend == "local")

    def submit(self) -> None:
        while self.queue and not self.stopping and len(self.jobs) < self.workers and self.pool.free() > 0:
            run_id = self.queue.popleft()
            number = int(run_id.split("/")[1])
            t = self.active[number]
            run = t.runs[run_id]
            run.attempt += 1
            run.state = _ACTIVE
            self.pool.submit(self._job(run))
            self.jobs[run_id] = number

    def _request_stop(self, run_id: str) -> None:
        """Asks the worker running ``run_id`` to save a checkpoint and stop (its stop request file)."""
        path = self.layout.stop_request(run_id)
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text(path, self.session + "\n")

    def stop_runs(self, t: _Trial) -> None:
        """Asks the trial's running runs to checkpoint and stop; drops its queued ones."""
        for run_id, run in t.runs.items():
            if run.state == _ACTIVE:
                self._request_stop(run_id)
            elif run.state == _QUEUED:
                run.state = _STOPPED
        self.queue = deque(r for r in self.queue if not r.startswith(self.layout.trial_prefix(t.number) + "/"))

    def on_outcome(self, outcome: Outcome) -> None:
        number = self.jobs.pop(outcome.run_id, None)
        if number is None:
            return
        t = self.active[number]
        run = t.runs[outcome.run_id]
        if outcome.status == DONE:
            run.state = _DONE
            return
        if run.settling:
            # Read afresh: a run resumed after a crash truncates eval.csv to its checkpoint, which may
            # drop the evaluation that settled it. Then it was stopped for nothing and trains on.
            run.size = -1
            if self.tuning.objective.settled(self._run_evaluations(run)):
                run.state = _SETTLED
                if outcome.status not in (INTERRUPTED, SKIPPED):
                    self.say(f"{outcome.run_id} ended badly while it stopped ({outcome.message}); its value is settled")
                return
            run.settling = False
            if outcome.status in (INTERRUPTED, SKIPPED) and not self.stopping and t.prune_step is None and not t.failed:
                run.state = _QUEUED
                self.queue.appendleft(outcome.run_id)
                return
        if outcome.status in (INTERRUPTED, SKIPPED):
            run.state = _STOPPED
            return
        if outcome.status == CRASH and run.attempt <= self.tuning.retries and not self.stopping and t.prune_step is None:
            run.state = _QUEUED
            self.queue.appendleft(outcome.run_id)
            self.say(f"{outcome.run_id} crashed (attempt {run.attempt} of {self.tuning.retries + 1}): {outcome.message}; "
                     "retrying from its last checkpoint")
            return
        run.state = _FAILED
        tail = log_tail(self.layout.log(outcome.run_id), TAIL_LINES)
        run.message = outcome.message + (f"\n  last lines of {self.layout.log(outcome.run_id)}:\n"
                                         + "\n".join("    " + line for line in tail.splitlines()) if tail else "")
        if not t.failed:
            t.failed = f"{outcome.run_id}: {run.message}"
            self.stop_runs(t)

    def interrupt(self, count: int, seen: int) -> None:
        if seen == 0:
            self.stopping = True
            self.say("stopping: every running run saves a checkpoint (Ctrl-C again to abort them)")
            for t in self.active.values():
                self.stop_runs(t)
        else:
            self.pool.interrupt()

    # -- evaluations and pruning -----------------------------------------------------------
    def _run_evaluations(self, run: _Run) -> RunEvaluations:
        """The run's evaluations so far (``eval.csv`` read again only when its size changed)."""
        path = self.layout.run_dir(run.spec.id) / "eval.csv"
        try:
            size = path.stat().st_size
        except OSError:
            size = -1
        if size != run.size:
            run.size = size
            run.evaluations = read_evaluations(self.layout.run_dir(run.spec.id))
        task = next(x for x in self.tuning.tasks if x.label == run.spec.task_label)
        return RunEvaluations(run.evaluations, run.spec.total_steps, run.state in _ENDED, task.repeating,
                              run.spec.config.eval_episodes)

    def _evaluations(self, t: _Trial) -> list[RunEvaluations]:
        return [self._run_evaluations(run) for run in t.runs.values()]

    def settle(self, t: _Trial, runs: list[RunEvaluations]) -> None:
        """Stops each running or queued run of the trial whose value is settled (see the module docstring)."""
        for (run_id, run), evaluations in zip(t.runs.items(), runs):
            if run.settling or run.state not in (_QUEUED, _ACTIVE) or not self.tuning.objective.settled(evaluations):
                continue
            run.settling = True
            value = self.tuning.objective.run_value(evaluations)
            self.say(f"{run_id}: its value is settled ({self.tuning.objective.name} {value:.6g}); "
                     "it saves a checkpoint and stops")
            if run.state == _ACTIVE:
                self._request_stop(run_id)
            else:
                run.state = _SETTLED
                self.queue = deque(r for r in self.queue if r != run_id)

    def look(self, t: _Trial) -> None:
        """Reports the trial's new evaluation steps; starts pruning it when the pruner says so."""
        if t.failed or t.prune_step is not None or not t.runs:
            return
        runs = self._evaluations(t)
        steps = {e.step for r in runs for e in r.evaluations}
        # At the budget a trial is as good as finished: stopping it there would save nothing.
        budget = max(run.spec.total_steps for run in t.runs.values())
        finished = all(run.state in _ENDED for run in t.runs.values())
        # Ended early: settled, or stopped by stop_when_solved (solved.json); not a run whose last evaluation lies
        # below its budget only because the budget is no multiple of eval_every.
        if finished and any(run.state == _SETTLED or (self.layout.run_dir(run_id) / SOLVED).is_file()
                            for run_id, run in t.runs.items()):
            # The values its runs that ended early (settled, or stopped by stop_when_solved) would have reported up
            # to the budget (value_at gives them): pruners compare later trials with earlier ones at each step, and
            # leave out trials without a value there.
            steps |= {k for run in t.runs.values() if run.spec.config.eval_every
                      for k in range(run.spec.config.eval_every, budget + 1, run.spec.config.eval_every)}
        steps = sorted(steps - t.reported)
        objective = self.tuning.objective
        for step in steps:
            value = objective.value_at(runs, step)
            if value is None:
                if finished:
                    continue  # a step before a run's first evaluation (rollouts that end past eval_every)
                break
            t.reported.add(step)
            if self.search.report(t.trial, step, value) and not finished and step < budget:
                t.prune_step = step
                self.say(f"trial {t.number} pruned at step {step}: {value:.6g} is behind the other trials there; "
                         "its runs save a checkpoint and stop")
                self.stop_runs(t)
                return
        self.settle(t, runs)
        if time.monotonic() - t.beat >= OWNER_BEAT:
            self.search.own(t.trial, self.session)
            t.beat = time.monotonic()

    def finish(self) -> None:
        """Tells the storage about every trial whose runs have all ended."""
        for number in [n for n, t in self.active.items() if not any(r.state in (_QUEUED, _ACTIVE) for r in t.runs.values())]:
            t = self.active[number]
            if not t.failed and t.prune_step is None and t.runs and all(r.state in _ENDED for r in t.runs.values()):
                self.look(t)  # the last evaluations, written as the runs ended
            try:
                self._tell(t)
            finally:
                t.claim.close()
                del self.active[number]
            # A failed trial does not count: the next fill decides afresh whether more trials are wanted.
            self.more, self._next_fill = True, 0.0

    def _tell(self, t: _Trial) -> None:
        if t.failed:
            self.search.fail(t.trial, t.failed)
            self.result.failed[t.number] = t.failed
            self.failed_in_a_row += 1
            self.say(f"trial {t.number} FAILED: {t.failed}")
            if self.failed_in_a_row >= MAX_FAILED_IN_A_ROW:
                self.result.gave_up = (f"{self.failed_in_a_row} trials failed in a row; the last: {t.failed.splitlines()[0]}")
            return
        if t.prune_step is not None:
            self.search.prune(t.trial, t.prune_step)
            self.result.pruned.append(t.number)
            self.failed_in_a_row = 0
            return
        if all(r.state in _ENDED for r in t.runs.values()):
            value = trial_value(self.tuning.objective, self._evaluations(t))
            if value is None:
                t.failed = "its runs wrote no evaluation (eval.csv)"
                self._tell(t)
                return
            self.search.complete(t.trial, value)
            self.result.complete.append(t.number)
            self.failed_in_a_row = 0
            best = self.search.study.best_trial
            self.say(f"trial {t.number} complete: {value:.6g} (best: trial {best.number}, {best.value:.6g})")
            return
        self.search.release(t.trial)  # stopped by Ctrl-C: the next driver resumes it
        self.result.left.append(t.number)

    def run(self, interrupts: InterruptCounter) -> None:
        seen = 0
        last_look = 0.0
        while True:
            if interrupts.count > seen:
                self.interrupt(interrupts.count, seen)
                seen = interrupts.count
            self.fill()
            self.submit()
            if self.jobs:
                for outcome in self.pool.wait(POLL):
                    self.on_outcome(outcome)
            elif self.active or self.more:
                time.sleep(POLL)  # nothing training: the backends' wait would return at once
            now = time.monotonic()
            if now - last_look >= LOOK_EVERY:
                for t in list(self.active.values()):
                    self.look(t)
                last_look = now
            self.finish()
            if not self.active and (self.stopping or self.result.gave_up or not self.more):
                break
        self.result.interrupted = seen > 0

    def close(self) -> None:
        """Leaves every trial still held unowned (resumable) and releases its claim."""
        for t in self.active.values():
            with contextlib.suppress(Exception):  # the storage may be what failed
                self.search.release(t.trial)
            self.result.left.append(t.number)
            t.claim.close()
        self.active.clear()


def run_tuning(tuning: Tuning, *, backend: str = "local", workers: int | None = None, address: str | None = None,
               gpus_per_run: float | None = None, cpus: tuple[int, ...] | None = None, stream=None) -> TuneResult:
    """Runs the search of ``tuning`` until ``trials`` trials are finished (see the module docstring).

    Args:
        tuning: A :class:`~rmdsl.tune.tuning_file.Tuning`.
        backend: ``local`` (worker processes) or ``ray``.
        workers: Runs at once (default: the number of cores); also the CPUs of a local Ray instance.
        address: A Ray cluster's address, or ``auto``; ``None`` starts a local instance.
        gpus_per_run: GPUs per Ray task.
        cpus: Pin the local workers to these CPUs (:mod:`rmdsl.sweep.cpus`).
        stream: Where progress lines go (default: stderr).

    Raises:
        RmdslError: The storage cannot be opened or holds another search of this name, the search directory
            holds other files, a trial's existing run does not match the file, a bad backend setting.
    """
    t0 = time.perf_counter()
    stream = stream or sys.stderr
    _check_out(tuning)
    search = open_search(tuning)
    layout = tuning.layout
    layout.meta.mkdir(parents=True, exist_ok=True)
    write_text(layout.tuning_copy, tuning.text)
    workers = workers or os.cpu_count() or 1
    pool = make_backend(backend, workers=workers, address=address, gpus_per_run=gpus_per_run, retries=tuning.retries,
                        cpus=cpus)
    driver = _Driver(tuning, search, pool, workers, backend, stream)
    done = sum(t.state in ("complete", "pruned") for t in search.trials())
    driver.say(f"search {tuning.name!r} in {tuning.out}: {done} of {tuning.trials} trials finished; "
               f"objective {tuning.objective.name} ({tuning.objective.direction}), pruner {tuning.pruner.name}, "
               f"sampler {tuning.sampler.name}; backend {backend}, {workers} worker{'s' if workers != 1 else ''}")
    with InterruptCounter() as interrupts:
        try:
            driver.run(interrupts)
        finally:
            try:
                pool.close()
            finally:
                driver.close()
    result = driver.result
    result.finished = sum(t.state in ("complete", "pruned") for t in search.trials())
    result.seconds = time.perf_counter() - t0
    return result
