"""Minimisation of reward machines (Mealy machines with a symbolic alphabet).

Partition refinement in the style of Moore's algorithm, with signatures built
from BDD guards: two states stay together only while, for every block of
targets and every reward, they reach it on exactly the same valuations of the
domain. This respects rewards (Mealy outputs), terminal states and, when asked,
acceptance, and never enumerates valuations.
"""

from __future__ import annotations

from collections import deque

from rmdsl.automaton.guards import Guard
from rmdsl.automaton.machine import Edge, Reward, RewardMachine


def min_valuation_key(guard: Guard, propositions: tuple[str, ...]) -> int:
    """The smallest valuation id (bit i = proposition i) satisfying ``guard``.

    Used only to order edges canonically; ``-1`` for an empty guard.
    """
    if guard.is_false():
        return -1
    key = 0
    g = guard
    for i in reversed(range(len(propositions))):
        p = Guard.var(propositions[i])
        low = g & ~p
        if low.is_false():
            g = g & p
            key |= 1 << i
        else:
            g = low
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

    keys = {u: base_key(u) for u in states}
    index: dict[object, int] = {}
    block = {u: index.setdefault(keys[u], len(index)) for u in states}
    while True:
        sigs: dict[int, object] = {}
        for u in states:
            if u in m.terminal:
                sigs[u] = (block[u],)
            else:
                edges = _merged_edges(m, u, block)
                sigs[u] = (block[u], frozenset((k, g.node) for k, g in edges.items()))
        index = {}
        new_block = {u: index.setdefault(sigs[u], len(index)) for u in states}
        if len(index) == len(set(block.values())):
            block = new_block
            break
        block = new_block

    # Canonical numbering: BFS from the initial block, successors ordered by
    # the smallest valuation that leads to them.
    rep: dict[int, int] = {}
    for u in states:
        rep.setdefault(block[u], u)
    number: dict[int, int] = {block[m.initial]: 0}
    queue = deque([block[m.initial]])
    new_edges: list[tuple[int, int, Guard, Reward]] = []
    while queue:
        b = queue.popleft()
        u = rep[b]
        if u in m.terminal:
            continue
        merged = _merged_edges(m, u, block)
        ordered = sorted(merged.items(), key=lambda kv: min_valuation_key(kv[1], m.propositions))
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
