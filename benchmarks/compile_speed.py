"""Compile time of the sequence-with-avoid family (goal: < 0.1 s at length 10).

    F(p1 & X F(p2 & X F(... p_n))) & G !z

For each length the formula is compiled several times in a fresh construction
and the median is reported, with the automaton size (expected n + 2: one state
per goal, the accepting "done, still avoiding z" state, and the rejecting
sink). Published peers on a similar machine: LTLf2DFA ~29 s and flloat > 90 s
at length 4 (as reported in the literature; not rerun here).

Exit status 1 if the length-10 goal is missed.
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
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
