"""Reward shaping from the task's geometry: a potential from the distance to the next region towards reward.

The machine-only shaping (:mod:`rmdsl.learners.shaping`) rewards a step
only when the machine state changes; between two goals the agent sees
nothing but the control cost. Here the potential also depends on where the
robot is::

    Φ(u, s) = -w · (min(d_u(pos(s)), D) + D · n_u),        Φ = 0 in terminal states,

* ``d_u``: the distance from the robot's position to the region of the
  *next edge towards reward* from ``u`` (the compiler's regions,
  :mod:`rmdsl.compiler.regions`): among the edges that leave ``u``, those
  whose value ``r + γ_rs V(u')`` is largest, ``V`` from value iteration over
  the machine's constant rewards (as the machine-only shaping computes it);
  ties, such as Half-Cheetah task 4's "A or B", keep every best edge and
  measure to the nearest;
* ``n_u``: how many more machine transitions along best edges follow that
  edge before one pays a positive constant (or ends the machine): 0 when
  that edge pays;
* ``D``: the task's length scale (:func:`rmdsl.compiler.regions.regions_scale`,
  the spread of its regions), at which distances are capped;
* ``w`` (``geometry_weight``): reward per unit of distance.

So ``Φ`` rises as the robot approaches its next goal, and rises again, by
``w (D - min(d_u', D)) >= 0``, when it reaches the goal and the machine moves
on, however the goals nest (``x >= 2`` then ``x >= 4``); it drops on the
transition that pays the reward, by up to ``w D (n + 1)``: potential-based
shaping pays back on that step what it paid on the way there. The shaped reward is
``r + γΦ(u', s') − Φ(u, s)``, with ``Φ(u', s') = 0`` when ``u'`` is terminal
or the environment itself terminated: potential-based (Ng et al. 1999), so
optimal policies are unchanged, and CRM computes it for every
counterfactual machine state from the stored observations. Logged returns
stay the unshaped machine rewards.

Positions are read from the environment observation's columns that hold
them (``rmdsl.compiler.quantities.EnvQuantities.position_columns``), so an
environment must keep its positions in the observation
(``exclude_current_positions_from_observation = false``).

Departures: propositions without a region (velocities, general predicates)
count as already reached (distance 0), and a region's complement (a guard's
negated propositions) is ignored, so ``d_u`` is a lower bound on the true
distance to an edge's region.
"""

from __future__ import annotations

import math

import numpy as np

from rmdsl.automaton.tables import MachineTables
from rmdsl.compiler.regions import Region, cube_distance, edge_cubes, proposition_regions, regions_scale
from rmdsl.errors import RmdslError
from rmdsl.learners.shaping import value_iteration

__all__ = ["GeometryPotential"]


class GeometryPotential:
    """``Φ(u, s)`` of the module docstring, vectorised over a batch.

    Args:
        tables: The machine's tables.
        regions: Each proposition's region (:func:`rmdsl.compiler.regions.proposition_regions`).
        columns: The observation columns of the position axes, in axis order.
        weight: ``w``, reward per unit of distance.
        rs_gamma: The discount of the value iteration that picks the best edges.

    Attributes:
        targets: Per state, the best next states (empty for terminal states
            and states with no edge leaving them).
        cubes: Per state, the cubes of its best edges (the regions to reach).
        transitions: ``n_u`` per state.
        scale: ``D``.
    """

    def __init__(self, tables: MachineTables, regions: tuple[Region | None, ...], columns: tuple[int, ...],
                 weight: float, rs_gamma: float) -> None:
        if not math.isfinite(weight) or weight <= 0:
            raise RmdslError(f"geometry_weight must be a positive number, got {weight}")
        self.regions = regions
        self.columns = np.asarray(columns, dtype=np.int64)
        self.weight = float(weight)
        n = tables.num_states
        self.terminal = tables.terminal.copy()
        values = value_iteration(tables, rs_gamma)
        possible = tables.possible
        self.targets: list[tuple[int, ...]] = []
        self.cubes: list[list[tuple[int, ...]]] = []
        completes: list[dict[int, bool]] = []
        for u in range(n):
            if tables.terminal[u]:
                self.targets.append(())
                self.cubes.append([])
                completes.append({})
                continue
            vids = np.flatnonzero(possible & (tables.next_state[u] != u))
            if len(vids) == 0:
                self.targets.append(())
                self.cubes.append([])
                completes.append({})
                continue
            nxt = tables.next_state[u, vids]
            q = tables.reward_constant[u, vids] + rs_gamma * values[nxt]
            best = q >= q.max() - 1e-9 * max(1.0, abs(q.max()))
            targets = tuple(sorted({int(t) for t in nxt[best]}))
            self.targets.append(targets)
            self.cubes.append([c for t in targets for c in edge_cubes(tables.next_state, possible, u, t)])
            completes.append({
                t: bool(tables.terminal[t] or (tables.reward_constant[u, vids[nxt == t]] > 0).any()) for t in targets
            })
        self.transitions = self._transitions(completes)
        self.scale = regions_scale(regions)
        # The geometric propositions any cube needs; per state a mask [cubes, props] over them.
        used = sorted({p for cs in self.cubes for c in cs for p in c if regions[p] is not None})
        self._used = used
        self._masks = [np.array([[p in c for p in used] for c in cs], dtype=bool) for cs in self.cubes]

    def _transitions(self, completes: list[dict[int, bool]]) -> np.ndarray:
        """``n_u``: best-edge transitions after ``u``'s before one that pays (fewest over ties; 0 with no reward ahead)."""
        n = len(self.targets)
        count = np.full(n, math.inf)
        for u in range(n):
            if any(completes[u].values()):
                count[u] = 0.0
        for _ in range(n):
            new = count.copy()
            for u in range(n):
                for t in self.targets[u]:
                    new[u] = min(new[u], 1.0 + count[t]) if not completes[u][t] else 0.0
            if np.array_equal(new, count):
                break
            count = new
        return np.where(np.isfinite(count), count, 0.0)

    def distances(self, u: np.ndarray, env_obs: np.ndarray) -> np.ndarray:
        """``d_u(pos(s))`` for each row (0 for terminal states and states with nothing to reach)."""
        u = np.asarray(u, dtype=np.int64)
        out = np.zeros(len(u))
        if not self._used:
            return out
        positions = np.asarray(env_obs, dtype=np.float64)[:, self.columns]
        per_prop = np.stack([cube_distance((p,), self.regions, positions) for p in self._used], axis=1)
        for state in np.unique(u).tolist():
            mask = self._masks[state]
            if mask.size == 0:
                continue
            rows = u == state
            # Each cube's distance: its farthest region; the edge's: its nearest cube.
            d = np.where(mask[None, :, :], per_prop[rows][:, None, :], 0.0).max(axis=2).min(axis=1)
            out[rows] = d
        return out

    def __call__(self, u: np.ndarray, env_obs: np.ndarray) -> np.ndarray:
        """``Φ(u, s)`` for each row of ``u`` (``[B]``) and ``env_obs`` (``[B, obs_dim]``)."""
        u = np.asarray(u, dtype=np.int64)
        d = np.minimum(self.distances(u, env_obs), self.scale)
        phi = -self.weight * (d + self.scale * self.transitions[u])
        return np.where(self.terminal[u], 0.0, phi)

    @classmethod
    def for_task(cls, task, env_id: str | None, weight: float, rs_gamma: float) -> "GeometryPotential":
        """The potential of a compiled task on the environment ``env_id`` (default: the task's).

        Raises:
            RmdslError: The environment is not one whose observation columns
                rmdsl knows, or it leaves the positions out of its observation.
        """
        from rmdsl.compiler.quantities import env_quantities

        target = env_id or task.env_id
        info = env_quantities(target)
        columns = info.position_columns(task.env_kwargs) if info is not None else None
        if columns is None:
            why = ("rmdsl does not know where its observation holds the position" if info is None else
                   "its observation leaves out the positions (set exclude_current_positions_from_observation = false)")
            raise RmdslError(f"geometry shaping needs the robot's position in the observation; {target}: {why}")
        regions = proposition_regions(task.label_plan, info.position)
        return cls(task.machine.tables, regions, columns, weight, rs_gamma)
