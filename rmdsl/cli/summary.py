"""Human-readable summaries of tasks and machines."""

from __future__ import annotations

from rmdsl.automaton.machine import RewardMachine
from rmdsl.compiler.task_data import Task


def _fmt_value(v: float) -> str:
    return str(int(v)) if float(v).is_integer() else repr(v)


def machine_lines(m: RewardMachine) -> list[str]:
    """The states and edges of a machine, one per line."""
    n_term = len(m.terminal)
    lines = [
        f"machine: {m.num_states} states ({m.num_states - n_term} non-terminal, {n_term} terminal), "
        f"{len(m.edges)} edges, initial {m.state_label(m.initial)}"
    ]
    for u in m.states:
        tags = []
        if u == m.initial:
            tags.append("initial")
        if u in m.terminal:
            tags.append("terminal")
        if u in m.accepting:
            tags.append("accepting")
        lines.append(f"  {m.state_label(u)}" + (f" ({', '.join(tags)})" if tags else ""))
        for e in m.out_edges(u):
            guard = e.guard.to_formula(m.domain, order=m.propositions)
            lines.append(f"    --[{guard}]--> {m.state_label(e.target)}   reward {e.reward}")
    return lines


def task_summary(task: Task) -> str:
    """A multi-line summary of a compiled task."""
    lines = [f"task {task.name}: {task.description}" if task.description else f"task {task.name}"]
    if task.filename:
        lines.append(f"  file:        {task.filename}")
    kwargs = ", ".join(f"{k}={v!r}" for k, v in task.env_kwargs.items())
    lines.append(f"  env:         {task.env_id}" + (f" ({kwargs})" if kwargs else "") + f", time limit {task.max_episode_steps} steps")
    if task.env_info is None:
        lines.append("               (unknown to rmdsl: quantity names are checked when the env is made)")
    elif task.env_info.filename is None:
        lines.append("               (unknown to rmdsl: the declared names are checked when the env is made)")
    for q in task.declared_quantities.values():
        lines.append(f"  quantity:    {q.describe()}")
    if task.declared_quantities and task.env_info is not None and task.env_info.position:
        lines.append(f"  position:    {', '.join(task.env_info.position)}")
    for s in task.start:
        if s.distribution == "fixed":
            lines.append(f"  start:       {s.quantity} = {_fmt_value(s.low)}")
        else:
            lines.append(f"  start:       {s.quantity} ~ {s.distribution}({_fmt_value(s.low)}, {_fmt_value(s.high)})")
    if task.points:
        pts = ", ".join(
            f"{n} = {_fmt_value(c[0]) if len(c) == 1 else '(' + ', '.join(_fmt_value(x) for x in c) + ')'}"
            for n, c in task.points.items()
        )
        lines.append(f"  points:      {pts}")
    lines.append("  propositions:")
    for name, pred in task.predicates.items():
        lines.append(f"    {name} = {pred.source}")
    if task.constraints:
        lines.append("  constraints:")
        for c in task.constraints:
            lines.append(f"    [{c.origin}] {c.description}")
    lines += ["  " + line for line in machine_lines(task.machine)]
    return "\n".join(lines)
