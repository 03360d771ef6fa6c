"""``rmc env``: run a task's environment with random actions and show what the machine does.

Prints, per episode, the start (position quantities, labels, machine state),
every label event (propositions becoming true or false), every machine state
change (and every step paying a positive constant reward) with its reward, and
how the episode ended (terminated or truncated, return, completions = steps
with a positive constant reward); then a summary. ``--quiet`` prints only the
episode ends and the summary.
"""

from __future__ import annotations

import argparse
from collections import Counter

from rmdsl.cli.argtypes import nonempty
from rmdsl.errors import RmdslError


def register(sub) -> None:
    """Adds the ``env`` subcommand."""
    p = sub.add_parser(
        "env",
        help="run a task's environment with random actions and trace labels, machine states and rewards",
        description=(
            "Build the reward-machine environment of a task file or a registered rmdsl id "
            "(e.g. rmdsl/Point1D-Task1-v0), take random actions and print the label events, "
            "machine transitions, rewards and episode ends."
        ),
    )
    p.add_argument("task", type=nonempty, metavar="TASK_OR_ID", help="a task file (.rm) or a registered id such as rmdsl/Ant-Task3-v0")
    p.add_argument("--steps", default="2000", help="number of environment steps, e.g. 2000 or 1e4 (default 2000)")
    p.add_argument("--seed", default="0", help="seed of the first reset and of the actions, 0 to 2147483647 (default 0)")
    p.add_argument("--env-id", metavar="OVERRIDE", help="run on another environment, e.g. rmdsl/PointMass1D-v0")
    p.add_argument("--quiet", action="store_true", help="print only the episode ends and the summary")
    p.set_defaults(run=run)


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def _position(info: dict, keys: dict[str, str]) -> str:
    parts = [f"{q}={_fmt(float(info[k]))}" for q, k in keys.items() if k in info]
    return " ".join(parts)


def run(args: argparse.Namespace) -> int:
    from rmdsl.runs.config import MAX_SEED, MAX_STEPS
    from rmdsl.runs.rules import Rule, check_value

    args.steps = check_value(args.steps, Rule("int", low=0, high=MAX_STEPS), "--steps")
    args.seed = check_value(args.seed, Rule("int", low=0, high=MAX_SEED), "--seed")
    if args.env_id is not None and not args.env_id.strip():
        # An empty override would silently fall back to the task's own environment.
        raise RmdslError("--env-id must name an environment, e.g. rmdsl/PointMass1D-v0; got an empty string")
    from rmdsl.envs.factory import make_env

    env = make_env(args.task, env_id=args.env_id)
    try:
        return _trace(env, args)
    finally:
        env.close()


def _trace(env, args: argparse.Namespace) -> int:
    task, machine, tables = env.task, env.machine, env.tables
    name = machine.state_label
    out = print
    verbose = not args.quiet
    env.action_space.seed(args.seed)
    # The position quantities (declared ones too, e.g. a fingertip's tip_x), where the env reads them.
    positions = {q: env.quantity_keys[q] for q in env.adapter.position if q in env.quantity_keys}
    out(
        f"task {task.name} on {env.adapter.env_id}: {machine.num_states} states, "
        f"propositions {', '.join(machine.propositions) or '-'}; "
        f"{args.steps} random steps, seed {args.seed}, time limit {task.max_episode_steps}"
    )

    reached: Counter[int] = Counter()
    episodes = terminated_eps = truncated_eps = 0
    total = 0.0
    total_completions = 0
    steps_done = 0

    def start_episode(seed=None):
        nonlocal episodes
        _, info = env.reset(seed=seed)
        episodes += 1
        reached[info["rm_state"]] += 1
        if verbose:
            labels = "{" + ", ".join(info["rm_labels"]) + "}"
            pos = _position(info, positions)
            out(f"episode {episodes}: start {pos + ' ' if pos else ''}labels {labels}, state {name(info['rm_state'])}")
        return frozenset(info["rm_labels"])

    labels = start_episode(args.seed)
    ep_return, ep_steps, completions = 0.0, 0, 0
    open_episode = True
    for step in range(1, args.steps + 1):
        _, reward, terminated, truncated, info = env.step(env.action_space.sample())
        steps_done = step
        ep_steps += 1
        ep_return += reward
        total += reward
        u, u2, vid = info["rm_state"], info["rm_next_state"], info["rm_valuation"]
        reached[u2] += 1
        constant = float(tables.reward_constant[u, vid])
        if constant > 0:
            completions += 1
        now = frozenset(info["rm_labels"])
        if verbose and now != labels:
            events = [f"+{p}" for p in machine.propositions if p in now - labels]
            events += [f"-{p}" for p in machine.propositions if p in labels - now]
            pos = _position(info, positions)
            out(f"  step {ep_steps:5d}: {' '.join(events)}{'  (' + pos + ')' if pos else ''}")
        labels = now
        if verbose and (u2 != u or constant > 0):
            out(f"  step {ep_steps:5d}: {name(u)} -> {name(u2)}  reward {_fmt(reward)}")
        if terminated or truncated:
            if terminated:
                why = "machine reached a terminal state" if u2 in machine.terminal else "the environment terminated"
                terminated_eps += 1
                how = f"terminated ({why})"
            else:
                truncated_eps += 1
                how = "truncated (time limit)"
            total_completions += completions
            out(
                f"episode {episodes} {how} after {ep_steps} steps: return {_fmt(ep_return)}, "
                f"completions {completions}"
            )
            open_episode = False
            if step < args.steps:
                labels = start_episode()
                ep_return, ep_steps, completions = 0.0, 0, 0
                open_episode = True
    if open_episode and ep_steps:
        total_completions += completions
        out(
            f"episode {episodes} still running after {ep_steps} steps: return {_fmt(ep_return)}, "
            f"completions {completions}"
        )
    out("summary:")
    out(f"  steps {steps_done}, episodes {episodes} ({terminated_eps} terminated, {truncated_eps} truncated)")
    out(f"  total reward {_fmt(total)}, completions {total_completions}")
    visited = ", ".join(f"{name(s)}: {reached[s]}" for s in sorted(reached))
    out(f"  states reached (at resets and after steps): {visited}")
    never = [name(s) for s in range(machine.num_states) if s not in reached]
    if never:
        out(f"  states never reached: {', '.join(never)}")
    return 0
