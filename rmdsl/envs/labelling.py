"""Labelling functions generated from a task's proposition definitions.

A :class:`Labeller` turns environment quantities (read from ``info``, or from
the simulator where ``info`` lacks them, as at reset) into the set of true
propositions, packed as a valuation id (bit ``i`` = proposition ``i`` of the
machine). It has a scalar path for one env and a batched path for vector envs.

The scalar path of the single-env wrapper runs once per environment step, so
:meth:`Labeller.info_valuation` evaluates the common predicate shapes
(``quantity <op> constant`` and ``near(P, r)`` with a constant radius) straight
from ``info``, with the same arithmetic as the compiled predicates; other
predicates go through their compiled closures.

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

import dataclasses
import operator
from collections.abc import Mapping, Sequence

import numpy as np

from rmdsl.compiler.predicates import _COMPARE, _square_nonneg
from rmdsl.compiler.task import Task
from rmdsl.errors import RmdslError
from rmdsl.syntax import ast

# a <op> b  ==  b <mirror(op)> a, also for NaN (every comparison is then False, != True).
_MIRROR = {
    operator.lt: operator.gt,
    operator.le: operator.ge,
    operator.gt: operator.lt,
    operator.ge: operator.le,
    operator.eq: operator.eq,
    operator.ne: operator.ne,
}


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
        # Predicates that divide get IEEE semantics (see the module docstring).
        self._ieee = any(_divides(task, task.predicates[p].expr) for p in self.propositions)
        self._task_name = task.name
        self._weights = 1 << np.arange(len(self.propositions), dtype=np.int64)
        # The fast scalar path: (bit, info key, op, constant), (bit, ((key, coord), ...), r*r), closures.
        compares, discs, others = [], [], []
        key_of = dict(self.keys)
        for bit, p in ((1 << i, p) for i, p in enumerate(self.propositions)):
            shape = _simple_shape(task, task.predicates[p], key_of)
            if shape is None:
                others.append((bit, task.predicates[p]._fn))
            elif shape[0] == "compare":
                compares.append((bit, *shape[1:]))
            else:
                discs.append((bit, *shape[1:]))
        self._compares = tuple(compares)
        self._discs = tuple(discs)
        self._others = tuple(others)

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


def _divides(task: Task, node: ast.Expr, seen: frozenset[str] = frozenset()) -> bool:
    """Whether ``node`` (or a proposition it names) contains a division."""
    if isinstance(node, ast.Binary) and node.op == "/":
        return True
    if isinstance(node, ast.Name):
        if node.name in task.predicates and node.name not in seen:
            return _divides(task, task.predicates[node.name].expr, seen | {node.name})
        return False
    if not dataclasses.is_dataclass(node):
        return False
    for f in dataclasses.fields(node):
        value = getattr(node, f.name)
        for child in value if isinstance(value, tuple) else (value,):
            if isinstance(child, ast.Expr) and _divides(task, child, seen):
                return True
    return False


def _constant(task: Task, node: ast.Expr) -> float | None:
    """The value of a numeric literal or a 1D point name (as the predicate compiler reads them)."""
    if isinstance(node, ast.Number):
        return node.value
    if isinstance(node, ast.Name) and node.name in task.points and len(task.points[node.name]) == 1:
        return task.points[node.name][0]
    return None


def _quantity(task: Task, pred, node: ast.Expr) -> str | None:
    """The quantity a name stands for (points and propositions take precedence, as in the compiler)."""
    name = node.name if isinstance(node, ast.Name) else None
    if name is not None and name not in task.points and name not in task.predicates and name in pred.quantities:
        return name
    return None


def _simple_shape(task: Task, pred, key_of: Mapping[str, str]):
    """``("compare", key, op, c)`` or ``("disc", axes, r2)`` for the shapes the fast path knows, else ``None``."""
    e = pred.expr
    if isinstance(e, ast.Compare) and len(e.ops) == 1:
        a, b = e.operands
        op = _COMPARE[e.ops[0]]
        qa, cb = _quantity(task, pred, a), _constant(task, b)
        if qa is not None and cb is not None:
            return ("compare", key_of[qa], op, cb)
        ca, qb = _constant(task, a), _quantity(task, pred, b)
        if ca is not None and qb is not None:
            return ("compare", key_of[qb], _MIRROR[op], ca)
        return None
    if isinstance(e, ast.Call) and e.func == "near" and len(e.args) == 2:
        point, radius = e.args
        position = task.env_info.position if task.env_info else ("x", "y")
        if not isinstance(point, ast.Name) or point.name not in task.points:
            return None
        coords = task.points[point.name]
        r = _constant(task, radius)
        if r is None or len(coords) != len(position) or any(q not in key_of for q in position):
            return None
        return ("disc", tuple((key_of[q], c) for q, c in zip(position, coords)), _square_nonneg(r))
    return None
