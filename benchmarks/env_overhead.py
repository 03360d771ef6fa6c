"""What the reward machine costs on top of the environment (goal: ≤ 1.10× a bare HalfCheetah step).

(a) A bare ``HalfCheetah-v5`` step against a ``RewardMachineEnv`` step (the
    Half-Cheetah task 1 machine around another HalfCheetah-v5), with the same
    actions from the same start state, so both simulate the same trajectory.
    Timing blocks of the two alternate (the order flips every round) and the
    figures are medians over the rounds; times are the thread's CPU time, so
    other processes on a shared machine do not count. Exit status 1 if the
    median of the per-round ratios misses the goal.
(b) 64 point masses running Half-Cheetah task 1 (``rmdsl/Point1D-Task1-v0``) in
    a ``RewardMachineVecEnv`` over a ``DummyVecEnv``: how much of a vector step
    is the batched machine and labelling (everything outside the inner
    ``DummyVecEnv.step_wait``), next to a ``DummyVecEnv`` of 64
    ``RewardMachineEnv`` (the machine stepped env by env).

Usage: ``python benchmarks/env_overhead.py [--rounds 15] [--steps 500]``.
"""

from __future__ import annotations

import argparse
import gc
import statistics
import sys
import time

import gymnasium as gym
import numpy as np

from rmdsl.envs import make_env
from rmdsl.envs.vec import make_vec_env

GOAL = 1.10
TASK_ID = "rmdsl/HalfCheetah-Task1-v0"
VEC_ID = "rmdsl/Point1D-Task1-v0"
N_VEC = 64


def _block(env, actions: np.ndarray) -> float:
    """CPU seconds of this thread per step over ``actions`` (GC paused, as in timeit).

    CPU time rather than wall time: on a shared machine other processes take
    the cores away for whole time slices, which wall time would count.
    """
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


def single_env(rounds: int, steps: int) -> dict:
    wrapped = make_env(TASK_ID)
    task = wrapped.task
    bare = gym.make(task.env_id, max_episode_steps=task.max_episode_steps, **task.env_kwargs)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (rounds, steps, 6))

    def start(r: int) -> None:
        # Both start from the same state (the wrapped env's start draw), so
        # they simulate the same trajectory and the physics costs the same.
        wrapped.reset(seed=r)
        bare.reset(seed=r)
        base = wrapped.unwrapped.data
        bare.unwrapped.set_state(base.qpos.copy(), base.qvel.copy())

    start(0)
    _block(bare, actions[0][:100])  # warm up
    _block(wrapped, actions[0][:100])
    t_bare, t_wrapped, ratios = [], [], []
    for r in range(rounds):
        start(r)
        pair = [(bare, t_bare), (wrapped, t_wrapped)]
        if r % 2:
            pair.reverse()
        for env, out in pair:
            out.append(_block(env, actions[r]))
        ratios.append(t_wrapped[-1] / t_bare[-1])
    bare.close()
    wrapped.close()
    return {
        "bare_us": statistics.median(t_bare) * 1e6,
        "wrapped_us": statistics.median(t_wrapped) * 1e6,
        "ratio": statistics.median(ratios),
        "ratio_of_medians": statistics.median(t_wrapped) / statistics.median(t_bare),
        "ratio_q": statistics.quantiles(ratios, n=4),
    }


class _Timed:
    """Accumulates the (thread CPU) time spent in a callable."""

    def __init__(self, fn):
        self.fn = fn
        self.seconds = 0.0

    def __call__(self, *args, **kwargs):
        t = time.thread_time()
        try:
            return self.fn(*args, **kwargs)
        finally:
            self.seconds += time.thread_time() - t


def _vec_block(venv, actions: np.ndarray) -> float:
    venv.reset()
    return _block(venv, actions)


def vector_env(rounds: int, steps: int) -> dict:
    batched = make_vec_env(VEC_ID, N_VEC, seed=0, batched=True)
    unbatched = make_vec_env(VEC_ID, N_VEC, seed=0, batched=False)
    inner = _Timed(batched.venv.step_wait)
    batched.venv.step_wait = inner
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (rounds, steps, N_VEC, 1)).astype(np.float32)
    _vec_block(batched, actions[0][:20])
    _vec_block(unbatched, actions[0][:20])
    t_batched, t_inner, t_unbatched = [], [], []
    for r in range(rounds):
        order = [0, 1] if r % 2 == 0 else [1, 0]
        for which in order:
            if which == 0:
                inner.seconds = 0.0
                t_batched.append(_vec_block(batched, actions[r]))
                t_inner.append(inner.seconds / steps)
            else:
                t_unbatched.append(_vec_block(unbatched, actions[r]))
    batched.close()
    unbatched.close()
    fractions = [(b - i) / b for b, i in zip(t_batched, t_inner)]
    return {
        "batched_us": statistics.median(t_batched) * 1e6,
        "inner_us": statistics.median(t_inner) * 1e6,
        "machine_us": statistics.median([b - i for b, i in zip(t_batched, t_inner)]) * 1e6,
        "fraction": statistics.median(fractions),
        "unbatched_us": statistics.median(t_unbatched) * 1e6,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=40, help="alternating timing rounds (default 40)")
    parser.add_argument("--steps", type=int, default=200, help="steps per timing block (default 200, at most 1000)")
    args = parser.parse_args(argv)

    a = single_env(args.rounds, min(args.steps, 1000))
    print(f"(a) {TASK_ID} vs bare HalfCheetah-v5, {args.rounds} alternating rounds of {args.steps} steps")
    print(f"    bare step              {a['bare_us']:8.1f} us  (median)")
    print(f"    RewardMachineEnv step  {a['wrapped_us']:8.1f} us  (median)")
    q1, _, q3 = a["ratio_q"]
    print(f"    overhead ratio         {a['ratio']:8.3f}     (median of per-round ratios, quartiles "
          f"{q1:.3f}..{q3:.3f}; ratio of medians {a['ratio_of_medians']:.3f})")
    verdict = "PASS" if a["ratio"] <= GOAL else "FAIL"
    print(f"    goal <= {GOAL:.2f}: {verdict}")

    steps = max(20, args.steps // 4)
    b = vector_env(max(5, args.rounds // 2), steps)
    print(f"(b) {N_VEC} x {VEC_ID}, RewardMachineVecEnv over DummyVecEnv, "
          f"{max(5, args.rounds // 2)} rounds of {steps} steps")
    print(f"    vector step (64 envs)            {b['batched_us']:8.1f} us")
    print(f"      inside DummyVecEnv.step_wait   {b['inner_us']:8.1f} us")
    print(f"      machine + labels + info        {b['machine_us']:8.1f} us")
    print(f"    wrapper time / total time        {b['fraction']:8.3f}")
    print(f"    DummyVecEnv of 64 RewardMachineEnv: {b['unbatched_us']:8.1f} us per vector step "
          f"({b['unbatched_us'] / b['batched_us']:.2f}x the batched one)")
    return 0 if verdict == "PASS" else 1


if __name__ == "__main__":
    sys.exit(main())
