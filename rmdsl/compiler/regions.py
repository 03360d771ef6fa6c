"""The regions of the robot's position that propositions and machine edges need.

The compiler knows the shape of simple predicates (the label plan,
:mod:`rmdsl.compiler.label_plan`); over the environment's *position*
quantities two shapes are regions of space:

* :class:`Interval`: a :class:`~rmdsl.compiler.label_plan.Threshold`
  ``q <op> c`` with ``op`` one of ``< <= > >=`` on a position quantity ``q``:
  the half-space ``q >= c`` or ``q <= c`` (strictness does not change a
  distance);
* :class:`Ball`: a :class:`~rmdsl.compiler.label_plan.Disc` ``near(P, r)``.

Every other proposition (velocities, ``==``, combinations, general
predicates) has no region here: ``None``.

An edge of a machine is taken on a set of valuations; each valuation is a
*cube*, the propositions true in it. The region of a cube is the
intersection of its true propositions' regions (false propositions only
remove space, and are ignored: the distances below are lower bounds where
they matter); the region of an edge is the union of its cubes'. This module
is the one owner of that geometry: reward shaping from the task's geometry
(:mod:`rmdsl.learners.geometry_shaping`) and any planner over regions read
it from here.

Distances are Euclidean over the position axes. The distance from a point
to a cube is the largest distance to one of its regions (exact for one
region, a lower bound for an intersection); to an edge, the smallest over
its cubes. A cube with no region (all its true propositions non-geometric,
or none true) is at distance 0: nothing is known that the robot must reach.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rmdsl.compiler.label_plan import Disc, LabelPlan, Threshold

__all__ = ["Ball", "Interval", "Region", "cube_distance", "edge_cubes", "proposition_regions", "region_distance", "regions_scale"]


@dataclass(frozen=True)
class Interval:
    """The positions whose ``axis`` coordinate lies in ``[low, high]`` (one bound infinite)."""

    axis: int
    low: float
    high: float


@dataclass(frozen=True)
class Ball:
    """The positions within ``radius`` of ``centre`` (all axes)."""

    centre: tuple[float, ...]
    radius: float


Region = Interval | Ball


def proposition_regions(plan: LabelPlan, position: tuple[str, ...]) -> tuple[Region | None, ...]:
    """Each proposition's region (``None`` when it has none), in machine order."""
    out: list[Region | None] = []
    for e in plan.entries:
        region: Region | None = None
        if isinstance(e, Threshold) and e.quantity in position and e.operator in ("<", "<=", ">", ">="):
            c = float(e.constant)
            if math.isfinite(c):
                axis = position.index(e.quantity)
                region = Interval(axis, c, math.inf) if e.operator in (">", ">=") else Interval(axis, -math.inf, c)
        elif isinstance(e, Disc) and e.axes == tuple(position) and e.radius >= 0 and math.isfinite(e.radius):
            region = Ball(tuple(float(c) for c in e.centre), float(e.radius))
        out.append(region)
    return tuple(out)


def region_distance(region: Region, positions: np.ndarray) -> np.ndarray:
    """Distance of each row of ``positions`` (``[B, dim]``) from ``region`` (0 inside)."""
    if isinstance(region, Interval):
        q = positions[:, region.axis]
        return np.maximum(np.maximum(region.low - q, q - region.high), 0.0)
    offset = positions - np.asarray(region.centre)
    return np.maximum(np.sqrt(np.sum(offset * offset, axis=1)) - region.radius, 0.0)


def regions_scale(regions: tuple[Region | None, ...]) -> float:
    """A length scale of a task's regions: the widest spread of their finite bounds on one axis, at least 1.

    Also at least the largest finite bound's magnitude, so that a task with a
    single threshold (``x >= 2``) still has a scale the robot's start is
    measured against.
    """
    lows: dict[int, float] = {}
    highs: dict[int, float] = {}
    largest = 1.0
    for r in regions:
        if r is None:
            continue
        if isinstance(r, Interval):
            bounds = [(r.axis, b) for b in (r.low, r.high) if math.isfinite(b)]
        else:
            bounds = [(k, c + sign * r.radius) for k, c in enumerate(r.centre) for sign in (-1, 1)]
        for axis, b in bounds:
            lows[axis] = min(lows.get(axis, b), b)
            highs[axis] = max(highs.get(axis, b), b)
            largest = max(largest, abs(b))
    spread = max((highs[a] - lows[a] for a in lows), default=0.0)
    return max(spread, largest)


def edge_cubes(next_state: np.ndarray, possible: np.ndarray, source: int, target: int) -> list[tuple[int, ...]]:
    """The cubes of the edge ``source -> target``: for each possible valuation taking it, its true propositions.

    Args:
        next_state: The machine's transition table ``[states, 2**k]``.
        possible: Which valuation ids are in the domain.
        source: The edge's source state.
        target: Its target state.
    """
    vids = np.flatnonzero((next_state[source] == target) & possible)
    bits = int(next_state.shape[1]).bit_length() - 1
    return [tuple(i for i in range(bits) if (int(v) >> i) & 1) for v in vids]


def cube_distance(cube: tuple[int, ...], regions: tuple[Region | None, ...], positions: np.ndarray) -> np.ndarray:
    """Distance of each row of ``positions`` from the cube's region (see the module docstring)."""
    d = np.zeros(len(positions))
    for p in cube:
        if regions[p] is not None:
            d = np.maximum(d, region_distance(regions[p], positions))
    return d
