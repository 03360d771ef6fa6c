"""Which region to reach next: a planner over the compiled machine and the regions of its guards (no torch).

A goal-conditioned skill reaches points; a task asks for a sequence of
regions, chosen by the machine. In machine state ``u`` the planner looks at
the valuations that leave ``u``:

* a valuation is **progress** when its value ``r + γ V(u')`` beats staying,
  ``r_stay + γ V(u)`` (``V`` from value iteration over the machine's
  constant rewards, :func:`rmdsl.learners.shaping.value_iteration`); it is
  **harmful** when it is worse than staying (back to an earlier state, into
  a failure state): an *avoid* constraint;
* a progress valuation is reached at the nearest point of its region
  (:func:`rmdsl.compiler.regions.nearest_point`: inside the regions of its
  true geometric propositions, outside those of its false ones, ``margin``
  deep), which is the goal handed to the skill.

The choice minimises the estimated cost to the next payment (a transition
with a positive constant reward, or the end of the machine), by the
recursion over machine states::

    J(u, p) = min over progress valuations v of u   ‖g_v(p) − p‖ + (0 if v pays else J(u'_v, g_v(p)))

the cost of a region its Euclidean distance (a skill's time to reach a
point grows with it); progress edges raise ``V``, so the recursion ends
within as many steps as the machine has states. "A or B" (Half-Cheetah task
4, Ant task 3) takes the branch whose whole way to the payment is shorter.
Deliberate simplification: the size of the payment is not traded against
the distance (every shipped task pays one constant).

What cannot be composed is refused (:class:`rmdsl.errors.RmdslError`,
naming the edge by its states and guard), never approximated: a state the
plan reaches

* with a harmful valuation (an avoid constraint: a straight path to the
  goal might take it), or
* whose progress valuations all depend on a proposition with no region (a
  velocity, a general predicate: only those whose edge is the same for
  every value of such propositions are geometric), or have empty regions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rmdsl.automaton.machine import RewardMachine
from rmdsl.compiler.regions import Region, nearest_point
from rmdsl.errors import RmdslError
from rmdsl.learners.shaping import value_iteration

__all__ = ["Choice", "Option", "SkillPlanner"]


@dataclass(frozen=True)
class Option:
    """One geometric way to leave a state: a valuation's region and where it leads.

    Attributes:
        target: The next machine state.
        pays: The transition pays a positive constant or ends the machine.
        inside: The regions the robot must be in (its true geometric propositions').
        outside: The regions it must be out of (its false ones').
    """

    target: int
    pays: bool
    inside: tuple[Region, ...]
    outside: tuple[Region, ...]


@dataclass(frozen=True)
class Choice:
    """The planner's answer in a state: the goal point, the option it reaches, the estimated cost to the payment."""

    goal: np.ndarray
    option: Option
    cost: float


class SkillPlanner:
    """The planner of the module docstring for one compiled machine.

    Args:
        machine: The compiled machine.
        regions: Each proposition's region (:func:`rmdsl.compiler.regions.proposition_regions`).
        margin: How deep inside a region a goal lies (more than the skill's tolerance).
        rs_gamma: The discount of the value iteration.

    Attributes:
        options: Per machine state, its geometric progress options (empty
            for states the plan never reaches and for terminal ones).

    Raises:
        RmdslError: The task cannot be composed (see the module docstring).
    """

    def __init__(self, machine: RewardMachine, regions: tuple[Region | None, ...], margin: float,
                 rs_gamma: float = 0.9) -> None:
        self.machine = machine
        self.margin = float(margin)
        tables = machine.tables
        self._tables = tables
        values = value_iteration(tables, rs_gamma)
        k = len(machine.propositions)
        geometric = [p for p in range(k) if regions[p] is not None]
        geo_mask = sum(1 << p for p in geometric)
        vids = np.flatnonzero(tables.possible)
        n = machine.num_states
        self.options: list[tuple[Option, ...]] = [()] * n
        seen, frontier = {machine.initial}, [machine.initial]
        while frontier:
            u = frontier.pop()
            if tables.terminal[u]:
                continue
            nxt = tables.next_state[u, vids]
            q = tables.reward_constant[u, vids] + rs_gamma * values[nxt]
            stay_reward = tables.reward_constant[u, vids[nxt == u]]
            stay = (float(stay_reward.max()) if len(stay_reward) else 0.0) + rs_gamma * values[u]
            tol = 1e-9 * max(1.0, abs(stay))
            for v, t, qv in zip(vids, nxt, q):
                if t != u and qv < stay - tol:
                    raise self._refusal(u, int(t), "it leads somewhere worse than staying (an avoid constraint): "
                                        "a skill steering to the next goal could take it")
            # The edge each valuation's geometric part takes, whatever its other propositions: one target or several.
            by_geo: dict[int, set[int]] = {}
            for v, t in zip(vids, nxt):
                by_geo.setdefault(int(v) & geo_mask, set()).add(int(t))
            options, needs = [], None
            for v, t, qv in zip(vids, nxt, q):
                if t == u or qv <= stay + tol:
                    continue
                if len(by_geo[int(v) & geo_mask]) > 1:
                    needs = needs or (int(t), int(v))
                    continue
                inside = tuple(regions[p] for p in geometric if (int(v) >> p) & 1)
                outside = tuple(regions[p] for p in geometric if not (int(v) >> p) & 1)
                pays = bool(tables.reward_constant[u, v] > 0 or tables.terminal[t])
                option = Option(int(t), pays, inside, outside)
                if option not in options:
                    options.append(option)
                if int(t) not in seen:
                    seen.add(int(t))
                    frontier.append(int(t))
            if not options:
                if needs is not None:
                    t, v = needs
                    names = [machine.propositions[p] for p in range(k) if p not in geometric]
                    raise self._refusal(u, t, f"it depends on {', '.join(names)}, which no region of the position expresses")
                if not tables.terminal[u]:
                    raise RmdslError(f"state {machine.state_label(u)} has no way forward the machine rewards; nothing to plan")
            self.options[u] = tuple(options)

    def _refusal(self, u: int, t: int, why: str) -> RmdslError:
        m = self.machine
        guard = next((e.guard.to_formula(m.domain, order=m.propositions) for e in m.out_edges(u) if e.target == t), "?")
        return RmdslError(f"cannot compose the task from skills: edge {m.state_label(u)} -> {m.state_label(t)} "
                          f"[{guard}]: {why}")

    def choose(self, u: int, position: np.ndarray) -> Choice | None:
        """The goal to reach from ``position`` in state ``u`` (``None``: terminal, or no region reachable)."""
        best = self._best(u, np.asarray(position, dtype=float), self.machine.num_states)
        return None if best is None or not math.isfinite(best.cost) else best

    def _best(self, u: int, p: np.ndarray, depth: int) -> Choice | None:
        if depth <= 0:
            return None
        best: Choice | None = None
        for option in self.options[u]:
            g = nearest_point(option.inside, option.outside, p, self.margin)
            if g is None:
                continue
            cost = float(np.linalg.norm(g - p))
            if not option.pays:
                rest = self._best(option.target, g, depth - 1)
                cost = cost + rest.cost if rest is not None else math.inf
            if best is None or cost < best.cost - 1e-12:
                best = Choice(g, option, cost)
        return best
