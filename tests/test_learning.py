"""Evidence that CRM learns: SAC-CRM vs the cross-product SAC baseline on the toy domain.

Half-Cheetah task 1 (go to B, then back and forth between A and B, 1000 per
round trip) on the 1D point mass. Both methods get the same budget, network,
seeds and settings. Training episodes are cut at 200 steps (more starts in
[A, B], fewer steps stuck far away); evaluation uses the task's own
1000-step episodes. The settings (learning rate 1e-3, tau 0.02, 64x64
networks) were chosen on seed 1 and kept for every seed and both methods;
benchmarks/README.md lists the runs.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import pytest

from rmdsl.compiler.shipped import resolve_task
from rmdsl.learners import evaluate, make_config, train
from rmdsl.learners.factory import build_env, load_model
from rmdsl.learners.resolved_run import ResolvedRun

BUDGET = 8_000
SETTINGS = {
    "task": "rmdsl/Point1D-Task1-v0",
    "algo": "sac",
    "total_steps": BUDGET,
    "net_arch": [64, 64],
    "learning_rate": 1e-3,
    "tau": 0.02,
    "learning_starts": 500,
    "max_episode_steps": 200,
    "eval_every": 0,
    "checkpoint_every": 0,
    "progress": False,
}


def _final_eval(tmp_path: Path, method: str, seed: int) -> dict:
    out = Path(tmp_path) / f"{method}-{seed}"
    config = make_config(SETTINGS, {"method": method, "seed": seed})
    result = train(config, out)
    assert result.steps == BUDGET, (method, seed, result.steps)  # in a worker: no assertion rewriting
    task_config = make_config(SETTINGS, {"method": method, "seed": seed, "max_episode_steps": 1000})
    task = resolve_task(task_config.task)
    env = build_env(ResolvedRun.resolve(task_config, task), shaped=False)
    model = load_model(ResolvedRun.resolve(task_config, task), out / "final_model.zip", env)
    return evaluate(model, env, episodes=3, seed=1000 + seed)


SEEDS = (0, 1, 2)


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("learning")
    runs = [(m, s) for m in ("crm", "cross") for s in SEEDS]
    # The suite runs on one core; these six runs (seeded, one torch thread each as training sets it, so a
    # run's result does not depend on the process it runs in) take the machine's idle cores too.
    workers = min(len(runs), len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
        return dict(zip(runs, pool.map(_final_eval, [tmp] * len(runs), *zip(*runs))))


@pytest.mark.parametrize("seed", SEEDS)
def test_sac_crm_makes_at_least_five_round_trips(results, seed):
    crm = results[("crm", seed)]
    assert crm["mean_completions"] >= 5, crm  # per 1000-step episode


def test_cross_product_baseline_is_clearly_below(results):
    crm = [results[("crm", s)]["mean_completions"] for s in SEEDS]
    cross = [results[("cross", s)]["mean_completions"] for s in SEEDS]
    # Same budget, settings and seeds; the baseline may solve a lucky seed,
    # but on average it is far behind.
    assert sum(cross) <= sum(crm) / 2, (crm, cross)
    assert sum(1 for c, x in zip(crm, cross) if x < c / 2) >= 2, (crm, cross)
