"""Labelling functions generated from a task's proposition definitions.

A :class:`Labeller` turns environment quantities (read from ``info``, or from
the simulator where ``info`` lacks them, as at reset) into the set of true
propositions, packed as a valuation id (bit ``i`` = proposition ``i`` of the
machine). It has a scalar path for one env and a batched path for vector envs.

It evaluates the compiled task's :attr:`~rmdsl.compiler.task.Task.label_plan`
(:mod:`rmdsl.compiler.label_plan`), which says per proposition whether it is a
threshold on one quantity, a disc around a point or a general predicate: the
labeller only binds quantities to ``info`` keys. The scalar path of the
single-env wrapper runs once per environment step, so
:meth:`Labeller.info_valuation` evaluates thresholds and discs straight from
``info`` (and exposes the thresholds, bound to their keys, as
:attr:`Labeller.thresholds` for a caller that inlines them); general
predicates go through their compiled closures, as every predicate does on the
batched path.

Arithmetic follows IEEE 754 on every path, scalar and batched: ``x / 0`` is
``±inf`` and ``0 / 0`` is NaN, every comparison with NaN is false (``!=`` is
true). A predicate such as ``1 / x > 2`` therefore has a value at ``x == 0``
(true at ``+0.0``), and ``x != 0 & 1 / x > 2`` guards it (``&`` evaluates both
sides, so a division error could not be guarded). Predicates that divide are
evaluated on numpy floats to get these semantics from Python's scalar
arithmetic too, which would raise ``ZeroDivisionError`` instead. A division of
two constants by zero (``x > 1/0``) is a mistake in the task file and raises
:class:`~rmdsl.errors.RmdslError` naming the proposition at the first reset.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np

from rmdsl.compiler.label_plan import Disc, Threshold
from rmdsl.compiler.task_data import Task
from rmdsl.errors import RmdslError


class Labeller:
    """Computes valuation ids of a task's propositions.

    Args:
        task: The compiled task.
        quantity_keys: Quantity -> ``info`` key it is read from.

    Attributes:
        plan: The task's label plan, which this evaluates.
        propositions: The propositions, in machine order (bit ``i`` = ``propositions[i]``).
        quantities: The quantities they read, sorted.
        keys: ``(quantity, info key)`` for each of :attr:`quantities`.

    Raises:
        RmdslError: ``quantity_keys`` lacks a quantity the task reads.
    """

    def __init__(self, task: Task, quantity_keys: Mapping[str, str]) -> None:
        plan = task.label_plan
        self.plan = plan
        self.propositions: tuple[str, ...] = plan.propositions
        self.quantities: tuple[str, ...] = plan.quantities
        missing = [q for q in self.quantities if q not in quantity_keys]
        if missing:
            raise RmdslError(f"no info key known for quantities {missing}")
        self.keys: tuple[tuple[str, str], ...] = tuple((q, quantity_keys[q]) for q in self.quantities)
        # Evaluate the compiled closures directly: Predicate.evaluate checks
        # its arguments, which costs more than the predicate itself.
        self._fns = tuple((1 << e.index, e.predicate.fn) for e in plan.entries)
        # Predicates that divide get IEEE semantics (see the module docstring).
        self._ieee = plan.divides
        self._task_name = task.name
        # The fast scalar path: (bit, info key, op, constant), (bit, ((key, coord), ...), r*r), closures.
        key_of = dict(self.keys)
        compares, discs, others = [], [], []
        for e in plan.entries:
            bit = 1 << e.index
            if isinstance(e, Threshold):
                compares.append((bit, key_of[e.quantity], e.compare, e.constant))
            elif isinstance(e, Disc):
                discs.append((bit, tuple((key_of[q], c) for q, c in zip(e.axes, e.centre)), e.radius_squared))
            else:
                others.append((bit, e.predicate.fn))
        self._compares = tuple(compares)
        self._discs = tuple(discs)
        self._others = tuple(others)

    @property
    def thresholds(self) -> tuple[tuple[int, str, Callable[[object, object], object], float], ...]:
        """The plan's thresholds bound to ``info``: ``(bit, info key, comparison, constant)`` each.

        Proposition ``bit`` holds iff ``comparison(info[key], constant)``. For a
        caller that evaluates these itself and the rest with
        ``info_valuation(info, compares=False)``.
        """
        return self._compares

    @property
    def thresholds_only(self) -> bool:
        """Whether every proposition is a threshold (then :attr:`thresholds` give the whole valuation)."""
        return not (self._discs or self._others)

    def values(self, info: Mapping[str, object]) -> dict[str, float]:
        """The quantities from one env's ``info`` (raises ``KeyError`` when one is missing)."""
        return {q: info[k] for q, k in self.keys}

    def valuation_id(self, values: Mapping[str, float]) -> int:
        """The valuation id for one env's quantities.

        Raises:
            RmdslError: A proposition divides a constant by zero.
        """
        if self._ieee:
            return self._ieee_valuation(self._fns, values)
        vid = 0
        for bit, fn in self._fns:
            if fn(values):
                vid |= bit
        return vid

    def _ieee_valuation(self, fns, values: Mapping[str, object]) -> int:
        """``fns`` evaluated with IEEE arithmetic on numpy floats (see the module docstring)."""
        floats = {q: np.float64(v) for q, v in values.items()}
        vid = 0
        bit = 0
        try:
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                for bit, fn in fns:
                    if fn(floats):
                        vid |= bit
        except ZeroDivisionError:
            raise self._division_error(bit) from None
        return vid

    def _division_error(self, bit: int) -> RmdslError:
        name = self.propositions[bit.bit_length() - 1]
        return RmdslError(
            f"proposition {name!r} of task {self._task_name!r} divides a constant by zero; "
            f"fix its predicate in the task file"
        )

    def info_valuation(self, info: Mapping[str, object], compares: bool = True) -> int:
        """The valuation id straight from one env's ``info`` (``KeyError`` when a quantity is missing).

        Equal to ``valuation_id(values(info))``, only faster. ``compares=False``
        leaves out the ``quantity <op> constant`` predicates (for callers that
        evaluate those themselves).
        """
        vid = 0
        if compares:
            for bit, key, op, c in self._compares:
                if op(info[key], c):
                    vid |= bit
        for bit, axes, r2 in self._discs:
            total = 0.0
            for key, c in axes:
                d = info[key] - c
                total = total + d * d
            if total <= r2:
                vid |= bit
        if self._others:
            values = {q: info[k] for q, k in self.keys}
            if self._ieee:
                return vid | self._ieee_valuation(self._others, values)
            for bit, fn in self._others:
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
        bit = 0
        try:
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                for bit, fn in self._fns:
                    vids |= np.where(np.broadcast_to(fn(values), (n,)), bit, 0)
        except ZeroDivisionError:  # constants only: arrays divide by IEEE rules
            raise self._division_error(bit) from None
        return vids

    def batch_values(self, infos: Sequence[Mapping[str, object]]) -> dict[str, np.ndarray]:
        """Stacks the quantities of many ``info`` dicts."""
        return {q: np.fromiter((info[k] for info in infos), dtype=np.float64, count=len(infos)) for q, k in self.keys}

