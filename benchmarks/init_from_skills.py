"""Steps to solved on the 1D point mass: SAC-CRM from scratch vs seeded from a skill run (issue 21 item 3).

Trains (or resumes) the point1d skill (``--skill-steps``), then, for one task
and one seed, the same SAC-CRM run (the toy settings of
``tests/test_learning.py``) from scratch and seeded with
``init_from_skills`` (with and without critic pre-training, and with the
cloning kept up while it fine-tunes, ``init_bc_keep_steps``), evaluated every
``--eval-every`` steps. Prints per variant the first evaluation that meets
the solved criterion (:mod:`rmdsl.runs.solved`), how many of the
evaluations from then on still meet it, and the last one. A seeded run's
steps include its demonstration episodes (they are its first steps); the
skill's own steps are printed apart (they count once for every task of the
domain). Runs that exist are kept (run it again after a stop to finish).

    python benchmarks/init_from_skills.py --out /tmp/init-bench
    python benchmarks/init_from_skills.py --task rmdsl/Point1D-Task1-v0 --steps 8000
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rmdsl.compiler.shipped import resolve_task
from rmdsl.learners import make_config, train
from rmdsl.learners.skills import train_skill
from rmdsl.runs.run_dir import CONFIG, FINAL_MODEL, RunDir, read_progress
from rmdsl.runs.skill_config import make_skill_config
from rmdsl.runs.solved import is_solved

#: The toy settings of tests/test_learning.py, with periodic evaluations.
TOY = {"algo": "sac", "method": "crm", "net_arch": [64, 64], "learning_rate": 1e-3, "tau": 0.02,
       "learning_starts": 500, "max_episode_steps": 200, "checkpoint_every": 0, "progress": False}


def skill_run(out: Path, steps: int, seed: int) -> Path:
    run = out / "skill1d"
    if not (run / CONFIG).exists():
        train_skill(make_skill_config({"skill": "point1d", "total_steps": steps, "seed": seed, "progress": False}), run)
    elif read_progress(RunDir(run)).steps < steps or not (run / FINAL_MODEL).exists():
        train_skill(None, run, resume=True, total_steps=steps, progress=False)
    return run


def task_run(out: Path, name: str, settings: dict) -> Path:
    run = out / name
    if (run / FINAL_MODEL).exists():
        return run
    if (run / CONFIG).exists():
        train(make_config(settings), run, resume=True)
    else:
        train(make_config(settings), run)
    return run


def summary(run: Path, task: str, episodes: int) -> str:
    repeating = not resolve_task(task).machine.terminal
    rows = RunDir(run).read_rows("eval.csv")
    solved = [is_solved(float(r["min_completions"]), float(r["successes"]), repeating, episodes) for r in rows]
    steps = [int(r["step"]) for r in rows]
    if True not in solved:
        return f"not solved by {steps[-1] if steps else 0} ({len(rows)} evaluations)"
    first = solved.index(True)
    kept = sum(solved[first:])
    return (f"first solved at {steps[first]}; solved at {kept} of the {len(solved) - first} evaluations from then "
            f"on; last ({steps[-1]}): {'solved' if solved[-1] else 'not solved'}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/init-from-skills-benchmark"))
    parser.add_argument("--task", default="rmdsl/Point1D-Task3-v0")
    parser.add_argument("--steps", type=int, default=6000)
    parser.add_argument("--skill-steps", type=int, default=2500)
    parser.add_argument("--eval-every", type=int, default=500)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--critic-steps", type=int, default=2000)
    parser.add_argument("--keep-steps", type=int, default=3000, help="init_bc_keep_steps of the seeded-keep variant")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--variants", default="scratch,seeded,seeded-critic,seeded-keep")
    args = parser.parse_args()
    skill = skill_run(args.out, args.skill_steps, args.seed)
    base = dict(TOY, task=args.task, total_steps=args.steps, seed=args.seed, eval_every=args.eval_every,
                eval_episodes=args.eval_episodes)
    variants = {
        "scratch": base,
        "seeded": dict(base, init_from_skills=str(skill), init_critic_steps=0),
        "seeded-critic": dict(base, init_from_skills=str(skill), init_critic_steps=args.critic_steps),
        "seeded-keep": dict(base, init_from_skills=str(skill), init_critic_steps=args.critic_steps,
                            init_bc_keep_steps=args.keep_steps),
    }
    label = args.task.split("/")[-1]
    print(f"{args.task}, seed {args.seed}, {args.steps} steps; the skill: {args.skill_steps} steps ({skill})")
    for name in args.variants.split(","):
        # A folder per setting varied here, so that a run is never reused under another meaning.
        folder = {"seeded": "seeded-nocritic", "seeded-critic": f"seeded-critic{args.critic_steps}",
                  "seeded-keep": f"seeded-critic{args.critic_steps}-keep{args.keep_steps}"}.get(name, name)
        run = task_run(args.out, f"{label}-{folder}-{args.seed}", variants[name])
        print(f"  {folder:18} {summary(run, args.task, args.eval_episodes)}", flush=True)


if __name__ == "__main__":
    main()
