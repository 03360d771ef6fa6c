"""The regions of the robot's position that propositions and machine edges need.

The compiler knows the shape of simple predicates (the label plan,
:mod:`rmdsl.compiler.label_plan`); over the environment's *position*
quantities two shapes are regions of space:

* :class:`Interval`: a :class:`~rmdsl.compiler.label_plan.Threshold`
  ``q <op> c`` with ``op`` one of ``< <= > >=`` on a position quantity ``q``:
  the half-space ``q >= c`` or ``q <= c`` (strictness does not change a
  distance);
* :class:`Ball`: a :class:`~rmdsl.compiler.label_plan.Disc` ``near(P, r)``;
* :class:`Box`: a conjunction of such thresholds
  (:attr:`~rmdsl.compiler.label_plan.General.box`: ``x >= 1 & x <= 2 & y >= 0``,
  a maze's room), the axis-aligned box of its bounds; one that bounds a
  single axis is the :class:`Interval` it equals.

Every other proposition (velocities, ``==``, disjunctions, general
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

For steering a robot *into* a region (composing skills, :mod:`rmdsl.learners.skill_plan`),
:func:`nearest_point` gives the point of an intersection of regions, less the
complements of others, nearest to a position and a margin inside: the goal
handed to a goal-conditioned skill.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rmdsl.compiler.label_plan import Disc, General, LabelPlan, Threshold

__all__ = [
    "Ball", "Box", "Interval", "Region", "bounding_box", "complement", "contains", "cube_distance", "edge_cubes", "nearest_point",
    "proposition_regions", "region_distance", "regions_scale",
]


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


@dataclass(frozen=True)
class Box:
    """The positions whose coordinate on each axis ``k`` lies in ``[low[k], high[k]]`` (``±inf``: unbounded)."""

    low: tuple[float, ...]
    high: tuple[float, ...]

    def intervals(self) -> tuple[Interval, ...]:
        """The box as the intersection of one interval per bounded side."""
        out = []
        for axis, (lo, hi) in enumerate(zip(self.low, self.high)):
            if math.isfinite(lo) or math.isfinite(hi):
                out.append(Interval(axis, lo, hi))
        return tuple(out)


Region = Interval | Ball | Box


def _box_region(box: tuple[tuple[float, float], ...]) -> Region | None:
    low = tuple(float(lo) for lo, _ in box)
    high = tuple(float(hi) for _, hi in box)
    axes = [k for k in range(len(box)) if math.isfinite(low[k]) or math.isfinite(high[k])]
    if not axes:
        return None  # bounds nothing (x > -inf): no region to reach
    if len(axes) == 1:
        return Interval(axes[0], low[axes[0]], high[axes[0]])
    return Box(low, high)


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
        elif isinstance(e, General) and e.box is not None and len(e.box) == len(position):
            region = _box_region(e.box)
        out.append(region)
    return tuple(out)


def region_distance(region: Region, positions: np.ndarray) -> np.ndarray:
    """Distance of each row of ``positions`` (``[B, dim]``) from ``region`` (0 inside)."""
    if isinstance(region, Interval):
        q = positions[:, region.axis]
        return np.maximum(np.maximum(region.low - q, q - region.high), 0.0)
    if isinstance(region, Box):
        out = np.maximum(np.maximum(np.asarray(region.low) - positions, positions - np.asarray(region.high)), 0.0)
        return np.sqrt(np.sum(out * out, axis=1))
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
    for axis, b in _finite_bounds(regions):
        lows[axis] = min(lows.get(axis, b), b)
        highs[axis] = max(highs.get(axis, b), b)
        largest = max(largest, abs(b))
    spread = max((highs[a] - lows[a] for a in lows), default=0.0)
    return max(spread, largest)


def _finite_bounds(regions: tuple[Region | None, ...]):
    """``(axis, bound)`` for each finite bound of each region (a ball: its centre ± radius on each axis)."""
    for r in regions:
        if r is None:
            continue
        if isinstance(r, Interval):
            yield from ((r.axis, b) for b in (r.low, r.high) if math.isfinite(b))
        elif isinstance(r, Box):
            yield from ((k, b) for k in range(len(r.low)) for b in (r.low[k], r.high[k]) if math.isfinite(b))
        else:
            yield from ((k, c + sign * r.radius) for k, c in enumerate(r.centre) for sign in (-1, 1))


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


def complement(region: Region) -> Region | None:
    """The closure of a half-space's complement (also an :class:`Interval`); ``None`` for the rest (not convex)."""
    if isinstance(region, (Ball, Box)):
        return None  # a box bounds two axes (else it is an Interval): its complement is not convex
    if math.isinf(region.high):
        return Interval(region.axis, -math.inf, region.low)
    if math.isinf(region.low):
        return Interval(region.axis, region.high, math.inf)
    return None  # a bounded interval's complement is two half-spaces: not one region


def contains(region: Region, point: np.ndarray, margin: float = 0.0) -> bool:
    """Whether ``point`` lies in ``region`` at least ``margin`` inside it (a negative margin: at most that far out)."""
    if isinstance(region, Interval):
        q = float(point[region.axis])
        return region.low + margin <= q + 1e-9 and q <= region.high - margin + 1e-9
    if isinstance(region, Box):
        return all(contains(i, point, margin) for i in region.intervals())
    return float(np.linalg.norm(np.asarray(point, dtype=float) - np.asarray(region.centre))) <= region.radius - margin + 1e-9


def _shrunk(region: Region, margin: float) -> Region:
    """``region`` less a band of ``margin`` along its border; a ball keeps at least half its radius."""
    if isinstance(region, Interval):
        return Interval(region.axis, region.low + margin, region.high - margin)
    return Ball(region.centre, region.radius - min(margin, region.radius / 2))


def _project(region: Region, point: np.ndarray) -> np.ndarray:
    out = point.copy()
    if isinstance(region, Interval):
        out[region.axis] = min(max(out[region.axis], region.low), region.high)
        return out
    centre = np.asarray(region.centre, dtype=float)
    offset = out - centre
    norm = float(np.linalg.norm(offset))
    if norm <= region.radius:
        return out
    return centre + offset * (region.radius / norm)


def nearest_point(inside: tuple[Region, ...], outside: tuple[Region, ...], point: np.ndarray,
                  margin: float = 0.0) -> np.ndarray | None:
    """The point nearest ``point`` that lies ``margin`` deep in every region of ``inside`` and out of every one of ``outside``.

    The convex part (each region of ``inside``, and the complement of each
    half-space of ``outside``, all shrunk by ``margin``) is projected onto
    exactly: clamping when it holds only intervals, else Dykstra's
    alternating projections (which converge to the nearest point of an
    intersection of convex sets). A ball of ``outside`` is not convex: the
    point found must simply lie ``margin`` outside it, else there is no
    answer. So ``None`` means the convex part is empty or the nearest point
    of it falls in an excluded ball (a lower bound of the geometry: the set
    may still have other points, which this does not look for).

    Args:
        inside: Regions the point must lie in (none: the point itself, if allowed).
        outside: Regions the point must lie out of.
        point: The position, ``[dim]``.
        margin: How deep inside (and how far outside) the point must lie.
    """
    point = np.asarray(point, dtype=float)
    # A box is the intersection of its intervals: the same set, and the clamping below handles intervals exactly.
    flat = [i for r in inside for i in (r.intervals() if isinstance(r, Box) else (r,))]
    convex: list[Region] = [_shrunk(r, margin) for r in flat]
    balls_out: list[Ball] = []
    for r in outside:
        c = complement(r)
        if c is None:
            if isinstance(r, Ball):
                balls_out.append(r)
                continue
            return None  # a bounded interval or a box to avoid: not expressible as one region here
        convex.append(_shrunk(c, margin))
    for r in convex:
        if isinstance(r, Interval) and r.low > r.high:
            return None
    if all(isinstance(r, Interval) for r in convex):
        x = point.copy()
        for r in convex:
            x = _project(r, x)
        # Intervals on one axis: their bounds intersect, and clamping once per interval can overshoot; redo per axis.
        for axis in {r.axis for r in convex}:
            lo = max((r.low for r in convex if r.axis == axis), default=-math.inf)
            hi = min((r.high for r in convex if r.axis == axis), default=math.inf)
            x[axis] = min(max(point[axis], lo), hi)
    else:
        x = point.copy()
        increments = [np.zeros_like(x) for _ in convex]
        for _ in range(500):
            before = x.copy()
            for k, r in enumerate(convex):
                y = _project(r, x + increments[k])
                increments[k] = x + increments[k] - y
                x = y
            if float(np.max(np.abs(x - before))) < 1e-10:
                break
    if not all(contains(r, x, -1e-6) for r in convex):
        return None  # empty intersection: the projections did not meet
    if any(contains(b, x, -margin) for b in balls_out):
        return None  # the nearest point of the convex part is too close to (or in) a ball to avoid
    return x


def bounding_box(regions: tuple[Region | None, ...], dim: int) -> tuple[tuple[float, float], ...] | None:
    """Per axis, the smallest and largest finite bound of the regions (``None`` when no axis has one)."""
    lows = [math.inf] * dim
    highs = [-math.inf] * dim
    for axis, b in _finite_bounds(regions):
        lows[axis] = min(lows[axis], b)
        highs[axis] = max(highs[axis], b)
    if all(math.isinf(lo) for lo in lows):
        return None
    return tuple((lo, hi) if math.isfinite(lo) else (0.0, 0.0) for lo, hi in zip(lows, highs))
