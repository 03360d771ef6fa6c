"""Minimisation of reward machines (Mealy machines with a symbolic alphabet).

Partition refinement in the style of Moore's algorithm, with signatures built
from BDD guards: two states stay together only while, for every block of
targets and every reward, they reach it on exactly the same valuations of the
domain. This respects rewards (Mealy outputs), terminal states and, when asked,
acceptance, and never enumerates valuations.
"""

from __future__ import annotations

from collections import deque

from rmdsl.automaton.bdd import BDD, FALSE, TRUE
from rmdsl.automaton.guards import Guard, manager
from rmdsl.automaton.machine import Edge, Reward, RewardMachine


def min_valuation_key(guard: Guard, propositions: tuple[str, ...]) -> int:
    """The smallest valuation id (bit i = proposition i) satisfying ``guard``.

    Used only to order edges canonically; ``-1`` for an empty guard. It is a
    function of the guard's meaning, so it does not depend on the BDD order.
    """
    return _ValuationKeys(propositions).key(guard)


class _ValuationKeys:
    """:func:`min_valuation_key` for many guards over the same propositions.

    The guards are rebuilt in a private BDD whose order is the propositions
    from the highest bit down; the smallest id is then the path that takes
    every low branch it can, one walk from the root.
    """

    def __init__(self, propositions: tuple[str, ...]) -> None:
        self.bit = {p: i for i, p in enumerate(propositions)}
        self.bdd = BDD()
        for p in reversed(propositions):
            self.bdd.declare(p)
        self.memo: dict[int, int] = {}

    def key(self, guard: Guard) -> int:
        if guard.is_false():
            return -1
        b = self.bdd
        u = manager().translate(guard.node, b, memo=self.memo)
        key = 0
        while u > TRUE:
            if b.low(u) != FALSE:
                u = b.low(u)
            else:
                key |= 1 << self.bit[b.name_at(b.level(u))]
                u = b.high(u)
        return key


def reachable_states(m: RewardMachine) -> list[int]:
    """States reachable from the initial one on valuations of the domain (BFS order)."""
    seen = {m.initial}
    order = [m.initial]
    queue = deque(order)
    while queue:
        u = queue.popleft()
        for e in m.out_edges(u):
            if e.target not in seen and not (e.guard & m.domain).is_false():
                seen.add(e.target)
                order.append(e.target)
                queue.append(e.target)
    return order


def _merged_edges(m: RewardMachine, u: int, block: dict[int, int]) -> dict[tuple[int, Reward], Guard]:
    out: dict[tuple[int, Reward], Guard] = {}
    for e in m.out_edges(u):
        g = e.guard & m.domain
        if g.is_false():
            continue
        key = (block[e.target], e.reward)
        out[key] = out.get(key, Guard.false()) | g
    return out


def _coarsest_partition(m: RewardMachine, states: list[int], base_key) -> dict[int, int]:
    """State -> block of the coarsest partition that the transitions respect.

    Moore-style refinement, but a block is only re-examined when a successor
    of one of its states moved to a new block in the last round, and a split
    block keeps its id for its first part; so a chain of n states costs about
    n small rounds rather than n rounds over every state.
    """
    # The edges within the domain, merged per (target, reward), computed once.
    edges: dict[int, list[tuple[int, Reward, Guard]]] = {}
    preds: dict[int, set[int]] = {u: set() for u in states}
    for u in states:
        if u in m.terminal:
            edges[u] = []
            continue
        merged: dict[tuple[int, Reward], Guard] = {}
        for e in m.out_edges(u):
            g = e.guard & m.domain
            if not g.is_false():
                key = (e.target, e.reward)
                merged[key] = merged[key] | g if key in merged else g
        edges[u] = [(t, r, g) for (t, r), g in merged.items()]
        for t, _, _ in edges[u]:
            preds[t].add(u)

    index: dict[object, int] = {}
    block = {u: index.setdefault(base_key(u), len(index)) for u in states}
    size: dict[int, int] = {}
    for u in states:
        size[block[u]] = size.get(block[u], 0) + 1
    # After a block is examined every state in it has the same signature,
    # kept here; so a round only needs the signatures of its dirty states.
    common: dict[int, object] = {}

    def sign(u: int) -> object:
        by_block: dict[tuple[int, Reward], Guard] = {}
        for t, r, g in edges[u]:
            key = (block[t], r)
            by_block[key] = by_block[key] | g if key in by_block else g
        return frozenset((k, g.node) for k, g in by_block.items())

    dirty = sorted(states)
    while dirty:
        by_block: dict[int, dict[object, list[int]]] = {}
        for u in dirty:
            by_block.setdefault(block[u], {}).setdefault(sign(u), []).append(u)
        moved: list[int] = []
        for b, groups in by_block.items():
            clean = size[b] - sum(len(g) for g in groups.values())
            # The part that keeps the id: the clean states' (with the dirty
            # ones that still agree with them), else the first dirty group.
            keep = common[b] if clean else next(iter(groups))
            common[b] = keep
            for sig, group in groups.items():
                if sig == keep:
                    continue
                new = len(size)
                size[new] = len(group)
                size[b] -= len(group)
                common[new] = sig
                for u in group:
                    block[u] = new
                moved.extend(group)
        dirty = sorted({p for u in moved for p in preds[u]})
    return block


def minimize(m: RewardMachine, respect_acceptance: bool = True) -> RewardMachine:
    """The minimal machine with the same rewards and terminations on every trace.

    Args:
        m: The machine.
        respect_acceptance: Keep accepting and non-accepting states apart, so
            :meth:`RewardMachine.accepts` is preserved too.

    Returns:
        A machine whose states are numbered in a canonical breadth-first order
        from the initial state, so ``minimize`` is idempotent up to equality of
        :meth:`RewardMachine.to_dict`.
    """
    states = reachable_states(m)

    def base_key(u: int) -> tuple[bool, bool]:
        return (u in m.terminal, respect_acceptance and u in m.accepting)

    block = _coarsest_partition(m, states, base_key)

    # Canonical numbering: BFS from the initial block, successors ordered by
    # the smallest valuation that leads to them.
    rep: dict[int, int] = {}
    for u in states:
        rep.setdefault(block[u], u)
    keys = _ValuationKeys(m.propositions)
    number: dict[int, int] = {block[m.initial]: 0}
    queue = deque([block[m.initial]])
    new_edges: list[tuple[int, int, Guard, Reward]] = []
    while queue:
        b = queue.popleft()
        u = rep[b]
        if u in m.terminal:
            continue
        merged = _merged_edges(m, u, block)
        ordered = sorted(merged.items(), key=lambda kv: keys.key(kv[1]))
        for (tb, reward), guard in ordered:
            if tb not in number:
                number[tb] = len(number)
                queue.append(tb)
            new_edges.append((b, tb, guard, reward))
    names = None
    if m.state_names is not None:
        labels = {}
        for b, n in number.items():
            labels[n] = m.state_names[rep[b]]
        names = tuple(labels[i] for i in range(len(number)))
    return RewardMachine(
        propositions=m.propositions,
        num_states=len(number),
        initial=0,
        edges=tuple(Edge(number[b], number[tb], g, r) for b, tb, g, r in new_edges),
        terminal=frozenset(number[b] for b in number if rep[b] in m.terminal),
        accepting=frozenset(number[b] for b in number if rep[b] in m.accepting),
        domain=m.domain,
        state_names=names,
        name=m.name,
    )
