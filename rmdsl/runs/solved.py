"""When a run has solved its task: the criterion on one deterministic evaluation (a row of ``eval.csv``).

* A **repeating** task (no terminal machine state, e.g. Half-Cheetah 1–2,
  Ant 1–2) is solved at an evaluation in which every episode completes at
  least :data:`COMPLETIONS_GOAL` cycles (``min_completions``).
* A **terminating** task (Half-Cheetah 3–5, Ant 3) is solved at an
  evaluation in which at least :data:`SUCCESS_SHARE` of the episodes end in
  the machine's success state (``successes``; 4 of 5 by default).

``benchmarks/time_to_solve.py`` and the tuner's ``solved`` objective
(:mod:`rmdsl.tune.objective`) both read it from here.
"""

from __future__ import annotations

import math

__all__ = ["COMPLETIONS_GOAL", "SUCCESS_SHARE", "is_solved"]

#: Cycles every evaluation episode of a repeating task must complete.
COMPLETIONS_GOAL = 3
#: The share of evaluation episodes of a terminating task that must succeed.
SUCCESS_SHARE = 0.8


def is_solved(min_completions: float, successes: float, repeating: bool, episodes: int,
              completions: int = COMPLETIONS_GOAL, success_share: float = SUCCESS_SHARE) -> bool:
    """Whether one evaluation of ``episodes`` episodes meets the criterion of the module docstring.

    Args:
        min_completions: The fewest cycles any episode of the evaluation completed.
        successes: The episodes that ended in the success state.
        repeating: The task has no terminal machine state.
        episodes: Episodes per evaluation.
        completions: The cycles a repeating task needs.
        success_share: The share of episodes a terminating task needs.
    """
    if repeating:
        return min_completions >= completions
    return successes >= math.ceil(success_share * episodes - 1e-9)
