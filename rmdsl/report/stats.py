"""Interquartile mean and its stratified-bootstrap confidence interval, as ``rliable`` computes them.

Agarwal et al., "Deep Reinforcement Learning at the Edge of the Statistical
Precipice" (NeurIPS 2021), recommend the interquartile mean (IQM) of the
runs' scores with a 95% percentile confidence interval from a *stratified*
bootstrap: each bootstrap replicate resamples, with replacement, the runs of
every task separately (so every task keeps its number of runs), pools them
and computes the statistic. With one task this is the ordinary bootstrap over
seeds.

Definitions follow ``rliable`` exactly: its IQM is ``scipy.stats.trim_mean``
with ``proportiontocut=0.25`` over all pooled runs, which drops
``floor(n / 4)`` of the lowest and as many of the highest of ``n`` scores
and averages the rest (the middle 50% when ``n`` is a multiple of 4; with
fewer than 4 runs nothing is dropped and the IQM is the mean). The interval
is the percentile interval of the replicates. Written with numpy so that the
report needs neither scipy nor rliable.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

__all__ = ["DEFAULT_REPS", "iqm", "stratified_bootstrap_ci"]

#: Bootstrap replicates by default. rliable's examples use 2000 to 50000; 2000
#: puts the 2.5% quantile within about 0.4 percentage points of its value.
DEFAULT_REPS = 2000
#: Largest number of floats one block of replicates may hold (memory bound).
_BLOCK_FLOATS = 4_000_000


def iqm(scores: np.ndarray, axis: int = 0) -> np.ndarray:
    """Interquartile mean along ``axis``: the mean after dropping ``floor(n/4)`` scores at each end.

    Args:
        scores: Finite scores; ``n`` = their number along ``axis`` (at least 1).
        axis: The axis of the runs.

    Returns:
        The IQM, with ``axis`` removed (a float for a 1-D input).
    """
    x = np.sort(np.asarray(scores, dtype=float), axis=axis)
    n = x.shape[axis]
    if n == 0:
        raise ValueError("the IQM of no scores is undefined")
    k = n // 4  # scipy's trim_mean: int(0.25 * n) cut from each end
    return np.take(x, np.arange(k, n - k), axis=axis).mean(axis=axis)


def stratified_bootstrap_ci(
    scores_per_task: Sequence[np.ndarray],
    statistic: Callable[[np.ndarray, int], np.ndarray] = iqm,
    reps: int = DEFAULT_REPS,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A statistic of the pooled runs and its stratified-bootstrap percentile interval.

    Args:
        scores_per_task: One array per task, shape ``(runs_of_that_task, ...)``;
            the trailing dimensions (e.g. the points of a step grid) must agree,
            and the statistic is computed for each trailing index separately.
        statistic: ``f(pooled, axis)``: reduces the runs' axis (default: :func:`iqm`).
        reps: Bootstrap replicates.
        confidence: The interval's coverage, e.g. 0.95 for the 2.5% and 97.5% quantiles.
        seed: Seed of the resampling, so a report is the same every time.

    Returns:
        ``(point, low, high)``, each of the trailing shape (floats for 1-D inputs).
    """
    tasks = [np.asarray(s, dtype=float) for s in scores_per_task]
    if not tasks or any(len(s) == 0 for s in tasks):
        raise ValueError("every task needs at least one run")
    trailing = tasks[0].shape[1:]
    if any(s.shape[1:] != trailing for s in tasks):
        raise ValueError("the tasks' score arrays differ in their trailing dimensions")
    point = statistic(np.concatenate(tasks, axis=0), 0)
    rng = np.random.default_rng(seed)
    pooled_runs = sum(len(s) for s in tasks)
    per_rep = pooled_runs * max(1, int(np.prod(trailing, dtype=np.int64)))
    block = max(1, _BLOCK_FLOATS // per_rep)
    replicates = []
    done = 0
    while done < reps:
        m = min(block, reps - done)
        # Stratified: each task's runs are resampled among themselves.
        sample = np.concatenate([s[rng.integers(0, len(s), size=(m, len(s)))] for s in tasks], axis=1)
        replicates.append(statistic(sample, 1))
        done += m
    stats = np.concatenate(replicates, axis=0)
    tail = (1.0 - confidence) / 2.0 * 100.0
    low, high = np.percentile(stats, [tail, 100.0 - tail], axis=0)
    return point, low, high
