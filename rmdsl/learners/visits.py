"""Counting how often evaluation episodes visit each machine state and arrow (``rmc eval --trace``).

The counts mean what :class:`rmdsl.render.dot.Visits` says: a state counts
each time the machine enters it, the initial state once per episode; an
arrow ``(u, u')`` counts each step that took it, self-loops included.
Steps are read from the wrapper's ``info`` (``rm_state``, ``rm_next_state``),
so the counts are of the machine the episodes ran, with no second
simulation of it.
"""

from __future__ import annotations

from collections import Counter

from rmdsl.render.dot import Visits

__all__ = ["VisitCounter"]


class VisitCounter:
    """Accumulates visits over episodes; :meth:`visits` is the result as plain data."""

    def __init__(self) -> None:
        self.states: Counter[int] = Counter()
        self.edges: Counter[tuple[int, int]] = Counter()
        self.episodes = 0

    def start(self, state: int) -> None:
        """An episode begins in machine state ``state``."""
        self.episodes += 1
        self.states[int(state)] += 1

    def step(self, state: int, next_state: int) -> None:
        """A step moved the machine from ``state`` to ``next_state``."""
        u, v = int(state), int(next_state)
        self.edges[(u, v)] += 1
        if v != u:
            self.states[v] += 1

    def visits(self) -> Visits:
        """The counts so far."""
        return Visits(dict(self.states), dict(self.edges), self.episodes)
