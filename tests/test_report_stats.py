"""IQM and the stratified bootstrap against their definitions (rliable's, Agarwal et al. 2021)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rmdsl.report.stats import iqm, stratified_bootstrap_ci

SETTINGS = dict(deadline=None, max_examples=40)
scores = st.lists(st.floats(-1000, 1000, allow_nan=False, width=32), min_size=1, max_size=12)


def brute_iqm(xs: list[float]) -> float:
    """Drop the lowest and the highest score, one pair at a time, floor(n/4) times; average the rest."""
    rest = list(xs)
    for _ in range(len(xs) // 4):
        rest.remove(min(rest))
        rest.remove(max(rest))
    return sum(rest) / len(rest)


@settings(**SETTINGS)
@given(scores)
def test_iqm_is_the_trimmed_mean_of_its_definition(xs):
    assert iqm(np.array(xs)) == pytest.approx(brute_iqm(xs), rel=1e-9, abs=1e-9)


@settings(**SETTINGS)
@given(st.lists(st.integers(-50, 50), min_size=4, max_size=12).filter(lambda v: len(v) % 4 == 0))
def test_iqm_of_a_multiple_of_four_is_the_mean_of_the_middle_half(xs):
    n = len(xs)
    middle = sorted(xs)[n // 4 : 3 * n // 4]
    assert len(middle) == n // 2
    assert iqm(np.array(xs)) == pytest.approx(np.mean(middle))


def test_iqm_agrees_with_scipy_trim_mean_which_rliable_uses():
    stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(1)
    for n in range(1, 30):
        x = rng.normal(size=(n, 3))
        np.testing.assert_allclose(iqm(x, axis=0), stats.trim_mean(x, 0.25, axis=0))


def test_iqm_along_an_axis_is_per_column():
    x = np.array([[1.0, 10.0], [2.0, 20.0], [3.0, 30.0], [100.0, -5.0]])
    np.testing.assert_allclose(iqm(x, axis=0), [brute_iqm(list(x[:, 0])), brute_iqm(list(x[:, 1]))])


def exact_bootstrap(tasks: list[list[float]]) -> np.ndarray:
    """The IQM of every equally likely stratified resample (each task's runs resampled among themselves)."""
    per_task = [list(itertools.product(t, repeat=len(t))) for t in tasks]
    return np.array([brute_iqm([x for part in combo for x in part]) for combo in itertools.product(*per_task)])


small_task = st.lists(st.integers(-20, 20).map(float), min_size=1, max_size=3)


@settings(deadline=None, max_examples=25)
@given(st.lists(small_task, min_size=1, max_size=2))
def test_the_interval_is_the_exact_bootstraps_percentile_interval(tasks):
    # Enumerating every resample gives the bootstrap distribution itself; the Monte-Carlo
    # quantiles (4000 replicates, sd about 0.25 points at 2.5%) must lie within 1.5 points of it.
    exact = exact_bootstrap(tasks)
    point, lo, hi = stratified_bootstrap_ci([np.array(t) for t in tasks], reps=4000, seed=7)
    assert point == pytest.approx(brute_iqm([x for t in tasks for x in t]))
    for got, p in ((lo, 0.025), (hi, 0.975)):
        a, b = np.quantile(exact, [max(0.0, p - 0.015), min(1.0, p + 0.015)], method="inverted_cdf")
        assert a - 1e-9 <= got <= b + 1e-9, (tasks, p, got, a, b)


@settings(**SETTINGS)
@given(scores, st.integers(0, 2**31 - 1))
def test_the_interval_contains_the_estimate_and_is_deterministic(xs, seed):
    x = np.array(xs)
    point, lo, hi = stratified_bootstrap_ci([x], reps=500, seed=seed)
    assert lo - 1e-9 <= point <= hi + 1e-9
    again = stratified_bootstrap_ci([x], reps=500, seed=seed)
    assert (point, lo, hi) == again


def test_resampling_stays_within_each_task():
    # Each task constant: every stratified resample keeps three 0s and three 100s, so the
    # interval collapses onto the estimate; pooled resampling would spread from 0 to 100.
    point, lo, hi = stratified_bootstrap_ci([np.zeros(3), np.full(3, 100.0)], reps=2000, seed=0)
    assert point == lo == hi == 50.0
    pooled = stratified_bootstrap_ci([np.array([0.0, 0, 0, 100, 100, 100])], reps=2000, seed=0)
    assert pooled[1] < 50.0 < pooled[2]


def test_trailing_dimensions_are_separate_statistics():
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(4, 5)), rng.normal(size=(3, 5))
    point, lo, hi = stratified_bootstrap_ci([a, b], reps=300, seed=2)
    assert point.shape == lo.shape == hi.shape == (5,)
    for j in range(5):
        pj, lj, hj = stratified_bootstrap_ci([a[:, j], b[:, j]], reps=300, seed=2)
        assert pj == pytest.approx(point[j])
        assert lj <= pj <= hj
    with pytest.raises(ValueError):
        stratified_bootstrap_ci([np.zeros(0)])
