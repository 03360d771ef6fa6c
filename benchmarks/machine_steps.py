"""Vectorised machine stepping: one million steps (goal: < 0.1 s).

Steps a batch of one million (state, valuation) pairs of the Half-Cheetah task 2
machine (5 states, 4 propositions, control-penalty reward terms) with
``MachineTables.step`` and compares, side by side in the same run, with the
pure-Python ``RewardMachine.step`` on a sample (scaled per step), so the ratio
is meaningful on a noisy machine. Exit status 1 if the goal is missed.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np

import rmdsl

GOAL_SECONDS = 0.1
N = 1_000_000
ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    task = rmdsl.load_task(ROOT / "tasks" / "half_cheetah" / "task2.rm")
    m = task.machine
    t = m.tables
    rng = np.random.default_rng(0)
    possible = np.flatnonzero(t.possible)
    states = rng.integers(0, m.num_states, N)
    vids = possible[rng.integers(0, len(possible), N)]
    terms = {"reward_ctrl": rng.normal(-0.3, 0.1, N)}
    vec_times, py_times = [], []
    sample = 20_000
    labels = [t.labels_of(int(v)) for v in vids[:sample]]
    info = {"reward_ctrl": -0.3}
    for _ in range(5):  # interleave the two measurements
        t0 = time.perf_counter()
        nxt, rew = t.step(states, vids, terms)
        vec_times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for u, lab in zip(states[:sample].tolist(), labels):
            m.step(u, lab, info)
        py_times.append((time.perf_counter() - t0) * (N / sample))
    # The tables must agree with the machine.
    for i in range(0, sample, 997):
        u2, r = m.step(int(states[i]), t.labels_of(int(vids[i])), {"reward_ctrl": float(terms["reward_ctrl"][i])})
        assert u2 == nxt[i] and abs(r - rew[i]) < 1e-9
    vec, py = statistics.median(vec_times), statistics.median(py_times)
    ok = vec < GOAL_SECONDS
    print(f"1M vectorised steps: {vec:.4f} s (goal < {GOAL_SECONDS} s): {'PASS' if ok else 'FAIL'}")
    print(f"pure-Python RewardMachine.step, scaled to 1M: {py:.2f} s; speed-up {py / vec:.0f}x")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
