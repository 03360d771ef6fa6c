"""The flags that say where runs are made (``rmc sweep``, ``rmc tune``), defined and checked once for both.

``--backend local|ray``, ``--workers N``, ``--address ADDR`` and
``--gpus-per-run G`` (Ray only), ``--cpus LIST`` (local only:
:mod:`rmdsl.sweep.cpus`). Each value is checked at the boundary, before
anything is written; a flag given to the backend it does not apply to is an
error, not silently ignored.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

from rmdsl.cli.argtypes import nonempty
from rmdsl.errors import RmdslError

__all__ = ["Backend", "add_backend_flags", "backend_from", "int_flag", "require_backend"]


@dataclass(frozen=True)
class Backend:
    """Where runs are made, as the flags said.

    Attributes:
        name: ``local`` or ``ray``.
        workers: Runs at once (``None``: the number of cores).
        address: The Ray cluster (``None``: a local instance).
        gpus_per_run: GPUs per Ray task (``None``: by the run's device).
        cpus: CPUs to pin local workers to (``None``: not pinned).
    """

    name: str = "local"
    workers: int | None = None
    address: str | None = None
    gpus_per_run: float | None = None
    cpus: tuple[int, ...] | None = None

    def kwargs(self) -> dict:
        """The keyword arguments of :func:`rmdsl.sweep.runner.run_sweep` and the tuner's drivers."""
        return {"backend": self.name, "workers": self.workers, "address": self.address,
                "gpus_per_run": self.gpus_per_run, "cpus": self.cpus}


def add_backend_flags(p: argparse.ArgumentParser, runs: str = "runs at once") -> None:
    """Adds the backend flags to ``p``; ``runs`` says what ``--workers`` counts."""
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local worker processes (default) or Ray tasks (pip install \"rmdsl[ray]\")")
    p.add_argument("--workers", help=f"{runs}: local worker processes, or CPUs of a local Ray instance "
                                     "(default: the number of cores)")
    p.add_argument("--address", type=nonempty, metavar="ADDR",
                   help="with --backend ray: the cluster to use (auto: the one this node is in); "
                        "default: start a local Ray instance")
    p.add_argument("--gpus-per-run", metavar="G", help="with --backend ray: GPUs per run (default: 1 for runs "
                                                        "with device cuda, else 0)")
    p.add_argument("--cpus", type=nonempty, metavar="LIST",
                   help="pin each local worker to one of these CPUs, e.g. 0,1 or 0-3 (SBX/JAX runs otherwise "
                        "spread over every core; see rmdsl.sweep.cpus)")


def int_flag(text: str | None, flag: str, low: int, high: int) -> int | None:
    """The integer value of ``flag`` (``None`` when not given), in ``[low, high]`` by the config's rules."""
    from rmdsl.runs.rules import Rule, check_value

    if text is None:
        return None
    return check_value(text, Rule("int", low=low, high=high), flag)


def backend_from(args: argparse.Namespace) -> Backend:
    """The checked :class:`Backend` of parsed flags.

    Raises:
        RmdslError: A value out of range, or a flag for the other backend.
    """
    from rmdsl.runs.rules import Rule, check_value

    workers = int_flag(args.workers, "--workers", 1, 4096)
    gpus = None
    if args.gpus_per_run is not None:
        gpus = check_value(args.gpus_per_run, Rule("float", low=0.0, high=1024.0), "--gpus-per-run")
    if args.backend != "ray":
        given = [f for f, v in (("--address", args.address), ("--gpus-per-run", args.gpus_per_run)) if v is not None]
        if given:
            raise RmdslError(f"{', '.join(given)} appl{'ies' if len(given) == 1 else 'y'} to --backend ray only")
    cpus = None
    if args.cpus is not None:
        if args.backend != "local":
            raise RmdslError("--cpus applies to --backend local only (Ray places its own tasks)")
        from rmdsl.sweep.cpus import parse_cpus

        cpus = parse_cpus(args.cpus)
    return Backend(args.backend, workers, args.address, gpus, cpus)


def require_backend(backend: Backend) -> None:
    """Ray installed and its cluster reachable, before anything is written (a dead address is a usage mistake)."""
    if backend.name == "ray":
        from rmdsl.sweep.ray_backend import check_reachable, require_ray

        require_ray()
        if backend.address is not None:
            check_reachable(backend.address)
