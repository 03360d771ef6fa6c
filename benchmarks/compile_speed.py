"""Compile times: two families, each with a goal.

Sequence with avoid (goal: < 0.1 s at length 10)::

    F(p1 & X F(p2 & X F(... p_n))) & G !z

For each length the formula is compiled several times in a fresh construction
and the median is reported, with the automaton size (expected n + 2: one state
per goal, the accepting "done, still avoiding z" state, and the rejecting
sink). Published peers on a similar machine: LTLf2DFA ~29 s and flloat > 90 s
at length 4 (as reported in the literature; not rerun here).

Nested thresholds over one quantity (goal: < 0.1 s at k = 32): a whole task
file, parsed and compiled, with ``prop p_i = x >= i`` for i < k and::

    spec F p0 & F p1 & ... & F p{k-1}

Without the implications ``p_i -> p_{i-1}`` among the predicates its automaton
tracks which thresholds were passed: 2**k states (12 propositions took
minutes). With them, the construction visits k + 2 states (how far x has got,
plus the initial one) and the minimal machine has 2: since ``p_{k-1}`` implies
every other threshold, the spec holds exactly once x reaches k - 1. Both
counts are asserted (the construction's by counting what it builds). Times
are the thread's CPU time, median of 5.

Exit status 1 if a goal is missed.
"""

from __future__ import annotations

import statistics
import sys
import time

import rmdsl

GOAL_SECONDS = 0.1
GOAL_LENGTH = 10


def sequence_formula(n: int) -> str:
    """The family's formula of length ``n``."""
    inner = f"p{n}"
    for i in range(n - 1, 0, -1):
        inner = f"p{i} & X F({inner})"
    return f"F({inner}) & G !z"


def time_compile(n: int, repeats: int = 5) -> tuple[float, int]:
    """Median seconds of ``compile_formula`` and the number of states."""
    text = sequence_formula(n)
    times = []
    states = 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        m = rmdsl.compile_formula(text)
        times.append(time.perf_counter() - t0)
        states = m.num_states
    return statistics.median(times), states


THRESHOLD_GOAL_K = 32
THRESHOLD_KS = (8, 16, 32)


def threshold_task(k: int) -> str:
    """The nested-threshold task file with ``k`` propositions."""
    props = "".join(f"prop p{i} = x >= {i}\n" for i in range(k))
    spec = " & ".join(f"F p{i}" for i in range(k))
    return f'task thresholds\nenv "HalfCheetah-v5"\n{props}spec {spec}\n'


def time_thresholds(k: int, repeats: int = 5) -> tuple[float, int, int]:
    """Median CPU seconds of parsing and compiling the task, its states, and the construction's states."""
    from rmdsl.compiler import ltlf

    text = threshold_task(k)
    built: list[int] = []
    real_build = ltlf.build_dfa

    def counting_build(*args, **kwargs):
        states, edges, accepting = real_build(*args, **kwargs)
        built.append(len(states))
        return states, edges, accepting

    times = []
    states = 0
    for _ in range(repeats):
        # The thread's CPU time: on the shared cores, wall time also counts
        # whatever else runs (it was 3x the CPU time in a loaded run).
        t0 = time.thread_time()
        task = rmdsl.parse_and_compile(text)
        times.append(time.thread_time() - t0)
        states = task.machine.num_states
    ltlf.build_dfa = counting_build
    try:
        rmdsl.parse_and_compile(text)
    finally:
        ltlf.build_dfa = real_build
    return statistics.median(times), states, built[-1]


def main() -> int:
    rmdsl.compile_formula("F a")  # load the parser once, outside the timings
    print(f"{'length':>6} {'states':>6} {'median s':>10}")
    result = {}
    for n in range(2, 21):
        seconds, states = time_compile(n)
        result[n] = seconds
        assert states == n + 2, (n, states)
        print(f"{n:>6} {states:>6} {seconds:>10.4f}")
    ok = result[GOAL_LENGTH] < GOAL_SECONDS
    print(f"length {GOAL_LENGTH}: {result[GOAL_LENGTH]:.4f} s (goal < {GOAL_SECONDS} s): {'PASS' if ok else 'FAIL'}")
    print(f"ratio to the goal: {result[GOAL_LENGTH] / GOAL_SECONDS:.2f}x of the budget")

    print()
    print("nested thresholds over x (whole task file, parse + compile)")
    print(f"{'k':>6} {'states':>6} {'built':>6} {'median s':>10}")
    thresholds = {}
    for k in THRESHOLD_KS:
        seconds, states, built = time_thresholds(k)
        thresholds[k] = seconds
        assert states == 2, (k, states)  # waiting, done: p_{k-1} implies the rest
        assert built == k + 2, (k, built)  # initial, then how far x has got (0..k)
        print(f"{k:>6} {states:>6} {built:>6} {seconds:>10.4f}")
    t = thresholds[THRESHOLD_GOAL_K]
    ok_thresholds = t < GOAL_SECONDS
    print(
        f"k = {THRESHOLD_GOAL_K}: {t:.4f} s (goal < {GOAL_SECONDS} s): {'PASS' if ok_thresholds else 'FAIL'}"
        f" ({t / GOAL_SECONDS:.2f}x of the budget)"
    )
    return 0 if ok and ok_thresholds else 1


if __name__ == "__main__":
    sys.exit(main())
