"""Labelling functions generated from a task's proposition definitions.

A :class:`Labeller` turns environment quantities (read from ``info``, or from
the simulator where ``info`` lacks them, as at reset) into the set of true
propositions, packed as a valuation id (bit ``i`` = proposition ``i`` of the
machine). It has a scalar path for one env and a batched path for vector envs.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from rmdsl.compiler.task import Task
from rmdsl.errors import RmdslError


class Labeller:
    """Computes valuation ids of a task's propositions.

    Args:
        task: The compiled task.
        quantity_keys: Quantity -> ``info`` key it is read from.
    """

    def __init__(self, task: Task, quantity_keys: Mapping[str, str]) -> None:
        self.propositions: tuple[str, ...] = task.machine.propositions
        self.quantities: tuple[str, ...] = tuple(sorted(task.quantities))
        missing = [q for q in self.quantities if q not in quantity_keys]
        if missing:
            raise RmdslError(f"no info key known for quantities {missing}")
        self.keys: tuple[tuple[str, str], ...] = tuple((q, quantity_keys[q]) for q in self.quantities)
        # Evaluate the compiled closures directly: Predicate.evaluate checks
        # its arguments, which costs more than the predicate itself.
        self._fns = tuple((1 << i, task.predicates[p]._fn) for i, p in enumerate(self.propositions))
        self._weights = 1 << np.arange(len(self.propositions), dtype=np.int64)

    def values(self, info: Mapping[str, object]) -> dict[str, float]:
        """The quantities from one env's ``info`` (raises ``KeyError`` when one is missing)."""
        return {q: info[k] for q, k in self.keys}

    def valuation_id(self, values: Mapping[str, float]) -> int:
        """The valuation id for one env's quantities."""
        vid = 0
        for bit, fn in self._fns:
            if fn(values):
                vid |= bit
        return vid

    def labels(self, vid: int) -> tuple[str, ...]:
        """The true propositions of a valuation id, in machine order."""
        return tuple(p for i, p in enumerate(self.propositions) if vid >> i & 1)

    def valuation_ids(self, values: Mapping[str, np.ndarray]) -> np.ndarray:
        """Valuation ids for a batch: ``values[q]`` are arrays of one length."""
        n = len(next(iter(values.values()))) if values else 1
        vids = np.zeros(n, dtype=np.int64)
        for bit, fn in self._fns:
            vids |= np.where(np.broadcast_to(fn(values), (n,)), bit, 0)
        return vids

    def batch_values(self, infos: Sequence[Mapping[str, object]]) -> dict[str, np.ndarray]:
        """Stacks the quantities of many ``info`` dicts."""
        return {q: np.fromiter((info[k] for info in infos), dtype=np.float64, count=len(infos)) for q, k in self.keys}
