"""Equivalence of reward machines by a product construction.

Two machines are equivalent when, on every trace of valuations both consider
possible, they emit the same rewards and terminate at the same steps.
Breadth-first search over pairs of states finds a shortest trace on which they
differ when they are not.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

from rmdsl.automaton.guards import Guard
from rmdsl.automaton.machine import Edge, Reward, RewardMachine
from rmdsl.errors import MachineError


@dataclass(frozen=True)
class Difference:
    """A shortest trace on which two machines differ.

    Attributes:
        trace: The label sets read, one per step; the machines agree on all
            steps but the last.
        rewards: The rewards the two machines give on the last step.
        terminated: Whether each machine terminates on the last step.
    """

    trace: tuple[frozenset[str], ...]
    rewards: tuple[Reward, Reward]
    terminated: tuple[bool, bool]

    def describe(self, names: tuple[str, str] = ("first", "second")) -> str:
        """A human-readable account of the difference."""
        steps = " ; ".join("{" + ", ".join(sorted(s)) + "}" for s in self.trace) or "(empty)"
        lines = [f"distinguishing trace ({len(self.trace)} steps): {steps}"]
        for i in range(2):
            end = "terminates" if self.terminated[i] else "continues"
            lines.append(f"  {names[i]}: last step gives reward {self.rewards[i]} and {end}")
        return "\n".join(lines)


def rename_machine(m: RewardMachine, rename: Mapping[str, str]) -> RewardMachine:
    """The machine with propositions renamed (``old -> new``).

    Raises:
        MachineError: A name to rename is not a proposition, or the renaming
            merges two propositions.
    """
    if not rename:
        return m
    unknown = set(rename) - set(m.propositions)
    if unknown:
        raise MachineError(
            f"cannot rename {sorted(unknown)}: not propositions of the machine (it has {list(m.propositions)})"
        )
    props = tuple(rename.get(p, p) for p in m.propositions)
    if len(set(props)) != len(props):
        raise MachineError(f"renaming {dict(rename)} maps two propositions to the same name")
    # Rename through fresh placeholders so swaps (a=b, b=a) work.
    tmp = {p: f"\x00rename:{p}" for p in rename}
    back = {f"\x00rename:{p}": q for p, q in rename.items()}

    def ren(g: Guard) -> Guard:
        return g.rename(tmp).rename(back)

    return m.with_changes(
        propositions=props,
        edges=tuple(Edge(e.source, e.target, ren(e.guard), e.reward) for e in m.edges),
        domain=ren(m.domain),
    )


def find_difference(a: RewardMachine, b: RewardMachine, rename: Mapping[str, str] | None = None) -> Difference | None:
    """A shortest trace on which ``a`` and ``b`` differ, or ``None`` if equivalent.

    Args:
        a: First machine.
        b: Second machine.
        rename: Proposition renaming applied to ``b`` first (name in ``b`` ->
            name in ``a``).
    """
    b = rename_machine(b, rename or {})
    domain = a.domain & b.domain
    start = (a.initial, b.initial)
    parent: dict[tuple[int, int], tuple[tuple[int, int], frozenset[str]] | None] = {start: None}

    def trace_to(pair: tuple[int, int]) -> list[frozenset[str]]:
        out: list[frozenset[str]] = []
        node = parent[pair]
        while node is not None:
            prev, labels = node
            out.append(labels)
            node = parent[prev]
        return out[::-1]

    if (a.initial in a.terminal) != (b.initial in b.terminal):
        return Difference((), (Reward(), Reward()), (a.initial in a.terminal, b.initial in b.terminal))
    queue = deque([start])
    while queue:
        pair = queue.popleft()
        u, v = pair
        if u in a.terminal:  # both terminal (they agree on termination at every visited pair)
            continue
        for ea in a.out_edges(u):
            ga = ea.guard & domain
            if ga.is_false():
                continue
            for eb in b.out_edges(v):
                g = ga & eb.guard
                if g.is_false():
                    continue
                ta, tb = ea.target in a.terminal, eb.target in b.terminal
                if ea.reward != eb.reward or ta != tb:
                    labels = g.witness() or frozenset()
                    return Difference(tuple(trace_to(pair) + [labels]), (ea.reward, eb.reward), (ta, tb))
                nxt = (ea.target, eb.target)
                if nxt not in parent:
                    parent[nxt] = (pair, g.witness() or frozenset())
                    queue.append(nxt)
    return None


def equivalent(a: RewardMachine, b: RewardMachine, rename: Mapping[str, str] | None = None) -> bool:
    """Whether ``a`` and ``b`` give the same rewards and terminations on every trace.

    Valuations outside either machine's domain are not considered.
    """
    return find_difference(a, b, rename) is None
