"""Zero-shot Half-Cheetah and Ant tasks from one goal-conditioned skill per domain (issue 21).

Trains (or resumes: run it again after a stop) the Half-Cheetah skill
(``--cheetah-steps``, at most 300k) and the Ant skill (``--ant-steps``, at
most 1M) with ``rmc skills``, then solves every shipped Half-Cheetah and Ant
task with ``rmc solve``'s composition, no further training, and prints per
task the completions per episode, the return, the successes and whether
the solved criterion (:mod:`rmdsl.runs.solved`) is met. The skill's steps
count once for all of its domain's tasks.

    python benchmarks/skills_zero_shot.py --out runs/skills-benchmark
    python benchmarks/skills_zero_shot.py --cheetah-steps 2000 --ant-steps 2000 --episodes 1   # a check that it runs
    python benchmarks/skills_zero_shot.py --domains half_cheetah --no-train   # the skill as trained so far

``--no-train`` evaluates each skill run as it stands (its final model, else
its newest checkpoint, :func:`rmdsl.learners.skills.load_skill`), e.g. while
``rmc skills`` still trains it in the background; the steps column is then
the checkpoint's.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rmdsl.compiler.skill_domains import SKILL_DOMAINS
from rmdsl.learners.composed import solve
from rmdsl.learners.skills import load_skill, train_skill
from rmdsl.runs.run_dir import CONFIG, RunDir, read_progress
from rmdsl.runs.skill_config import make_skill_config
from rmdsl.runs.solved import is_solved


def skill_run(domain: str, steps: int, out: Path, seed: int) -> Path:
    """The domain's skill run in ``out/DOMAIN``, trained to ``steps`` (resumed when it exists)."""
    run = out / domain
    if (run / CONFIG).exists():
        if read_progress(RunDir(run)).steps < steps or not (run / "final_model.zip").exists():
            train_skill(None, run, resume=True, total_steps=steps, progress=False)
    else:
        train_skill(make_skill_config({"skill": domain, "total_steps": steps, "seed": seed, "progress": False}), run)
    return run


def skill_steps(run: Path) -> int:
    """The steps the model :func:`load_skill` takes was trained for: the run's if finished, else its newest checkpoint's."""
    rundir = RunDir(run)
    if (run / "final_model.zip").exists():
        return read_progress(rundir).steps
    newest = rundir.checkpoint_dirs()
    return int(newest[0].name.split("-")[-1]) if newest else 0  # step-N


def most_steps(report: dict) -> str:
    """The machine state the episodes spent most of their steps in, and its share: where a composition stalls."""
    steps = report["visits"].steps_in()
    u = max(steps, key=steps.get)
    return f"{report['state_labels'][u]} ({100 * steps[u] / sum(steps.values()):.0f}%)"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/skills-benchmark"))
    parser.add_argument("--cheetah-steps", type=int, default=300_000)
    parser.add_argument("--ant-steps", type=int, default=1_000_000)
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--domains", nargs="+", choices=("half_cheetah", "ant"), default=["half_cheetah", "ant"])
    parser.add_argument("--no-train", action="store_true", help="evaluate the skill runs as they stand")
    args = parser.parse_args()
    print(f"{'task':28} {'steps':>8} {'completions':>12} {'min':>4} {'return':>9} {'successes':>9}  solved  "
          "most steps in")
    budgets = {"half_cheetah": min(args.cheetah_steps, 300_000), "ant": min(args.ant_steps, 1_000_000)}
    for domain in args.domains:
        if args.no_train:
            skill = load_skill(args.out / domain)
            steps = skill_steps(args.out / domain)
        else:
            steps = budgets[domain]
            skill = load_skill(skill_run(domain, steps, args.out, args.seed))
        for task in SKILL_DOMAINS[domain].task_ids:
            r = solve(task, skill, skill.domain, args.episodes, seed=12345)
            solved = is_solved(r["min_completions"], r["successes"], r["repeating"], args.episodes)
            successes = "-" if r["repeating"] else f"{r['successes']}/{args.episodes}"
            where = most_steps(r)
            print(f"{task:28} {steps:>8} {r['mean_completions']:>12.2f} {r['min_completions']:>4} "
                  f"{r['mean_return']:>9.1f} {successes:>9}  {'yes' if solved else 'no ':6}  {where}", flush=True)


if __name__ == "__main__":
    main()
