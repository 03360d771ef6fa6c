"""What declared quantities cost on top of the built-in fast path (goal: ≤ 1.10× a bare HalfCheetah step).

Four environments take the same actions from the same start state, so they
simulate the same trajectory and the physics costs the same:

* ``bare``: ``HalfCheetah-v5`` (``gymnasium.make``, with the task's settings and time limit);
* ``built-in``: ``RewardMachineEnv`` of Half-Cheetah task 1, whose ``x`` is an
  ``info`` key (``tasks/domains/half_cheetah.domain``), read by the labeller's
  inlined thresholds;
* ``declared (body)``: the same task over ``quantity torso_x =
  body["torso"].x``, which rmdsl computes after every step (MuJoCo's forward
  kinematics for the state reached, then the body's position, into ``info``);
* ``declared (obs)``: the same with its propositions over ``quantity seen_x
  = obs[0]`` (the observation keeps the position first).

Timing blocks of the four alternate, their order rotating every round; the
figures are medians over the rounds of each block's time per step and of the
per-round ratios. Times are the thread's CPU time (other processes on a
shared machine do not count), with GC paused inside blocks as ``timeit``
does. Besides whole steps, the labelling work alone is timed on the infos of
a recorded trajectory: filling the declared quantity into ``info`` and
computing the valuation, against the built-in valuation.

For comparison, Reacher task 1 (a shipped domain whose position is the
fingertip body's) against a bare ``Reacher-v5``.

Exit status 1 if the median ratio of the declared (body) step to the bare
step misses the goal.

Usage: ``python benchmarks/declared_quantities_overhead.py [--rounds 40] [--steps 200]``.
"""

from __future__ import annotations

import argparse
import gc
import statistics
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from rmdsl.compiler.shipped import load_shipped
from rmdsl.envs import make_env
from rmdsl.envs.mujoco_warnings import route_mujoco_warnings

GOAL = 1.10
TASK_ID = "rmdsl/HalfCheetah-Task1-v0"
#: A shipped domain whose every quantity is declared from a body (the fingertip), for comparison.
REACHER_ID = "rmdsl/Reacher-Task1-v0"


def _variant(text: str, name: str, source: str, position: bool) -> str:
    """Half-Cheetah task 1 over ``quantity name = source`` instead of ``x`` (its position, and start, too)."""
    decl = f"quantity {name} = {source}\n" + (f"position {name}\n" if position else "")
    lines = []
    for line in text.splitlines():
        if line.startswith(("prop ", "start ") if position else "prop "):
            line = line.replace(" x ", f" {name} ")
        lines.append(line)
        if line.startswith("max_steps"):
            lines.append(decl)
    return "\n".join(lines) + "\n"


def _block(env, actions: np.ndarray) -> float:
    """CPU seconds of this thread per step over ``actions`` (GC paused)."""
    step = env.step
    gc.collect()
    gc.disable()
    try:
        t = time.thread_time()
        for a in actions:
            step(a)
        return (time.thread_time() - t) / len(actions)
    finally:
        gc.enable()


def whole_steps(rounds: int, steps: int, folder: Path) -> dict[str, list[float]]:
    task = load_shipped(TASK_ID)
    body = folder / "body.rm"
    body.write_text(_variant(task.source, "torso_x", 'body["torso"].x', position=True))
    obs = folder / "obs.rm"
    # An observation element cannot be placed: the start stays on x.
    obs.write_text(_variant(task.source, "seen_x", "obs[0]", position=False))
    envs = {
        "bare": gym.make(task.env_id, max_episode_steps=task.max_episode_steps, **task.env_kwargs),
        "built-in": make_env(TASK_ID),
        "declared (body)": make_env(body),
        "declared (obs)": make_env(obs),
    }
    assert envs["declared (body)"].adapter.reader.computes and not envs["built-in"].adapter.reader.computes
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (rounds, steps, 6))

    def start(r: int) -> None:
        # Every env from the built-in env's start draw: the same trajectory, the same physics cost.
        envs["built-in"].reset(seed=r)
        data = envs["built-in"].unwrapped.data
        for name, env in envs.items():
            if name != "built-in":
                env.reset(seed=r)
            env.unwrapped.set_state(data.qpos.copy(), data.qvel.copy())

    start(0)
    for env in envs.values():
        _block(env, actions[0][:100])  # warm up
    times: dict[str, list[float]] = {name: [] for name in envs}
    names = list(envs)
    for r in range(rounds):
        start(r)
        k = r % len(names)
        for name in names[k:] + names[:k]:
            times[name].append(_block(envs[name], actions[r]))
    for env in envs.values():
        env.close()
    return times


def reacher_steps(rounds: int, steps: int) -> list[float]:
    """Per-round ratios of a Reacher task 1 step (fingertip declared from its body) to a bare Reacher-v5 step."""
    wrapped = make_env(REACHER_ID)
    task = wrapped.task
    bare = gym.make(task.env_id, max_episode_steps=task.max_episode_steps, **task.env_kwargs)
    actions = np.random.default_rng(2).uniform(-1, 1, (rounds, steps, 2))
    ratios = []
    for r in range(rounds):
        wrapped.reset(seed=r)
        bare.reset(seed=r)
        data = wrapped.unwrapped.data
        bare.unwrapped.set_state(data.qpos.copy(), data.qvel.copy())
        pair = [bare, wrapped] if r % 2 == 0 else [wrapped, bare]
        t = {id(env): _block(env, actions[r]) for env in pair}
        ratios.append(t[id(wrapped)] / t[id(bare)])
    wrapped.close()
    bare.close()
    return ratios


def labelling_only(steps: int, folder: Path) -> dict[str, float]:
    """Per-step CPU time of the labelling work alone, on the infos of one recorded trajectory."""
    built_in = make_env(TASK_ID)
    declared = make_env(folder / "body.rm")
    built_in.reset(seed=0)
    declared.reset(seed=0)
    declared.unwrapped.set_state(built_in.unwrapped.data.qpos.copy(), built_in.unwrapped.data.qvel.copy())
    rng = np.random.default_rng(1)
    recorded = []
    for a in rng.uniform(-1, 1, (steps, 6)):
        recorded.append(built_in.step(a)[4])
    reader, labeller, plain = declared.adapter.reader, declared.labeller, built_in.labeller
    obs = np.zeros(17)
    out = {}
    for name, fn in (
        ("built-in valuation", lambda info: plain.info_valuation(info)),
        ("declared fill + valuation", lambda info: labeller.info_valuation(reader.fill(info, obs))),
    ):
        samples = []
        for _ in range(15):
            gc.disable()
            t = time.thread_time()
            for info in recorded:
                fn(info)
            samples.append((time.thread_time() - t) / len(recorded))
            gc.enable()
        out[name] = statistics.median(samples)
    built_in.close()
    declared.close()
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=40, help="rotating timing rounds (default 40)")
    parser.add_argument("--steps", type=int, default=200, help="steps per timing block (default 200, at most 1000)")
    args = parser.parse_args(argv)
    steps = min(args.steps, 1000)
    route_mujoco_warnings()  # MuJoCo 4's deprecation notes about Gymnasium's model files, not ours
    with tempfile.TemporaryDirectory() as tmp:
        times = whole_steps(args.rounds, steps, Path(tmp))
        labels = labelling_only(steps, Path(tmp))
    reacher = reacher_steps(max(6, args.rounds // 2), steps)
    bare = times["bare"]
    print(f"{TASK_ID}'s machine on HalfCheetah-v5, {args.rounds} rotating rounds of {steps} steps (thread CPU time)")
    print(f"    {'step':18s} {'us (median)':>12s} {'/ bare (median of rounds, quartiles)':>40s}")
    ratios = {}
    for name, ts in times.items():
        per_round = [t / b for t, b in zip(ts, bare)]
        ratios[name] = statistics.median(per_round)
        q1, _, q3 = statistics.quantiles(per_round, n=4)
        shown = "" if name == "bare" else f"{ratios[name]:.3f}  ({q1:.3f}..{q3:.3f})"
        print(f"    {name:18s} {statistics.median(ts) * 1e6:12.1f} {shown:>40s}")
    vs_built_in = statistics.median(
        [d / b for d, b in zip(times["declared (body)"], times["built-in"])])
    print(f"    declared (body) / built-in: {vs_built_in:.3f} (median of rounds)")
    bare_us = statistics.median(bare) * 1e6
    print("labelling alone, per step (recorded infos):")
    for name, t in labels.items():
        print(f"    {name:28s} {t * 1e6:6.2f} us  = {t * 1e6 / bare_us:.3f} of a bare step")
    q1, _, q3 = statistics.quantiles(reacher, n=4)
    print(f"{REACHER_ID} (every quantity declared from the fingertip body) / bare Reacher-v5: "
          f"{statistics.median(reacher):.3f} ({q1:.3f}..{q3:.3f}), {len(reacher)} alternating rounds")
    verdict = "PASS" if ratios["declared (body)"] <= GOAL else "FAIL"
    print(f"goal: declared (body) step <= {GOAL:.2f} x bare step: {ratios['declared (body)']:.3f}: {verdict}")
    return 0 if verdict == "PASS" else 1


if __name__ == "__main__":
    sys.exit(main())
