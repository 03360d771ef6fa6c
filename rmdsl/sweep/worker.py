"""One run of a sweep, inside a worker process (a local pool's process or a Ray task).

:func:`execute` is the whole job: it sends the process's output to the
run's log, trains or resumes the run with the public
:func:`rmdsl.learners.training.train`, and returns an :class:`Outcome` instead of
raising, so a backend only moves jobs and outcomes around. Both backends
call it; it decides from the run directory itself whether to start or to
resume, so a retry (ours after a crash, Ray's after a killed worker) picks
up from the last checkpoint whatever the earlier attempt left.

A job carries its run's resolved configuration and the task text the sweep
planned with, and a new run trains that text: the task file is never read
again, so a file edited during a days-long sweep cannot give one grid two
texts. A resumed run is the stored one (its ``config.yaml`` and ``task.rm``),
which planning found to be this study's run, the planned text included
(:mod:`rmdsl.sweep.plan`); the job gives it its step budget. Either way the
run is resolved once (:class:`~rmdsl.learners.resolved_run.ResolvedRun`).

A watcher thread runs beside the training:

* every :data:`HEARTBEAT_EVERY` seconds it rewrites the run's heartbeat
  file (pid, host, attempt, time), which is how ``--status`` tells a running
  run from an interrupted one, from any shell or node;
* when the sweep asks runs to stop (its ``stop`` file names this sweep's
  session), or the local sweep process that started this worker is gone, it
  raises SIGINT in its own main thread (``_thread.interrupt_main``: Ray's
  workers block the real signal) once ``rmc train``'s Ctrl-C handler is in
  place. That handler stops at the next consistent point and saves a
  checkpoint, exactly as a Ctrl-C of ``rmc train`` does. (A request that
  comes before the handler is installed waits for it; one SIGINT only, as
  a second one makes training abort.)

This module imports no torch at import time: the local pool's processes
are started with ``spawn`` and import it once, when their first job comes.
"""

from __future__ import annotations

import _thread
import contextlib
import errno
import json
import os
import shutil
import signal
import socket
import sys
import threading
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

from rmdsl.errors import RmdslError, SourceError
from rmdsl.fileio import read_bounded

#: File-system errors a retry cannot fix: the run fails at once with a message (no traceback, no retry).
UNFIXABLE_BY_RETRY = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM})

#: Seconds between heartbeats; ``--status`` calls a run whose heartbeat is
#: older than :data:`HEARTBEAT_STALE` no longer running.
HEARTBEAT_EVERY = 2.0
HEARTBEAT_STALE = 30.0
#: How often the watcher looks for a stop request.
WATCH_EVERY = 0.2

DONE, INTERRUPTED, ERROR, CRASH, SKIPPED = "done", "interrupted", "error", "crash", "skipped"


@dataclass(frozen=True)
class Job:
    """What a worker needs to make one run (plain data: it is pickled to the worker).

    Attributes:
        run_id: ``<task>/<method>/seed<k>``.
        run_dir: The run directory (absolute; on a cluster, a path every node sees).
        config: The run's resolved configuration, as ``TrainConfig.to_dict()``.
        task_source: The text of the run's task as the sweep planned it
            (a new run trains this text, never the task file read again).
        log: The log file (appended).
        heartbeat: The heartbeat file.
        stop_file: The sweep's stop-request file.
        session: The sweep's session token (a stop request names it).
        attempt: 1 for the first try of this sweep, 2 for the first retry, ...
        watch_parent: Stop when the process that started this one exits
            (local pool workers; Ray ends its own tasks with the job).
    """

    run_id: str
    run_dir: str
    config: dict
    task_source: str
    log: str
    heartbeat: str
    stop_file: str
    session: str
    attempt: int = 1
    watch_parent: bool = False


@dataclass(frozen=True)
class Outcome:
    """How a job ended.

    Attributes:
        run_id: The run.
        status: ``done``; ``interrupted`` (checkpointed on request);
            ``error`` (a user mistake ``rmc train`` refuses, e.g. a run
            that does not fit in memory or a checkpoint it cannot resume:
            retrying cannot help); ``crash`` (any
            other failure: retried); ``skipped`` (a stop request came first).
        steps: The run's step count at the end.
        message: What went wrong (``error``, ``crash``).
        seconds: Time spent in :func:`rmdsl.learners.training.train` (building and training).
        pid: The worker process.
        host: Its host.
    """

    run_id: str
    status: str
    steps: int = 0
    message: str = ""
    seconds: float = 0.0
    pid: int = 0
    host: str = ""


def stop_requested(stop_file: str | Path, session: str) -> bool:
    """Whether the sweep of ``session`` asked its runs to stop."""
    try:
        return read_bounded(stop_file, 4096)[0].decode("utf-8").strip() == session
    except (OSError, ValueError):  # NotRegularFileError is an OSError
        return False


def write_json(path: str | Path, data: dict) -> None:
    """Writes a small JSON file atomically (readers never see half of it)."""
    from rmdsl.fileio import write_text

    write_text(path, json.dumps(data, sort_keys=True) + "\n")


#: The largest heartbeat or sweep state read (a sweep of thousands of runs writes a few hundred KiB).
MAX_JSON_BYTES = 64 << 20


def read_json(path: str | Path) -> dict | None:
    """A small JSON file, or ``None`` when it is missing or unreadable."""
    try:
        data, _ = read_bounded(path, MAX_JSON_BYTES)  # a heartbeat or state file linked to /dev/zero is refused
        if len(data) > MAX_JSON_BYTES:
            return None
        data = json.loads(data)
    except (OSError, ValueError):  # NotRegularFileError is an OSError
        return None
    return data if isinstance(data, dict) else None


class _Watcher(threading.Thread):
    """Heartbeats, and turns a stop request into one SIGINT (see the module docstring)."""

    def __init__(self, job: Job, handler_before) -> None:
        super().__init__(name=f"rmc-sweep-watch-{job.run_id}", daemon=True)
        self.job = job
        self.before = handler_before
        self.parent = os.getppid()
        self.started_at = time.time()
        self.finished = threading.Event()
        # Outside the main thread rmc train installs no Ctrl-C handler and a SIGINT would hit another
        # thread's work: such a run cannot be stopped early, only finish.
        self.delivered = threading.current_thread() is not threading.main_thread()

    def beat(self, **extra) -> None:
        data = {
            "run": self.job.run_id,
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "attempt": self.job.attempt,
            "session": self.job.session,
            "started": self.started_at,
            "updated": time.time(),
            **extra,
        }
        try:
            write_json(self.job.heartbeat, data)
        except RmdslError:  # a full disk must not kill the run; --status just sees it stale
            pass

    def wants_stop(self) -> bool:
        if self.job.watch_parent and os.getppid() != self.parent:
            return True  # the sweep is gone: checkpoint rather than train on unwatched
        return stop_requested(self.job.stop_file, self.job.session)

    def run(self) -> None:
        last = 0.0
        while not self.finished.wait(WATCH_EVERY):
            now = time.time()
            if now - last >= HEARTBEAT_EVERY:
                self.beat()
                last = now
            # Only once training's own handler is installed: it turns SIGINT into "stop at the next
            # consistent point and checkpoint". Before that, the request waits.
            if not self.delivered and signal.getsignal(signal.SIGINT) is not self.before and self.wants_stop():
                self.delivered = True
                # As if SIGINT arrived in the main thread, without a real signal: Ray's workers block
                # SIGINT, so os.kill would leave it pending there for ever.
                _thread.interrupt_main(signal.SIGINT)


@contextlib.contextmanager
def _output_to(path: Path):
    """Sends this process's stdout and stderr (file descriptors 1 and 2, so C libraries too) to ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    sys.stdout.flush()
    sys.stderr.flush()
    saved = (os.dup(1), os.dup(2))
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o666)
    try:
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for f in (fd, *saved):
            os.close(f)


def prepare(run_dir: Path) -> bool:
    """Whether to resume the run in ``run_dir`` (else it starts afresh there).

    A run that was stopped before its first checkpoint cannot be resumed;
    its folder (settings, a few log rows, nothing learned) is removed so the
    run starts again from step 0. Only a folder that is a run (it has
    ``config.yaml``) without any checkpoint or final model is removed.
    """
    from rmdsl.runs.run_dir import CONFIG, FINAL_MODEL, RunDir

    run = RunDir(run_dir)
    if not (run_dir / CONFIG).is_file():
        return False
    if run.checkpoint_dirs():
        return True
    if (run_dir / FINAL_MODEL).exists():
        return True  # let resume say what is wrong with a final model that has no checkpoint
    print(f"rmc sweep: {run_dir} has no checkpoint yet; starting it again from step 0", file=sys.stderr)
    shutil.rmtree(run_dir)
    return False


def _no_op(signum, frame) -> None:
    """A SIGINT handler that drops the signal (see :func:`execute`)."""


def execute(job: Job) -> Outcome:
    """Trains or resumes one run; never raises for a failed run (see :class:`Outcome`)."""
    host, pid = socket.gethostname(), os.getpid()
    if stop_requested(job.stop_file, job.session):
        return Outcome(job.run_id, SKIPPED, pid=pid, host=host)
    # For the job, SIGINT outside training does nothing: a stop request that races with the end of
    # training (the handler restored just before the watcher raises it) must not land in Ray's default
    # handler as a KeyboardInterrupt at a random point. Restored after the watcher has stopped.
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, _no_op) if in_main else None
    watcher = _Watcher(job, signal.getsignal(signal.SIGINT))
    run_dir = Path(job.run_dir)
    with _output_to(Path(job.log)):
        stamp = time.strftime("%Y-%m-%d %H:%M:%S")
        print(f"\n=== rmc sweep: {job.run_id}, attempt {job.attempt}, pid {pid} on {host}, {stamp} ===", flush=True)
        watcher.beat()
        watcher.start()
        t0 = time.perf_counter()
        steps = 0
        try:
            from rmdsl.learners.resolved_run import ResolvedRun
            from rmdsl.learners.training import train
            from rmdsl.runs.config import make_config
            from rmdsl.runs.stored import RESUMABLE_KEYS

            t0 = time.perf_counter()  # a worker's first job imports torch: worker start-up, not training
            resume = prepare(run_dir)
            if resume:  # the stored run, checked against the study when the sweep was planned
                run = ResolvedRun.stored(run_dir, **{k: job.config[k] for k in RESUMABLE_KEYS})
            else:
                run = ResolvedRun.resolve(make_config(job.config), task=job.task_source)
            result = train(run, run_dir, resume=resume)
            steps = result.steps
            status = INTERRUPTED if result.interrupted else DONE
            message = ""
            print(f"rmc sweep: {status} at step {steps} ({result.episodes} episodes)", file=sys.stderr)
        except KeyboardInterrupt:  # a SIGINT before training's handler was there, or a second one
            status, message = INTERRUPTED, "interrupted"
            print("rmc sweep: interrupted", file=sys.stderr)
        except RmdslError as exc:
            status = ERROR
            message = exc.render() if isinstance(exc, SourceError) else str(exc)
            print(f"rmc sweep: error: {message}", file=sys.stderr)
        except OSError as exc:
            if exc.errno not in UNFIXABLE_BY_RETRY:
                traceback.print_exc()
                status, message = CRASH, f"{type(exc).__name__}: {exc}"
            else:  # a full disk, a read-only file system, no permission: the user must act; a retry only repeats it
                status = ERROR
                where = f" ({exc.filename})" if exc.filename else ""
                message = f"{exc.strerror or exc}{where}: free space or fix the folder's permissions, then run the sweep again"
                print(f"rmc sweep: error: {message}", file=sys.stderr)
        except Exception as exc:  # noqa: BLE001 - any failure of a run is reported, the sweep goes on
            traceback.print_exc()
            status, message = CRASH, f"{type(exc).__name__}: {exc}"
        finally:
            seconds = time.perf_counter() - t0
            watcher.finished.set()
            watcher.join()
            if in_main:
                signal.signal(signal.SIGINT, previous)
    watcher.beat(ended=time.time(), outcome=status)
    return Outcome(job.run_id, status, steps, message, seconds, pid, host)


def log_tail(path: str | Path, lines: int = 15, max_bytes: int = 16_384) -> str:
    """The last ``lines`` lines of a log (reading at most ``max_bytes`` from its end)."""
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - max_bytes))
            data = f.read()
    except OSError:
        return ""
    text = data.decode("utf-8", errors="replace")
    return "\n".join(text.rstrip("\n").split("\n")[-lines:])
