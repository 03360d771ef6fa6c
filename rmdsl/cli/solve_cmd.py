"""``rmc solve``: run a task with a trained skill composed by its machine, with no training."""

from __future__ import annotations

import argparse
import sys

from rmdsl.cli.argtypes import nonempty


def register(sub) -> None:
    """Adds the ``solve`` subcommand."""
    p = sub.add_parser(
        "solve",
        help="solve a task zero-shot with a skill run",
        description=(
            "Run deterministic episodes of a task with the goal-conditioned skill of RUN (rmc skills), "
            "its goals picked by a planner over the compiled machine and the regions of its guards; "
            "report returns and completions as rmc eval does. Guards the geometry cannot express are refused."
        ),
    )
    p.add_argument("task", type=nonempty, help="task file (.rm) or registered id of the skill's domain")
    p.add_argument("--skills", required=True, type=nonempty, metavar="RUN", help="a skill run written by rmc skills")
    p.add_argument("--episodes", default="10", help="number of episodes, 1 to 1e6 (default: 10)")
    p.add_argument("--seed", default="12345", help="seed of the first episode (default: 12345)")
    p.add_argument("--step", metavar="N", help="use the skill's model of step N: a checkpoint's, or one kept by "
                                               "keep_models (default: its final model, else its newest checkpoint's)")
    p.add_argument("--video", type=nonempty, metavar="OUT.mp4", help="record the first episode to an MP4 file")
    p.add_argument("--trace", type=nonempty, metavar="OUT",
                   help="draw the machine with how often the episodes visited each state and edge "
                        "(.dot, .svg, .png or .pdf; all but .dot need Graphviz)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from rmdsl.cli.eval_cmd import check_trace_path, parse_step, prepare_video
    from rmdsl.runs.config import MAX_SEED
    from rmdsl.runs.rules import Rule, check_value
    from rmdsl.runs.solved import is_solved

    episodes = check_value(args.episodes, Rule("int", low=1, high=10**6), "--episodes")
    seed = check_value(args.seed, Rule("int", low=0, high=MAX_SEED), "--seed")
    step = parse_step(args.step)
    if args.trace:
        check_trace_path(args.trace)
    if args.video:
        prepare_video(args.video)
    from rmdsl.learners.composed import solve
    from rmdsl.learners.skills import load_skill

    skill = load_skill(args.skills, step)
    report = solve(args.task, skill, skill.domain, episodes, seed, video=args.video, trace=args.trace)
    solved = is_solved(report["min_completions"], report["successes"], report["repeating"], episodes)
    at = f" (its model of step {step})" if step is not None else ""
    print(f"task {args.task}: zero-shot with the {skill.domain.name} skill of {args.skills}{at}")
    print(f"  episodes:    {episodes}")
    print(f"  return:      mean {report['mean_return']:.1f}, min {report['min_return']:.1f}, max {report['max_return']:.1f}")
    print(f"  completions: mean {report['mean_completions']:.2f}, min {report['min_completions']} per episode")
    if not report["repeating"]:
        print(f"  successes:   {report['successes']} of {episodes}")
    print(f"  solved:      {'yes' if solved else 'no'} (rmdsl.runs.solved)")
    print(f"  steps by state: {steps_by_state(report['visits'], report['state_labels'])}")
    if args.video:
        print(f"  video:       {args.video}", file=sys.stderr)
    if args.trace:
        print(f"  trace:       {args.trace}", file=sys.stderr)
    return 0


def steps_by_state(visits, labels=None) -> str:
    """Where the episodes spent their steps, by machine state: ``u0 8% (entered 10×), u1 92% (entered 13×)``.

    A composed policy that stalls shows it here: the state it could not
    leave holds most of the steps. ``labels`` names the states as the
    machine's diagrams do (default ``u<index>``).
    """
    steps = visits.steps_in()
    total = sum(steps.values()) or 1
    name = (labels or {}).get
    return ", ".join(f"{name(u, f'u{u}')} {100 * n / total:.0f}% (entered {visits.states.get(u, 0)}\u00d7)"
                     for u, n in sorted(steps.items()))
