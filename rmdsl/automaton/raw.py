"""Machines as written: possibly nondeterministic or incomplete edge lists.

Explicit machine blocks of task files and legacy files are first read into a
:class:`RawMachine`. :func:`lint` reports what is wrong with it (with the
source position of each edge), and :func:`to_machine` turns it into a proper
:class:`~rmdsl.automaton.machine.RewardMachine`, either refusing problems or
reproducing the legacy code's behaviour (first matching edge wins; valuations
with no edge fall off into a terminal state with reward 0).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from rmdsl.automaton.guards import Guard
from rmdsl.automaton.machine import Edge, Reward, RewardMachine
from rmdsl.errors import MachineError, Span

FALL_OFF_STATE = "fall-off"


@dataclass(frozen=True)
class RawEdge:
    """An edge as written, with where it was written."""

    source: str
    target: str
    guard: Guard
    reward: Reward
    span: Span | None = None


@dataclass(frozen=True)
class RawMachine:
    """A machine as written (states by name, edges in file order)."""

    states: tuple[str, ...]
    initial: str
    terminal: frozenset[str]
    edges: tuple[RawEdge, ...]
    propositions: tuple[str, ...]
    domain: Guard = field(default_factory=Guard.true)
    name: str | None = None


@dataclass(frozen=True)
class Finding:
    """One problem found by a check.

    Attributes:
        code: A stable identifier (``nondeterministic``, ``incomplete``,
            ``unreachable``, ``dead``, ``unused-proposition``, ...).
        severity: ``"error"`` or ``"warning"``.
        message: One line saying what and where.
        span: The source position, when known.
    """

    code: str
    severity: str
    message: str
    span: Span | None = None


#: Overlapping edges reported one by one per state; the rest are counted.
MAX_OVERLAP_FINDINGS = 20


def _fmt(labels: frozenset[str] | None) -> str:
    return "{" + ", ".join(sorted(labels or ())) + "}"


def lint(raw: RawMachine) -> list[Finding]:
    """Reports nondeterminism, incompleteness, unreachable and dead states."""
    findings: list[Finding] = []
    by_source: dict[str, list[RawEdge]] = {s: [] for s in raw.states}
    for e in raw.edges:
        by_source.setdefault(e.source, []).append(e)
    for s in raw.states:
        edges = by_source.get(s, [])
        if s in raw.terminal:
            for e in edges:
                findings.append(
                    Finding("terminal-edge", "warning", f"terminal state {s} has an outgoing edge to {e.target}; it is never taken", e.span)
                )
            continue
        # Each edge against the union of the earlier ones: linear in the edges
        # when they are disjoint; the earlier edges are searched only on overlap.
        # Each overlapping edge is reported once, against the first earlier edge
        # it overlaps, and at most MAX_OVERLAP_FINDINGS per state (then one
        # summary): a file of n copies of one edge must not print n²/2 findings.
        so_far = Guard.false()
        reported = skipped = 0
        first_skipped = None
        for j, e2 in enumerate(edges):
            mine = e2.guard & raw.domain
            if not (so_far & mine).is_false():
                if reported >= MAX_OVERLAP_FINDINGS:
                    skipped += 1
                    first_skipped = first_skipped or e2.span
                else:
                    for e1 in edges[:j]:
                        overlap = e1.guard & mine
                        if not overlap.is_false():
                            where = f" (line {e1.span.line})" if e1.span else ""
                            findings.append(
                                Finding(
                                    "nondeterministic",
                                    "error",
                                    f"state {s}: edges to {e1.target}{where} and {e2.target} overlap, "
                                    f"e.g. on valuation {_fmt(overlap.witness())}",
                                    e2.span,
                                )
                            )
                            reported += 1
                            break
            so_far = so_far | mine
        if skipped:
            findings.append(
                Finding("nondeterministic", "error", f"state {s}: {skipped} more edges overlap earlier ones (not listed)", first_skipped)
            )
        covered = Guard.any_of(e.guard for e in edges)
        gap = raw.domain & ~covered
        if not gap.is_false():
            findings.append(
                Finding(
                    "incomplete",
                    "error",
                    f"state {s}: no edge for valuation {_fmt(gap.witness())} "
                    f"(missing: {gap.to_formula(raw.domain, order=raw.propositions)})",
                    edges[0].span if edges else None,
                )
            )
    # Reachability over edges that can fire on some valuation of the domain.
    succ: dict[str, set[str]] = {s: set() for s in raw.states}
    for e in raw.edges:
        if e.source not in raw.terminal and not (e.guard & raw.domain).is_false():
            succ[e.source].add(e.target)
    seen = {raw.initial}
    queue = deque([raw.initial])
    while queue:
        s = queue.popleft()
        for t in succ.get(s, ()):
            if t not in seen:
                seen.add(t)
                queue.append(t)
    for s in raw.states:
        if s not in seen:
            findings.append(Finding("unreachable", "warning", f"state {s} is unreachable from the initial state {raw.initial}"))
    # Dead: from s, no edge with a non-zero constant reward and no terminal state is reachable.
    useful = {s for s in raw.states if s in raw.terminal}
    for e in raw.edges:
        if e.source not in raw.terminal and e.reward.constant != 0.0 and not (e.guard & raw.domain).is_false():
            useful.add(e.source)
    pred: dict[str, set[str]] = {s: set() for s in raw.states}
    for s, ts in succ.items():
        for t in ts:
            pred.setdefault(t, set()).add(s)
    alive = set(useful)
    queue = deque(useful)
    while queue:
        t = queue.popleft()
        for s in pred.get(t, ()):
            if s not in alive:
                alive.add(s)
                queue.append(s)
    for s in raw.states:
        if s in seen and s not in alive:
            findings.append(
                Finding("dead", "warning", f"state {s} is dead: no reward and no terminal state can be reached from it")
            )
    return findings


def to_machine(raw: RawMachine, legacy_semantics: bool = False) -> RewardMachine:
    """Builds the deterministic, complete machine.

    Args:
        raw: The machine as written.
        legacy_semantics: Resolve overlaps by file order (first edge wins) and
            send valuations without an edge to a terminal ``fall-off`` state
            with reward 0, as the original reward-machine code does. Without
            it, overlaps and gaps are errors.

    Raises:
        MachineError: The machine is nondeterministic or incomplete (without
            legacy semantics), or names an unknown initial state.
    """
    if raw.initial not in raw.states:
        raise MachineError(f"initial state {raw.initial} is not a state")
    if not legacy_semantics:
        problems = [f for f in lint(raw) if f.severity == "error"]
        if problems:
            raise MachineError("; ".join(f.message for f in problems))
    names = list(raw.states)
    index = {s: i for i, s in enumerate(names)}
    terminal = {index[s] for s in raw.terminal}
    edges: list[Edge] = []
    fall_off_needed = False
    gaps: dict[int, Guard] = {}
    by_source: dict[str, list[RawEdge]] = {}
    for e in raw.edges:
        by_source.setdefault(e.source, []).append(e)
    for s in raw.states:
        if s in raw.terminal:
            continue
        taken = Guard.false()
        for e in by_source.get(s, ()):
            g = e.guard & ~taken & raw.domain if legacy_semantics else e.guard
            taken = taken | e.guard
            if not g.is_false():
                edges.append(Edge(index[s], index[e.target], g, e.reward))
        gap = raw.domain & ~taken
        if not gap.is_false():
            fall_off_needed = True
            gaps[index[s]] = gap
    if fall_off_needed:
        sink = len(names)
        names.append(FALL_OFF_STATE)
        terminal.add(sink)
        for u, gap in gaps.items():
            edges.append(Edge(u, sink, gap, Reward()))
    # Merge parallel edges with equal rewards so guards stay readable.
    merged: dict[tuple[int, int, Reward], Guard] = {}
    for e in edges:
        key = (e.source, e.target, e.reward)
        merged[key] = merged.get(key, Guard.false()) | e.guard
    return RewardMachine(
        propositions=raw.propositions,
        num_states=len(names),
        initial=index[raw.initial],
        edges=tuple(Edge(s, t, g, r) for (s, t, r), g in merged.items()),
        terminal=frozenset(terminal),
        domain=raw.domain,
        state_names=tuple(names),
        name=raw.name,
    )
