"""Box regions (a conjunction of position thresholds, e.g. a maze's room) against their definitions.

The reference for every geometric answer is the proposition's own compiled
predicate, evaluated on sampled positions: which positions lie in the box, how
far the nearest of them is, and where it is.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import rmdsl
from rmdsl.compiler.label_plan import General
from rmdsl.compiler.regions import (
    Box,
    Interval,
    bounding_box,
    contains,
    nearest_point,
    proposition_regions,
    region_distance,
    regions_scale,
)
from rmdsl.compiler.task import parse_and_compile
from tests.conftest import TASKS

XY = ("x", "y")


def _task(props: str):
    """A 2D point-mass task over the given ``prop`` lines (the last one defined is the spec)."""
    first = props.splitlines()[-1].split()[1]
    text = f"""task t "box regions"
env "rmdsl/PointMass2D-v0"
point A = (1, 2)
{props}
spec {first}
reward complete 1
"""
    return parse_and_compile(text, "t.rm")


def _region(props: str):
    """The task and the region of its spec's proposition (the last one defined)."""
    task = _task(props)
    k = task.label_plan.propositions.index(props.splitlines()[-1].split()[1])
    return task, proposition_regions(task.label_plan, XY)[k]


def _entry(task, props: str):
    return task.label_plan.entries[task.label_plan.propositions.index(props.splitlines()[-1].split()[1])]


@pytest.mark.parametrize("props, box", [
    ("prop room = x >= -2.5 & x <= -0.5 & y >= 0.5 & y <= 2.5", ((-2.5, -0.5), (0.5, 2.5))),
    ("prop room = -2.5 <= x <= -0.5 & 0.5 < y", ((-2.5, -0.5), (0.5, math.inf))),
    ("prop room = 1 > x & y >= -1 & x >= -3 & x <= 0", ((-3.0, 0.0), (-1.0, math.inf))),
    ("prop in_x = x >= 0 & x <= 1\nprop in_y = y <= 4\nprop room = in_x & in_y", ((0.0, 1.0), (-math.inf, 4.0))),
])
def test_conjunctions_of_position_thresholds_are_boxes(props, box):
    task, region = _region(props)
    entry = _entry(task, props)
    assert isinstance(entry, General) and entry.box == box
    assert region == Box(tuple(lo for lo, _ in box), tuple(hi for _, hi in box))


@pytest.mark.parametrize("props, expected", [
    ("prop p = x >= 0 & x <= 1", Interval(0, 0.0, 1.0)),                # one axis: the interval it is
    ("prop p = -1 <= y <= 3", Interval(1, -1.0, 3.0)),
    ("prop p = x >= 0 | y >= 0", None),                                  # a union is no box
    ("prop p = x >= 0 & x_velocity > 0", None),                         # a velocity is no position
    ("prop p = x >= 0 & !(y >= 0)", None),
    ("prop p = x >= 2 & x <= 1 & y >= 0", None),                         # empty
    ("prop p = x >= 0 & near(A, 1)", None),                              # a box and a disc: not one region here
    ("prop p = x + y >= 0 & x <= 1", None),
])
def test_other_shapes_are_not_boxes(props, expected):
    _, region = _region(props)
    assert region == expected


def test_the_maze_rooms_are_boxes():
    task = rmdsl.load_task(TASKS / "point_maze/task1.rm")
    rooms = proposition_regions(task.label_plan, XY)
    assert rooms == (Box((-2.5, -2.5), (-0.5, -0.5)), Box((0.5, 0.5), (2.5, 2.5)))
    assert bounding_box(rooms, 2) == ((-2.5, 2.5), (-2.5, 2.5))
    assert regions_scale(rooms) == 5.0


boxes = st.tuples(
    st.floats(-3, 3), st.floats(0.05, 3), st.floats(-3, 3), st.floats(0.05, 3), st.booleans(), st.booleans(),
).map(lambda t: (t[0], t[0] + t[1] if t[4] else math.inf, t[2], t[2] + t[3] if t[5] else math.inf))


def _box_task(b):
    xlo, xhi, ylo, yhi = b
    parts = [f"x >= {xlo!r}", f"y >= {ylo!r}"] + ([f"x <= {xhi!r}"] if math.isfinite(xhi) else []) \
        + ([f"y <= {yhi!r}"] if math.isfinite(yhi) else [])
    return _region("prop p = " + " & ".join(parts))


GRID = 0.05


@settings(max_examples=40, deadline=None)
@given(boxes, st.lists(st.tuples(st.floats(-6, 6), st.floats(-6, 6)), min_size=1, max_size=8))
def test_distance_membership_and_nearest_point_match_the_predicate(b, points):
    task, region = _box_task(b)
    assert isinstance(region, Box)
    pred = _entry(task, "prop p").predicate
    # The positions the predicate holds at, on a grid over the plane around the box.
    axis = np.arange(-8.0, 8.0 + GRID / 2, GRID)
    grid = np.array(list(itertools.product(axis, axis)))
    inside = np.asarray(pred.fn({"x": grid[:, 0], "y": grid[:, 1]}), dtype=bool)
    held = grid[inside]
    positions = np.asarray(points, dtype=float)
    got = region_distance(region, positions)
    want = np.sqrt(((positions[:, None, :] - held[None, :, :]) ** 2).sum(axis=2)).min(axis=1)
    np.testing.assert_allclose(got, want, atol=2 * GRID)
    for p, d in zip(positions, got):
        holds = bool(pred.fn({"x": float(p[0]), "y": float(p[1])}))
        # contains() tolerates 1e-9 at a border (as for intervals): compare away from it.
        if contains(region, p, 1e-6) or d > 1e-6:
            assert contains(region, p) == holds
        q = nearest_point((region,), (), p)
        assert q is not None and bool(pred.fn({"x": float(q[0]), "y": float(q[1])}))
        assert float(np.linalg.norm(q - p)) == pytest.approx(d, abs=1e-9)
        deep = nearest_point((region,), (), p, margin=0.02)
        assert deep is not None and contains(region, deep, 0.02 - 1e-9)


def test_a_box_to_avoid_is_refused_not_ignored():
    _, room = _region("prop p = x >= 0 & x <= 1 & y >= 0 & y <= 1")
    assert nearest_point((), (room,), np.array([0.5, 0.5])) is None


def test_geometry_shaping_on_the_maze_leads_from_room_to_room():
    from rmdsl.learners.geometry_shaping import GeometryPotential

    task = rmdsl.load_task(TASKS / "point_maze/task1.rm")
    geo = GeometryPotential.for_task(task, "rmdsl/PointMass2D-v0", 1.0, 0.99)
    start = np.array([[-1.5, 1.5, 0.0, 0.0]])  # the top-left room: [position, velocity] as the point mass observes
    # In the first state the bottom-left room is next, 2 below; then the top-right room, 2 to the right.
    assert geo.distances(np.array([0]), start)[0] == pytest.approx(2.0)
    assert geo.distances(np.array([1]), start)[0] == pytest.approx(2.0)
