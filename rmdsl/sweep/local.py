"""The local backend: a pool of worker processes on this machine, one run at a time each.

Workers are started with the ``spawn`` method (a fresh interpreter: forking
a process that has imported torch can deadlock on its thread pools) and
live for the whole sweep, so each pays torch's import once, not once per
run. Each trains with one torch thread (``OMP_NUM_THREADS=1`` and the run's
``torch_threads``), so ``--workers N`` uses N cores; with ``cpus`` (``rmc sweep
--cpus``, :mod:`rmdsl.sweep.cpus`) each worker is also pinned to one of them.

A job goes to a worker over its own pipe and the :class:`Outcome` comes
back the same way. A worker that dies (killed, out of memory, a segfault)
is noticed through its process sentinel: its run gets a ``crash`` outcome
(the sweep retries it; the retry resumes from the run's checkpoint) and a
fresh worker takes the next job.

Ctrl-C: workers run in their own process group, so a terminal's Ctrl-C
reaches only the sweep, which asks runs to stop through its stop file (see
:mod:`rmdsl.sweep.worker`): each run then gets exactly one SIGINT, the one
``rmc train`` answers with a checkpoint. :meth:`LocalPool.interrupt` (a
second Ctrl-C) sends a second SIGINT, which makes training abort at once.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
from dataclasses import dataclass
from multiprocessing.connection import wait

from rmdsl.sweep.cpus import least_used, pin
from rmdsl.sweep.worker import CRASH, Job, Outcome, execute

#: Environment of the worker processes: one thread per BLAS/OpenMP pool.
WORKER_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


def worker_main(conn, cpu: int | None = None) -> None:
    """A worker process: runs the jobs it receives until told to stop (``None``) or the sweep is gone."""
    if cpu is not None:
        pin(0, cpu)  # before torch or JAX start their threads, which inherit it
    if hasattr(os, "setpgrp"):
        os.setpgrp()  # the terminal's Ctrl-C is for the sweep, which forwards one request per run
    os.environ.update(WORKER_ENV)
    # A stray SIGINT between jobs is dropped; during training rmc train's own handler replaces this one.
    signal.signal(signal.SIGINT, lambda signum, frame: None)
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        outcome = execute(job)
        try:
            conn.send(outcome)
        except OSError:
            return


@dataclass
class _Worker:
    process: multiprocessing.process.BaseProcess
    conn: object
    job: Job | None = None
    cpu: int | None = None


def _death(code: int | None) -> str:
    if code is not None and code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        return f"the worker process was killed ({name})"
    return f"the worker process exited with code {code}"


class LocalPool:
    """Up to ``workers`` worker processes (started when the first jobs come).

    Args:
        workers: The most runs at once.
        cpus: CPUs to pin the workers to, one each (shared round-robin when
            there are more workers; :func:`rmdsl.sweep.cpus.least_used`);
            ``None``: not pinned.
    """

    name = "local"

    def __init__(self, workers: int, cpus: tuple[int, ...] | None = None) -> None:
        self.workers = workers
        self.cpus = tuple(cpus) if cpus else None
        self._ctx = multiprocessing.get_context("spawn")
        self._pool: list[_Worker] = []

    def free(self) -> int:
        """How many more jobs can start now."""
        return self.workers - self.busy()

    def busy(self) -> int:
        return sum(w.job is not None for w in self._pool)

    def pids(self) -> dict[str, int]:
        """Run id -> pid of the worker running it."""
        return {w.job.run_id: w.process.pid for w in self._pool if w.job is not None}

    def worker_cpus(self) -> dict[int, int | None]:
        """Pid -> CPU of every live worker (``None`` where not pinned)."""
        return {w.process.pid: w.cpu for w in self._pool if w.process.is_alive()}

    def submit(self, job: Job) -> None:
        """Starts ``job`` on an idle worker (a new one if all are busy and there is room)."""
        idle = next((w for w in self._pool if w.job is None and w.process.is_alive()), None)
        if idle is None:
            if len(self._pool) >= self.workers:
                raise RuntimeError("no free worker")  # the driver asks free() first
            parent, child = self._ctx.Pipe()
            cpu = None if self.cpus is None else least_used(self.cpus, (w.cpu for w in self._pool))
            process = self._ctx.Process(target=worker_main, args=(child, cpu), name="rmc-sweep-worker", daemon=True)
            process.start()
            if cpu is not None:
                pin(process.pid, cpu)  # at once, as well as in the worker: pinned before it does anything
            child.close()
            idle = _Worker(process, parent, cpu=cpu)
            self._pool.append(idle)
        idle.conn.send(job)
        idle.job = job

    def wait(self, timeout: float) -> list[Outcome]:
        """The outcomes of jobs that ended within ``timeout`` seconds (possibly none)."""
        objects = [w.conn for w in self._pool if w.job is not None] + [w.process.sentinel for w in self._pool]
        if not objects:
            return []
        ready = wait(objects, timeout)
        out: list[Outcome] = []
        for worker in list(self._pool):
            if worker.job is not None and worker.conn in ready:
                try:
                    outcome = worker.conn.recv()
                except (EOFError, OSError):
                    continue  # it died while answering; the sentinel reports it below
                worker.job = None
                out.append(outcome)
        for worker in list(self._pool):
            if not worker.process.is_alive():
                worker.process.join()
                if worker.job is not None:
                    job = worker.job
                    out.append(Outcome(job.run_id, CRASH, message=_death(worker.process.exitcode), pid=worker.process.pid or 0))
                worker.conn.close()
                self._pool.remove(worker)
        return out

    def interrupt(self) -> None:
        """A second request to stop: SIGINT straight to every busy worker (training aborts, keeping a checkpoint)."""
        for w in self._pool:
            if w.job is not None and w.process.pid:
                try:
                    os.kill(w.process.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass

    def close(self, timeout: float = 30.0) -> None:
        """Stops the idle workers; terminates those still running ``timeout`` seconds from now (one deadline for all)."""
        for w in self._pool:
            try:
                w.conn.send(None)
            except OSError:
                pass
        deadline = time.monotonic() + timeout
        for w in self._pool:
            w.process.join(max(0.0, deadline - time.monotonic()))
            if w.process.is_alive():
                w.process.terminate()
                w.process.join(5)
            w.conn.close()
        self._pool.clear()
