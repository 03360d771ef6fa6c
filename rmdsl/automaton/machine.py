"""Reward machines: deterministic, complete Mealy machines over label sets.

A reward machine reads, at each environment step, the set of propositions that
are true (a *valuation*) and moves along the one edge whose guard holds,
emitting that edge's reward. Terminal states end the episode; they are
absorbing and emit nothing. Valuations outside the machine's *domain* (e.g.
two disjoint regions at once) cannot occur, and the machine refuses them.
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field

from rmdsl.automaton.guards import Guard, label_set
from rmdsl.errors import MachineError


@dataclass(frozen=True, order=True)
class Reward:
    """A linear reward ``constant + sum(coefficient * info[term])``.

    Env terms (such as ``reward_ctrl``, the control penalty) are read from the
    environment's ``info`` dict when the reward is evaluated.
    """

    constant: float = 0.0
    terms: tuple[tuple[str, float], ...] = ()

    @staticmethod
    def of(constant: float = 0.0, terms: Mapping[str, float] | Iterable[tuple[str, float]] = ()) -> "Reward":
        """Builds a reward, merging repeated terms and dropping zero coefficients."""
        merged: dict[str, float] = {}
        items = terms.items() if isinstance(terms, Mapping) else terms
        for name, coef in items:
            merged[name] = merged.get(name, 0.0) + float(coef)
        clean = tuple(sorted((n, c) for n, c in merged.items() if c != 0.0))
        return Reward(float(constant) + 0.0, clean)  # + 0.0 turns -0.0 into 0.0

    @property
    def term_names(self) -> tuple[str, ...]:
        """Names of the env terms used."""
        return tuple(n for n, _ in self.terms)

    def evaluate(self, info: Mapping[str, float] | None = None) -> float:
        """The reward's value given the env's ``info``.

        Raises:
            KeyError: A term is used that ``info`` lacks (with a clear message).
        """
        total = self.constant
        for name, coef in self.terms:
            if info is None or name not in info:
                raise KeyError(f"reward term {name!r} is not in the env info (keys: {sorted(info or {})})")
            total += coef * float(info[name])
        return total

    def __add__(self, other: "Reward") -> "Reward":
        return Reward.of(self.constant + other.constant, list(self.terms) + list(other.terms))

    def __str__(self) -> str:
        parts: list[str] = []
        for name, coef in self.terms:
            if coef == 1.0:
                parts.append(name)
            elif coef == -1.0:
                parts.append(f"-{name}")
            else:
                parts.append(f"{_fmt_number(coef)}*{name}")
        if self.constant != 0.0 or not parts:
            parts.insert(0, _fmt_number(self.constant))
        text = " + ".join(parts)
        return text.replace("+ -", "- ")

    def to_json(self) -> object:
        """A JSON value: a number, or ``{"constant": c, "terms": {name: coef}}``."""
        if not self.terms:
            return self.constant
        return {"constant": self.constant, "terms": dict(self.terms)}

    @staticmethod
    def from_json(value: object) -> "Reward":
        """Inverse of :meth:`to_json`."""
        if isinstance(value, (int, float)):
            return Reward.of(float(value))
        if isinstance(value, dict):
            return Reward.of(float(value.get("constant", 0.0)), dict(value.get("terms", {})))
        raise ValueError(f"not a reward: {value!r}")


def _fmt_number(x: float) -> str:
    if math.isfinite(x) and x == int(x) and abs(x) < 1e15:
        return str(int(x))
    return repr(x)


ZERO = Reward()


@dataclass(frozen=True)
class Edge:
    """A transition ``source --guard / reward--> target``."""

    source: int
    target: int
    guard: Guard
    reward: Reward = ZERO


@dataclass(frozen=True, eq=False)
class RewardMachine:
    """An immutable, deterministic and complete reward machine.

    Args:
        propositions: The propositions the guards range over, in a fixed order
            (bit ``i`` of a valuation id is proposition ``i``).
        num_states: States are ``0 .. num_states - 1``.
        initial: The initial state.
        edges: Edges of the non-terminal states. For every non-terminal state,
            the guards of its edges must be pairwise disjoint and cover the
            domain (checked here).
        terminal: Terminal (absorbing) states; they have no edges.
        accepting: States where the specification is satisfied (LTLf
            acceptance); used by :meth:`accepts`.
        domain: The valuations that can occur (default: all).
        state_names: Optional descriptive labels (for diagrams and errors).
        name: Optional machine name.

    Raises:
        MachineError: The edges are nondeterministic or incomplete, or refer to
            unknown states or propositions.
    """

    propositions: tuple[str, ...]
    num_states: int
    initial: int
    edges: tuple[Edge, ...]
    terminal: frozenset[int] = frozenset()
    accepting: frozenset[int] = frozenset()
    domain: Guard = field(default_factory=Guard.true)
    state_names: tuple[str, ...] | None = None
    name: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "propositions", tuple(self.propositions))
        object.__setattr__(self, "terminal", frozenset(self.terminal))
        object.__setattr__(self, "accepting", frozenset(self.accepting))
        object.__setattr__(self, "edges", tuple(sorted(self.edges, key=lambda e: (e.source, e.target))))
        n = self.num_states
        if n < 1:
            raise MachineError("a reward machine needs at least one state")
        if not 0 <= self.initial < n:
            raise MachineError(f"initial state {self.initial} is not a state (0..{n - 1})")
        for s in self.terminal | self.accepting:
            if not 0 <= s < n:
                raise MachineError(f"state {s} is not a state (0..{n - 1})")
        if self.state_names is not None and len(self.state_names) != n:
            raise MachineError("state_names must name every state")
        props = set(self.propositions)
        if len(props) != len(self.propositions):
            raise MachineError("duplicate propositions")
        extra = self.domain.support - props
        if extra:
            raise MachineError(f"domain mentions unknown propositions {sorted(extra)}")
        for e in self.edges:
            if not (0 <= e.source < n and 0 <= e.target < n):
                raise MachineError(f"edge {e.source} -> {e.target} refers to a state outside 0..{n - 1}")
            if e.source in self.terminal:
                raise MachineError(f"terminal state {self.state_label(e.source)} has an outgoing edge")
            extra = e.guard.support - props
            if extra:
                raise MachineError(
                    f"edge {self.state_label(e.source)} -> {self.state_label(e.target)} uses "
                    f"unknown propositions {sorted(extra)}"
                )
        for u in range(n):
            if u in self.terminal:
                continue
            covered = Guard.false()
            for e in self.out_edges(u):
                overlap = covered & e.guard & self.domain
                if not overlap.is_false():
                    raise MachineError(
                        f"state {self.state_label(u)} is nondeterministic: valuation "
                        f"{_show(overlap.witness())} enables more than one edge"
                    )
                covered = covered | e.guard
            gap = self.domain & ~covered
            if not gap.is_false():
                raise MachineError(
                    f"state {self.state_label(u)} is incomplete: no edge for valuation {_show(gap.witness())}"
                )

    # -- structure --------------------------------------------------------
    @property
    def states(self) -> range:
        """All states."""
        return range(self.num_states)

    @property
    def terminal_states(self) -> frozenset[int]:
        """The terminal states (alias of :attr:`terminal`)."""
        return self.terminal

    @functools.cached_property
    def _out(self) -> tuple[tuple[Edge, ...], ...]:
        by_source: list[list[Edge]] = [[] for _ in range(self.num_states)]
        for e in self.edges:
            by_source[e.source].append(e)
        return tuple(tuple(es) for es in by_source)

    def out_edges(self, u: int) -> tuple[Edge, ...]:
        """The edges leaving ``u`` (none for terminal states)."""
        return self._out[u]

    def state_label(self, u: int) -> str:
        """A readable name of state ``u``."""
        return self.state_names[u] if self.state_names else f"u{u}"

    @property
    def reward_terms(self) -> tuple[str, ...]:
        """All env reward terms the machine uses, sorted."""
        return tuple(sorted({n for e in self.edges for n in e.reward.term_names}))

    def is_possible(self, labels: Iterable[str]) -> bool:
        """Whether the valuation ``labels`` is in the domain."""
        return self.domain.evaluate(label_set(labels) & frozenset(self.propositions))

    # -- stepping ---------------------------------------------------------
    def transition(self, u: int, labels: Iterable[str]) -> tuple[int, Reward]:
        """The next state and the (symbolic) reward for reading ``labels`` in ``u``.

        Propositions not in :attr:`propositions` are ignored. Terminal states
        are absorbing with reward zero.

        Raises:
            ValueError: ``u`` is not a state, or ``labels`` is outside the domain.
            TypeError: ``labels`` is a string or holds something other than
                proposition names (see :func:`~rmdsl.automaton.guards.label_set`).
        """
        if not 0 <= u < self.num_states:
            raise ValueError(f"{u!r} is not a state of this machine (0..{self.num_states - 1})")
        true = label_set(labels) & frozenset(self.propositions)
        if not self.domain.evaluate(true):
            raise ValueError(
                f"valuation {_show(true)} is impossible under this machine's domain constraint "
                f"({self.domain.to_formula()})"
            )
        if u in self.terminal:
            return u, ZERO
        for e in self._out[u]:
            if e.guard.evaluate(true):
                return e.target, e.reward
        raise AssertionError("unreachable: machines are complete")  # pragma: no cover

    def step(self, u: int, labels: Iterable[str], info: Mapping[str, float] | None = None) -> tuple[int, float]:
        """The next state and the numeric reward (env terms read from ``info``)."""
        v, reward = self.transition(u, labels)
        return v, reward.evaluate(info)

    def run(self, trace: Sequence[Iterable[str]], start: int | None = None) -> list[int]:
        """The states visited reading ``trace`` (first is the start state)."""
        u = self.initial if start is None else start
        states = [u]
        for labels in trace:
            u, _ = self.transition(u, labels)
            states.append(u)
        return states

    def accepts(self, trace: Iterable[Iterable[str]]) -> bool:
        """Whether the finite, non-empty ``trace`` ends in an accepting state.

        For machines compiled from LTLf formulas this is LTLf satisfaction.

        ``trace`` may be any iterable of label sets (an iterator is read once).

        Raises:
            TypeError: ``trace`` is a string, dict, set or not iterable, or a
                step is not a set of proposition names (e.g. the string
                ``"ab"`` or a dict ``{"a": True}``).
        """
        example = "e.g. [{'a'}, set(), {'a', 'b'}]"
        if isinstance(trace, (str, bytes)):
            raise TypeError(f"a trace is a sequence of label sets, not the string {trace!r}; {example}")
        if isinstance(trace, (Mapping, set, frozenset)) or not isinstance(trace, Iterable):
            raise TypeError(
                f"a trace is a sequence (list or tuple) of label sets, not {type(trace).__name__} {trace!r}; {example}"
            )
        trace = list(trace)  # iterators and generators are read once
        if len(trace) == 0:
            raise ValueError("LTLf traces are non-empty: accepts() needs at least one step")
        return self.run(trace)[-1] in self.accepting

    # -- derived forms ----------------------------------------------------
    @functools.cached_property
    def tables(self):
        """The numpy transition and reward tables (see :class:`MachineTables`)."""
        from rmdsl.automaton.tables import MachineTables

        return MachineTables.build(self)

    def valuation_guard(self, labels: Iterable[str]) -> Guard:
        """The guard holding exactly for this valuation of :attr:`propositions`."""
        return Guard.valuation(labels, self.propositions)

    def with_changes(self, **changes: object) -> "RewardMachine":
        """A copy with some fields replaced (re-validated)."""
        fields = dict(
            propositions=self.propositions,
            num_states=self.num_states,
            initial=self.initial,
            edges=self.edges,
            terminal=self.terminal,
            accepting=self.accepting,
            domain=self.domain,
            state_names=self.state_names,
            name=self.name,
        )
        fields.update(changes)
        return RewardMachine(**fields)  # type: ignore[arg-type]

    def to_dict(self) -> dict:
        """A JSON-ready description of the machine."""
        return {
            "name": self.name,
            "propositions": list(self.propositions),
            "states": [self.state_label(u) for u in self.states],
            "initial": self.initial,
            "terminal": sorted(self.terminal),
            "accepting": sorted(self.accepting),
            "domain": self.domain.to_formula(order=self.propositions),
            "edges": [
                {
                    "source": e.source,
                    "target": e.target,
                    "guard": e.guard.to_formula(self.domain, order=self.propositions),
                    "reward": e.reward.to_json(),
                }
                for e in self.edges
            ],
        }

    def to_json(self, indent: int | None = 2) -> str:
        """The machine as JSON text (see :meth:`to_dict`)."""
        return json.dumps(self.to_dict(), indent=indent)

    def _repr_svg_(self) -> str | None:
        """The machine's diagram as an SVG document, for Jupyter's rich display.

        Drawn by the renderer installed with :func:`set_display_renderer`
        (``import rmdsl`` installs :mod:`rmdsl.render`'s). ``None`` (IPython
        then shows the text ``repr``) when none is installed or it cannot
        draw, e.g. without Graphviz's ``dot`` program.
        """
        return None if _display_renderer is None else _display_renderer(self)

    @property
    def non_terminal_count(self) -> int:
        """Number of non-terminal states (the size the task table counts)."""
        return self.num_states - len(self.terminal)

    def __repr__(self) -> str:
        return (
            f"RewardMachine(name={self.name!r}, states={self.num_states}, "
            f"terminal={sorted(self.terminal)}, propositions={list(self.propositions)})"
        )


#: Draws a machine as an SVG document for :meth:`RewardMachine._repr_svg_`, or
#: ``None`` when no renderer is installed (see :func:`set_display_renderer`).
_display_renderer: "Callable[[RewardMachine], str | None] | None" = None


def set_display_renderer(
    renderer: "Callable[[RewardMachine], str | None] | None",
) -> "Callable[[RewardMachine], str | None] | None":
    """Installs the function that draws machines in notebooks; returns the previous one.

    The automaton layer cannot draw (drawing sits above it, in
    :mod:`rmdsl.render`, which fills this slot when it is imported), so a
    machine's rich display goes through this hook. ``renderer(machine)``
    returns an SVG document, or ``None`` when it cannot draw; it must not
    raise, since notebooks call it on every displayed machine. ``None``
    uninstalls it.
    """
    global _display_renderer
    previous, _display_renderer = _display_renderer, renderer
    return previous


def _show(labels: Iterable[str] | None) -> str:
    if labels is None:
        return "{}"
    return "{" + ", ".join(sorted(labels)) + "}"
