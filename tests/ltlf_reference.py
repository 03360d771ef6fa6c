"""A reference LTLf evaluator, written straight from the semantics.

Traces are finite, non-empty lists of sets of true propositions. Positions are
``0 .. n-1``. Everything here is a direct transcription of the definitions and
deliberately naive (exponential in places); it is the oracle the compiled
automata are tested against, so it must stay obviously correct rather than fast.

Plain LTLf (``pi, i |= f`` with ``n = len(pi)``):

* ``p``      iff ``p in pi[i]``
* ``X f``    iff ``i + 1 < n`` and ``pi, i+1 |= f``
* ``WX f``   iff ``i + 1 >= n`` or ``pi, i+1 |= f``
* ``F f``    iff some ``j in [i, n)`` has ``pi, j |= f``
* ``G f``    iff every ``j in [i, n)`` has ``pi, j |= f``
* ``f U g``  iff some ``j in [i, n)`` has ``pi, j |= g`` and ``pi, k |= f`` for all ``k in [i, j)``
* ``f R g``  iff every ``j in [i, n)`` has ``pi, j |= g`` or some ``k in [i, j)`` has ``pi, k |= f``

Sequencing forms, from their definitions (not from ``desugar``):

* ``Then(s1, ..., sk)`` at ``i``: the steps are achieved one after another,
  each strictly after the previous one, the first at some position ``>= i``.
  A propositional goal ``g`` followed by steps ``rest`` holds from ``i`` iff
  some ``j >= i`` has ``g`` true at ``j`` and ``rest`` holds from ``j + 1``
  (the empty sequence holds everywhere, even past the end; a non-empty one
  never holds past the end). A nested ``Then`` step is spliced in.
* ``Either(b1, ..., bm)`` followed by ``rest``: each branch is a goal or a
  ``Then`` whose first step is a goal ``g_b``. Branch ``b`` holds from ``i``
  iff some ``j >= i`` has ``g_b`` true at ``j``, no *other* branch's first
  goal is true anywhere in ``[i, j)``, and the remaining steps of ``b``
  followed by ``rest`` hold from ``j + 1``. The ``Either`` holds iff some
  branch does.
"""

from __future__ import annotations

from collections.abc import Sequence

from rmdsl.syntax import ast

Trace = Sequence[frozenset[str] | set[str]]


def is_propositional(f: ast.Formula) -> bool:
    """Whether ``f`` only uses constants, propositions and ``! & | -> <->``."""
    if isinstance(f, (ast.Const, ast.Prop)):
        return True
    if isinstance(f, ast.Not):
        return is_propositional(f.arg)
    if isinstance(f, (ast.And, ast.Or, ast.Implies, ast.Iff)):
        return is_propositional(f.left) and is_propositional(f.right)
    return False


def eval_prop(f: ast.Formula, labels: frozenset[str] | set[str]) -> bool:
    """Truth of a propositional formula in one valuation."""
    if isinstance(f, ast.Const):
        return f.value
    if isinstance(f, ast.Prop):
        return f.name in labels
    if isinstance(f, ast.Not):
        return not eval_prop(f.arg, labels)
    if isinstance(f, ast.And):
        return eval_prop(f.left, labels) and eval_prop(f.right, labels)
    if isinstance(f, ast.Or):
        return eval_prop(f.left, labels) or eval_prop(f.right, labels)
    if isinstance(f, ast.Implies):
        return (not eval_prop(f.left, labels)) or eval_prop(f.right, labels)
    if isinstance(f, ast.Iff):
        return eval_prop(f.left, labels) == eval_prop(f.right, labels)
    raise ValueError(f"not propositional: {f!r}")


def holds(f: ast.Formula, trace: Trace, i: int = 0) -> bool:
    """``trace, i |= f``."""
    n = len(trace)
    if n == 0:
        raise ValueError("LTLf traces are non-empty")
    if not 0 <= i < n:
        raise ValueError(f"position {i} outside the trace (length {n})")

    if isinstance(f, ast.Const):
        return f.value
    if isinstance(f, ast.Prop):
        return f.name in trace[i]
    if isinstance(f, ast.Not):
        return not holds(f.arg, trace, i)
    if isinstance(f, ast.And):
        return holds(f.left, trace, i) and holds(f.right, trace, i)
    if isinstance(f, ast.Or):
        return holds(f.left, trace, i) or holds(f.right, trace, i)
    if isinstance(f, ast.Implies):
        return (not holds(f.left, trace, i)) or holds(f.right, trace, i)
    if isinstance(f, ast.Iff):
        return holds(f.left, trace, i) == holds(f.right, trace, i)
    if isinstance(f, ast.Next):
        return i + 1 < n and holds(f.arg, trace, i + 1)
    if isinstance(f, ast.WeakNext):
        return i + 1 >= n or holds(f.arg, trace, i + 1)
    if isinstance(f, ast.Eventually):
        return any(holds(f.arg, trace, j) for j in range(i, n))
    if isinstance(f, ast.Always):
        return all(holds(f.arg, trace, j) for j in range(i, n))
    if isinstance(f, ast.Until):
        return any(
            holds(f.right, trace, j) and all(holds(f.left, trace, k) for k in range(i, j))
            for j in range(i, n)
        )
    if isinstance(f, ast.Release):
        return all(
            holds(f.right, trace, j) or any(holds(f.left, trace, k) for k in range(i, j))
            for j in range(i, n)
        )
    if isinstance(f, ast.Then):
        return holds_steps(list(f.steps), trace, i)
    if isinstance(f, ast.Either):
        return _holds_either(f, [], trace, i)
    raise ValueError(f"no LTLf meaning for {f!r}")


def _goal(f: ast.Formula) -> ast.Formula:
    if not is_propositional(f):
        raise ValueError(f"a sequence step must be a propositional goal, got {f!r}")
    return f


def holds_steps(steps: list[ast.Formula], trace: Trace, i: int) -> bool:
    """Whether the sequence ``steps`` is achieved from position ``i`` (``i`` may be ``len(trace)``)."""
    n = len(trace)
    if not steps:
        return True
    head, rest = steps[0], steps[1:]
    if isinstance(head, ast.Then):
        return holds_steps(list(head.steps) + rest, trace, i)
    if isinstance(head, ast.Either):
        return _holds_either(head, rest, trace, i)
    goal = _goal(head)
    return any(eval_prop(goal, trace[j]) and holds_steps(rest, trace, j + 1) for j in range(i, n))


def _branch(b: ast.Formula) -> tuple[ast.Formula, list[ast.Formula]]:
    steps = list(b.steps) if isinstance(b, ast.Then) else [b]
    return _goal(steps[0]), steps[1:]


def _holds_either(node: ast.Either, rest: list[ast.Formula], trace: Trace, i: int) -> bool:
    n = len(trace)
    branches = [_branch(b) for b in node.branches]
    for b, (goal, more) in enumerate(branches):
        others = [g for c, (g, _) in enumerate(branches) if c != b]
        for j in range(i, n):
            if not eval_prop(goal, trace[j]):
                continue
            if any(eval_prop(g, trace[k]) for g in others for k in range(i, j)):
                continue
            if holds_steps(more + rest, trace, j + 1):
                return True
    return False


def satisfies(f: ast.Formula, trace: Trace) -> bool:
    """``trace |= f`` (evaluation at position 0)."""
    return holds(f, trace, 0)
