"""The compiled task as data: :class:`Task`, :class:`StartSpec`, :class:`Constraint`.

What the environment and learner layers consume. This module holds the
values only; :mod:`rmdsl.compiler.task` makes them from task files. A
:class:`Task` is the meaning of its source text: two compilations of one text
are equal, and pickling sends the text and compiles it again on the other
side (the compiled predicates are closures, which pickle cannot carry).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

from rmdsl.automaton.guards import Guard
from rmdsl.automaton.machine import RewardMachine
from rmdsl.automaton.raw import Finding, RawMachine
from rmdsl.compiler.label_plan import LabelPlan, plan_labels
from rmdsl.compiler.predicates import Predicate
from rmdsl.compiler.quantities import EnvQuantities, Quantity

__all__ = ["Constraint", "StartSpec", "Task"]


@dataclass(frozen=True)
class StartSpec:
    """How one position quantity is drawn at reset.

    Attributes:
        quantity: ``x`` or ``y``.
        distribution: ``"uniform"`` (``low``..``high``) or ``"fixed"`` (``low``).
    """

    quantity: str
    distribution: str
    low: float
    high: float


@dataclass(frozen=True)
class Constraint:
    """A domain constraint, declared in the file or derived from geometry."""

    origin: str  # "declared" or "derived"
    description: str
    guard: Guard


@dataclass(frozen=True, eq=False)
class Task:
    """A compiled task: environment binding, labelling predicates and machine.

    Attributes:
        name: Task name.
        description: One-line description.
        env_id: Gymnasium environment id.
        env_kwargs: Keyword arguments for ``gymnasium.make``.
        max_episode_steps: The time limit (truncation).
        start: Start-state distribution, one entry per position quantity.
        points: Named points (coordinates).
        predicates: Proposition -> compiled predicate, in proposition order.
        machine: The minimal reward machine.
        raw_machine: The explicit machine as written (``None`` for specs).
        constraints: Domain constraints (declared and derived).
        quantity_keys: Quantity -> the ``info`` key it is read from, for
            every quantity of :attr:`env_info`.
        env_info: What the task's environment provides: its shipped domain
            (:mod:`rmdsl.compiler.quantities`) with the task's own
            declarations added; ``None`` for an environment rmdsl does not
            know when the task declares nothing.
        findings: Warnings found while compiling (e.g. unused propositions).
        source: The task file text.
        filename: Where it was read from.
        env_end: ``reward env_end``: paid, on top of the step's own machine
            reward, on a step where the environment terminates by itself
            (``terminated`` from the env, e.g. the Ant's unhealthy end) while
            the machine moves to a non-terminal state; 0 without the
            statement. A step that also ends the machine pays only the
            machine's reward (the task ended on its own terms).
        declared_quantities: The task's own ``quantity`` declarations, which
            travel with it to whatever environment it runs on (the rest come
            from that environment's domain).
        declared_terms: The task's own ``term`` and ``cost`` reward terms.
    """

    name: str
    description: str
    env_id: str
    env_kwargs: dict
    max_episode_steps: int
    start: tuple[StartSpec, ...]
    points: dict[str, tuple[float, ...]]
    predicates: dict[str, Predicate]
    machine: RewardMachine
    raw_machine: RawMachine | None
    constraints: tuple[Constraint, ...]
    quantity_keys: dict[str, str]
    env_info: EnvQuantities | None
    findings: tuple[Finding, ...] = ()
    source: str = field(default="", repr=False)
    filename: str | None = None
    env_end: float = 0.0
    declared_quantities: dict[str, Quantity] = field(default_factory=dict)
    declared_terms: frozenset[str] = frozenset()

    @property
    def propositions(self) -> tuple[str, ...]:
        """The propositions, in the machine's order."""
        return self.machine.propositions

    @property
    def quantities(self) -> frozenset[str]:
        """Every environment quantity the propositions read."""
        out: set[str] = set()
        for p in self.predicates.values():
            out |= p.quantities
        return frozenset(out)

    @functools.cached_property
    def label_plan(self) -> LabelPlan:
        """How each proposition is computed from the quantities (:mod:`rmdsl.compiler.label_plan`).

        What the environment layer evaluates; planned on first use, once per task.
        """
        position = self.env_info.position if self.env_info else ("x", "y")
        return plan_labels(self.machine.propositions, self.predicates, self.points, position)

    def labels(self, values) -> frozenset[str]:
        """The set of true propositions for one set of quantity values."""
        return frozenset(n for n, p in self.predicates.items() if p.evaluate(values))

    def _repr_svg_(self) -> str | None:
        """The machine's diagram, for Jupyter's rich display (``None``: show the text ``repr``).

        See :meth:`rmdsl.automaton.machine.RewardMachine._repr_svg_`.
        """
        return self.machine._repr_svg_()

    # A task is the meaning of its source text: two compilations of one text are
    # equal, and pickling sends the text (the compiled predicates are closures,
    # which pickle cannot carry) and compiles it again on the other side.
    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Task):
            return NotImplemented
        if self is other:
            return True
        return bool(self.source) and (self.source, self._strict) == (other.source, other._strict)

    def __hash__(self) -> int:
        return hash(self.source) if self.source else id(self)

    @property
    def _strict(self) -> bool:
        # Only a lenient compile (``strict=False``) lets error findings through.
        return not any(f.severity == "error" for f in self.findings)

    def __deepcopy__(self, memo: dict) -> Task:
        """The task itself: a compiled task is a value, never changed after compilation.

        Gymnasium deep-copies an env's constructor arguments (``gym.make``
        does, for its spec); without this a copy went through
        :meth:`__reduce__` and compiled the task text again for every env.
        """
        return self

    def __reduce__(self):
        if not self.source:
            raise TypeError("a Task built without its source text cannot be pickled")
        from rmdsl.compiler.task import parse_and_compile

        return (parse_and_compile, (self.source, self.filename, self._strict))
