"""The compiler's label plan: which shape each proposition gets, and that the shape means the predicate.

The plan is data for every labelling backend, so it is checked here on its
own: each :class:`Threshold` and :class:`Disc` is evaluated from its fields
alone (as a backend that never calls the compiled closure would) and compared
with the compiled predicate on values that include signed zeros, NaN and
infinities.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rmdsl.compiler.label_plan import Disc, General, Threshold
from rmdsl.compiler.task import parse_and_compile

TASK = """task probe "shapes"
env "Ant-v5"
point A = (2, 0)
point R = 0.8
point L = -1
prop t1 = 1 <= x
prop t2 = L > y
prop t3 = x > -1.5
prop t4 = x != 0
prop d1 = near(A, 0.8)
prop d2 = near(A, R)
prop d3 = near(A, -1)
prop g1 = -1 < x <= 1
prop g2 = dist(A) < 1 & !t1
prop g3 = 1 / x > 2
prop g4 = g3 | x_velocity < 0
prop g5 = x > 1 + 1
prop g6 = near(A, x)
spec F t1 & F t2 & F t3 & F t4 & F d1 & F d2 & F d3 & F g1 & F g2 & F g4 & F g5 & F g6
"""

SPECIAL = [0.0, -0.0, 1.0, -1.0, 2.0, -1.5, 1.2, 2.8, np.nan, np.inf, -np.inf]


@pytest.fixture(scope="module")
def plan():
    return parse_and_compile(TASK).label_plan


def test_each_proposition_gets_its_shape(plan):
    by_name = {e.proposition: e for e in plan.entries}
    assert [e.proposition for e in plan.entries] == list(plan.propositions)
    assert [e.index for e in plan.entries] == list(range(len(plan.entries)))
    assert (by_name["t1"].quantity, by_name["t1"].operator, by_name["t1"].constant) == ("x", ">=", 1.0)  # mirrored
    assert (by_name["t2"].quantity, by_name["t2"].operator, by_name["t2"].constant) == ("y", "<", -1.0)  # a 1D point
    assert (by_name["t3"].operator, by_name["t3"].constant) == (">", -1.5)  # a negated number
    assert all(isinstance(by_name[p], Threshold) for p in ("t1", "t2", "t3", "t4"))
    for p, r in (("d1", 0.8), ("d2", 0.8), ("d3", -1.0)):
        d = by_name[p]
        assert isinstance(d, Disc) and d.axes == ("x", "y") and d.centre == (2.0, 0.0) and d.radius == r
    assert by_name["d3"].radius_squared == -1.0  # a negative radius contains nothing
    assert all(isinstance(by_name[p], General) for p in ("g1", "g2", "g3", "g4", "g5", "g6"))
    assert by_name["g3"].divides and by_name["g4"].divides  # g4 divides through g3
    assert not by_name["g1"].divides and plan.divides
    assert plan.quantities == ("x", "x_velocity", "y")


def _by_shape(entry, values):
    """An entry's value from its data alone, by the semantics its docstring states."""
    if isinstance(entry, Threshold):
        return bool(entry.compare(values[entry.quantity], entry.constant))
    total = 0.0
    for q, c in zip(entry.axes, entry.centre):
        d = values[q] - c
        total = total + d * d
    return bool(total <= entry.radius_squared)


def test_shapes_mean_their_predicates(plan):
    rng = np.random.default_rng(0)
    shaped = plan.thresholds + plan.discs
    assert len(shaped) == 7
    for k in range(400):
        x, y = (rng.choice(SPECIAL) if rng.random() < 0.6 else rng.uniform(-4, 4) for _ in range(2))
        values = {"x": float(x), "y": float(y), "x_velocity": 0.0}
        for e in shaped:
            assert _by_shape(e, values) == bool(e.predicate.fn(values)), (e.proposition, values)


def test_general_entries_evaluate_by_their_compiled_predicate(plan):
    g = {e.proposition: e for e in plan.general}
    with np.errstate(divide="ignore"):
        assert g["g3"].predicate.fn({"x": np.float64(0.0)})  # 1 / +0 = inf > 2
        assert not g["g3"].predicate.fn({"x": np.float64(-0.0)})
    assert g["g1"].predicate.fn({"x": 1.0}) and not g["g1"].predicate.fn({"x": math.nan})


def test_the_plan_is_made_once_per_task():
    task = parse_and_compile(TASK)
    assert task.label_plan is task.label_plan
