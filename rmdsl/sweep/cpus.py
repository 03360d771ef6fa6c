"""Pinning local sweep workers to CPUs (``rmc sweep --cpus``).

A JAX (SBX) learner left to itself spreads each update over every core it
may use (XLA's thread pool), even when another run of the same sweep needs
that core: two such runs on two cores then pay for hand-offs between
threads. ``benchmarks/sbx_time_breakdown.py`` measured an SBX learner pinned
to one core spending 5–16% less CPU time per step than an unpinned one. So a
local sweep can pin each worker process to one CPU of a list; the runs'
threads (torch's, XLA's) inherit it.

Semantics: ``--cpus 0,2-3`` names CPUs 0, 2 and 3, each of which must be one
this process may run on (``os.sched_getaffinity``). Worker ``i`` gets the
CPU that the fewest live workers hold (the first such in the list), so
``--workers`` at most the number of CPUs gives each worker its own, and more
workers share them round-robin. A worker that dies frees its CPU for the
next one. Where the OS cannot pin (no ``sched_setaffinity``, e.g. macOS),
``--cpus`` is an error, not silently ignored.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Iterable

from rmdsl.errors import RmdslError

__all__ = ["allowed_cpus", "least_used", "parse_cpus", "pin"]


def allowed_cpus() -> frozenset[int]:
    """The CPUs this process may run on.

    Raises:
        RmdslError: The OS cannot pin processes to CPUs.
    """
    if not hasattr(os, "sched_getaffinity"):
        raise RmdslError("--cpus needs an OS that can pin processes to CPUs (Linux); leave it out here")
    return frozenset(os.sched_getaffinity(0))


def parse_cpus(text: str, allowed: Iterable[int] | None = None) -> tuple[int, ...]:
    """The CPUs of a list such as ``0,2-3``, in the order given, without repeats.

    Args:
        text: Comma-separated CPU numbers and inclusive ranges ``a-b``.
        allowed: The CPUs that may be named (default: :func:`allowed_cpus`).

    Raises:
        RmdslError: Not such a list, an empty or reversed range, or a CPU
            outside ``allowed`` (the message lists the allowed ones).
    """
    allowed = allowed_cpus() if allowed is None else frozenset(allowed)
    shown_allowed = ",".join(map(str, sorted(allowed)))
    cpus: list[int] = []
    for item in text.split(","):
        item = item.strip()
        low, sep, high = item.partition("-")
        try:
            first, last = (int(low), int(high)) if sep else (int(item), int(item))
        except ValueError:
            raise RmdslError(f"--cpus {text!r}: {item!r} is not a CPU number or a range a-b "
                             f"(write e.g. --cpus 0,1 or --cpus 0-3)") from None
        if first < 0 or last < first:
            raise RmdslError(f"--cpus {text!r}: {item!r} is not a range of CPUs (write low-high, low <= high)")
        for cpu in range(first, last + 1):
            if cpu not in allowed:
                raise RmdslError(f"--cpus {text!r}: CPU {cpu} is not one this process may use ({shown_allowed})")
            if cpu not in cpus:
                cpus.append(cpu)
    return tuple(cpus)


def least_used(cpus: tuple[int, ...], held: Iterable[int]) -> int:
    """The CPU of ``cpus`` that the fewest of ``held`` (the live workers' CPUs) hold; the first on ties."""
    counts = Counter(held)
    return min(cpus, key=lambda cpu: (counts[cpu], cpus.index(cpu)))


def pin(pid: int, cpu: int) -> None:
    """Restricts process ``pid`` (0: this one) to ``cpu``; the threads it starts afterwards inherit it."""
    os.sched_setaffinity(pid, {cpu})
