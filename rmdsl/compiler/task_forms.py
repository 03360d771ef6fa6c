"""The three forms of a task, the rewards each pays, and the reward machine a spec means.

A task gives either a temporal specification (``spec``) or an explicit
``machine`` block, and a spec ending in ``forever(...)`` is a form of its own
(:func:`task_form`). A spec's meaning as a reward machine:

* a plain spec (LTLf with ``then``/``either``): the episode terminates when the
  trace first satisfies the spec, paying ``reward complete``; it also
  terminates (paying ``reward fail``) once the spec can no longer be satisfied
  (:func:`goal_machine`);
* ``forever(body)`` or ``g1 then ... then forever(body)``: each time the body is
  completed, ``reward cycle`` is paid and the body starts again from the next
  step; the machine never terminates on its own (:func:`loop_machine`);
* every other step pays ``reward step`` (e.g. the control penalty).

``reward`` kinds the task's form never pays are errors, not silently ignored
(:data:`REWARD_KINDS`, :func:`unpaid_reward`): ``cycle`` needs a spec ending
in ``forever(...)``, ``complete`` one without, and a machine block takes only
``reward step`` (the default of its edges).
"""

from __future__ import annotations

from rmdsl.automaton.machine import Edge, Reward, RewardMachine
from rmdsl.compiler.ltlf import is_propositional
from rmdsl.errors import MachineError
from rmdsl.syntax import ast

#: Which ``reward`` kinds each form of task pays; any other is an error, since
#: it would be silently ignored.
REWARD_KINDS = {
    "spec": ("complete", "step", "fail", "env_end"),
    "forever": ("cycle", "step", "fail", "env_end"),
    "machine": ("step", "env_end"),
}


def task_form(spec: ast.SpecStmt | None) -> str:
    """``spec``, ``forever`` (a spec ending in ``forever(...)``) or ``machine`` (no spec: a machine block)."""
    if spec is None:
        return "machine"
    return "spec" if forever_parts(spec.formula) is None else "forever"


def forever_parts(formula: ast.Formula) -> tuple[ast.Formula | None, ast.Formula] | None:
    """The goals before a spec's ``forever(...)`` (``None``: none) and the body it repeats; ``None`` for a plain spec.

    A propositional body ``forever(g)`` means reaching ``g`` again and again,
    so it is returned as the one-step sequence ``then(g)``.
    """
    prefix: ast.Formula | None = None
    if isinstance(formula, ast.Forever):
        body = formula.body
    elif isinstance(formula, ast.Then) and isinstance(formula.steps[-1], ast.Forever):
        body = formula.steps[-1].body
        # The steps before forever(...) are goals to reach, even if only one.
        prefix = ast.Then(formula.steps[:-1], span=formula.span)
    else:
        return None
    if is_propositional(body):
        body = ast.Then((body,), span=body.span)
    return prefix, body


def goal_machine(dfa: RewardMachine, rewards: dict[str, Reward]) -> RewardMachine:
    """Turns a spec DFA into the task machine: stop on success or failure."""
    success = [u for u in dfa.states if u in dfa.accepting]
    failure = [u for u in dfa.terminal if u not in dfa.accepting]
    live = [u for u in dfa.states if u not in dfa.accepting and u not in dfa.terminal]
    index = {u: i for i, u in enumerate(live)}
    ok, bad = len(live), len(live) + 1
    edges = []
    for e in dfa.edges:
        if e.source not in index:
            continue
        if e.target in dfa.accepting:
            edges.append(Edge(index[e.source], ok, e.guard, rewards["complete"]))
        elif e.target in failure:
            edges.append(Edge(index[e.source], bad, e.guard, rewards["fail"]))
        else:
            edges.append(Edge(index[e.source], index[e.target], e.guard, rewards["step"]))
    if not live:
        raise MachineError("the spec is decided before the first step")
    names = tuple(f"u{i}" for i in range(len(live))) + ("done", "failed")
    return RewardMachine(
        propositions=dfa.propositions,
        num_states=len(live) + 2,
        initial=index[dfa.initial] if dfa.initial in index else 0,
        edges=tuple(edges),
        terminal=frozenset({ok, bad}),
        accepting=frozenset({ok}) if success else frozenset(),
        domain=dfa.domain,
        state_names=names,
    )


def loop_machine(first: RewardMachine | None, loop: RewardMachine, rewards: dict[str, Reward]) -> RewardMachine:
    """The machine of ``first then forever(loop)``: restart the body after each cycle."""
    parts = ([first] if first is not None else []) + [loop]
    for m in parts:
        if m.initial in m.terminal:
            raise MachineError("a part of the spec is decided before its first step (e.g. `forever(false)`)")
    offsets: list[dict[int, int]] = []
    count = 0
    for m in parts:
        live = [u for u in m.states if u not in m.accepting and u not in m.terminal]
        offsets.append({u: count + i for i, u in enumerate(live)})
        count += len(live)
    bad = count
    edges: list[Edge] = []
    for k, m in enumerate(parts):
        idx = offsets[k]
        is_loop = k == len(parts) - 1
        restart = offsets[-1][loop.initial]
        for e in m.edges:
            if e.source not in idx:
                continue
            if e.target in m.accepting:
                reward = rewards["cycle"] if is_loop else rewards["step"]
                edges.append(Edge(idx[e.source], restart, e.guard, reward))
            elif e.target in m.terminal:
                edges.append(Edge(idx[e.source], bad, e.guard, rewards["fail"]))
            else:
                edges.append(Edge(idx[e.source], idx[e.target], e.guard, rewards["step"]))
    return RewardMachine(
        propositions=loop.propositions,
        num_states=count + 1,
        initial=offsets[0][parts[0].initial],
        edges=tuple(edges),
        terminal=frozenset({bad}),
        domain=loop.domain,
    )


def _task_form(spec: ast.SpecStmt | None) -> str:
    """``spec``, ``forever`` (a spec ending in ``forever(...)``) or ``machine``."""
    if spec is None:
        return "machine"
    f = spec.formula
    if isinstance(f, ast.Forever) or (isinstance(f, ast.Then) and isinstance(f.steps[-1], ast.Forever)):
        return "forever"
    return "spec"


def unpaid_reward(kind: str, form: str) -> tuple[str, str]:
    """The message and hint for a ``reward`` kind that the task's form never pays."""
    if form == "machine":
        return (
            f"'reward {kind}' does nothing in a task with a machine block: edges carry their own rewards",
            "write `reward R` on the edges; `reward step` sets the default of edges without one",
        )
    if kind == "cycle":
        return (
            "'reward cycle' is paid only by specs ending in forever(...); this spec has none",
            "use `reward complete` for the reward on satisfying the spec",
        )
    return (
        "'reward complete' is never paid: a spec ending in forever(...) never completes",
        "use `reward cycle` for the reward on each completed cycle",
    )
