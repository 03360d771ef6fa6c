"""The Ray backend: each run is a Ray task, on an existing cluster or a local Ray instance.

``--address ADDR`` (or ``auto``) connects to a running cluster; without it
the sweep starts a local instance on 127.0.0.1 with ``--workers`` CPUs and
no dashboard, and shuts it down at the end. When Ray is already initialised
in this process (a library user, a test), that instance is used and left
running.

Each run asks Ray for ``max(1, torch_threads)`` CPUs and, with
``--gpus-per-run G`` or a run whose ``device`` is ``cuda`` (or JAX's
``gpu``), for GPUs (G, or 1). The task body is :func:`rmdsl.sweep.worker.execute`, as in the local
backend.

**Storage.** Run directories are written in place, on a path that every
node sees at the same name: a shared filesystem (NFS, Lustre, a cloud
file store mounted on every node), which is the sweep directory itself.
There is no copying to Ray's object store and back: a checkpoint written
by one node is where the next attempt, on any node, resumes it from.

**Lost workers.** A task whose worker process or node dies is retried by
Ray (``max_retries``: the study's ``retries``); the retry's
:func:`~rmdsl.sweep.worker.execute` finds the run's last checkpoint and
resumes from it. A failure *inside* the run (an exception) comes back as an
outcome and is retried by the sweep, like in the local backend.
"""

from __future__ import annotations

import socket

from rmdsl.errors import RmdslError
from rmdsl.sweep.worker import INTERRUPTED, Job, Outcome, execute

#: Outcome status of a task that Ray gave up on (its retries spent): failed, not retried again.
LOST = "lost"


def task_resources(config: dict, gpus_per_run: float | None) -> dict:
    """The Ray resources of a run (its ``TrainConfig.to_dict()``): CPUs (its torch threads) and GPUs.

    Args:
        config: The run's settings.
        gpus_per_run: ``--gpus-per-run``; ``None``: 1 for a run on ``cuda`` (or JAX's ``gpu``), else 0.
    """
    threads = int(config.get("torch_threads") or 1)
    if gpus_per_run is not None:
        gpus = gpus_per_run
    else:
        gpus = 1 if str(config.get("device", "cpu")).startswith(("cuda", "gpu")) else 0
    return {"num_cpus": max(1, threads), "num_gpus": gpus}


def require_ray() -> None:
    """Imports Ray.

    Raises:
        ModuleNotFoundError: Without the ``ray`` extra (the CLI turns it into the pip command).
    """
    import ray  # noqa: F401


#: Seconds to wait for a cluster's address to answer before giving up.
CONNECT_TIMEOUT_S = 10.0


def check_reachable(address: str, timeout: float = CONNECT_TIMEOUT_S) -> None:
    """Fails fast when nothing answers at a ``host:port`` (or ``ray://host:port``) cluster address.

    Ray retries a dead address without end (590 s and counting for
    ``127.0.0.1:1``) and its message points at ``RAY_ADDRESS``; a TCP
    connection with a bounded timeout settles it first. ``auto`` is left to
    Ray, which looks for a cluster on this node and says when there is none.

    Raises:
        RmdslError: Naming ``--address`` and why nothing answered.
    """
    import socket

    if address == "auto":
        return
    target = address.split("://", 1)[1] if "://" in address else address
    host, sep, port_text = target.rpartition(":")
    if not sep or not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise RmdslError(f"--address {address!r}: give host:port (the head's GCS address, e.g. 127.0.0.1:6379) or auto")
    try:
        with socket.create_connection((host.strip("[]"), int(port_text)), timeout=timeout):
            pass
    except OSError as exc:
        why = "timed out" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc))
        raise RmdslError(f"--address {address}: nothing answers there ({why}, waited up to {timeout:g} s); "
                         "start the cluster with ray start --head, or give the head's address") from None


class RayPool:
    """Runs jobs as Ray tasks.

    Args:
        address: A cluster's address (``auto``: the one this node belongs
            to), or ``None`` to start a local instance.
        num_cpus: CPUs of a local instance.
        gpus_per_run: GPUs per run (``None``: 1 for runs on ``cuda``/``gpu``, else 0).
        retries: Ray's retries of a task whose worker died.
    """

    name = "ray"

    def __init__(self, address: str | None, num_cpus: int, gpus_per_run: float | None, retries: int) -> None:
        import ray

        self._ray = ray
        self._owned = False
        if not ray.is_initialized():
            if address is None:
                # "local" forces a new instance even when RAY_ADDRESS names a cluster.
                ray.init(address="local", num_cpus=num_cpus, include_dashboard=False,
                         _node_ip_address="127.0.0.1", log_to_driver=False)
            else:
                check_reachable(address)
                try:
                    ray.init(address=address, log_to_driver=False)
                except (ConnectionError, ValueError, RuntimeError) as exc:  # what Ray raises for a bad or dead address
                    raise RmdslError(f"cannot connect to the Ray cluster at {address!r}: {exc}") from None
            self._owned = True
        self._remote = ray.remote(execute)
        self.gpus_per_run = gpus_per_run
        self.retries = retries
        self._refs: dict[object, Job] = {}

    def free(self) -> int:
        # Every job is submitted at once: Ray queues them by their resources.
        return 1 << 30

    def busy(self) -> int:
        return len(self._refs)

    def submit(self, job: Job) -> None:
        ref = self._remote.options(
            **task_resources(job.config, self.gpus_per_run), max_retries=self.retries, retry_exceptions=False, name=job.run_id,
        ).remote(job)
        self._refs[ref] = job

    def wait(self, timeout: float) -> list[Outcome]:
        if not self._refs:
            return []
        ready, _ = self._ray.wait(list(self._refs), num_returns=len(self._refs), timeout=timeout)
        out = []
        for ref in ready:
            job = self._refs.pop(ref)
            try:
                out.append(self._ray.get(ref))
            except self._ray.exceptions.TaskCancelledError:
                out.append(Outcome(job.run_id, INTERRUPTED, message="cancelled"))
            except self._ray.exceptions.RayError as exc:
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                why = f"Ray gave up on the task after {self.retries} retries: {type(exc).__name__}: {first}"
                out.append(Outcome(job.run_id, LOST, message=why, host=socket.gethostname()))
        return out

    def interrupt(self) -> None:
        """A second request to stop: cancels the running tasks (a KeyboardInterrupt in each)."""
        for ref in list(self._refs):
            self._ray.cancel(ref, force=False)

    def close(self) -> None:
        if self._owned and self._ray.is_initialized():
            self._ray.shutdown()
        self._owned = False
