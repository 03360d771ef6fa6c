"""Learner speed and memory, measured side by side in one run.

1. SAC-CRM vs plain SB3 SAC (the cross-product baseline) on Half-Cheetah task 1
   with the same batch size and network: steps/s ratio (goal >= 0.9: the
   counterfactual expansion must be nearly free). Blocks of the two are
   interleaved and the medians compared, since this machine is noisy.
2. CRM replay memory vs the plain replay buffer for the same number of real
   transitions (goal <= 1.2; storing every counterfactual would be |U|x).
3. steps/s of every method (CRM with SAC/TD3/DDPG/PPO, HRM, cross-product
   baselines) on Half-Cheetah and Ant tasks.

torch runs with one intra-op thread (``torch.set_num_threads(1)``): on 2 cores
that leaves one core to MuJoCo and Python, and measured faster than 2 threads
for these 256x256 networks (the script prints both for SAC to show it).

Usage: ``python benchmarks/learner_speed.py [--quick]``. Exit status 1 when a
goal is missed.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np
import torch as th

from rmdsl.learners.config import make_config
from rmdsl.learners.factory import build

HC1 = "rmdsl/HalfCheetah-Task1-v0"


def steps_per_second(model, steps: int) -> float:
    """Wall-clock steps/s of ``steps`` more training steps (learning already started)."""
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False, log_interval=None)
    return steps / (time.perf_counter() - t0)


def make(task: str, algo: str, method: str, batch: int | None = None, threads: int = 1, **extra):
    cfg = {"task": task, "algo": algo, "method": method, "progress": False, "torch_threads": threads, "learning_starts": 200, "buffer_size": 200_000}
    if batch is not None:
        cfg["batch_size"] = batch
    cfg.update(extra)
    setup = build(make_config(cfg))
    setup.model.learn(total_timesteps=300, log_interval=None)  # past learning_starts, warm caches
    return setup


def compare_crm_to_plain(block: int, rounds: int) -> tuple[float, float, float]:
    crm = make(HC1, "sac", "crm")
    batch = crm.batch_size  # 100 * |U| = 200 for task 1
    plain = make(HC1, "sac", "cross", batch=batch)
    crm_rates, plain_rates = [], []
    for _ in range(rounds):
        crm_rates.append(steps_per_second(crm.model, block))
        plain_rates.append(steps_per_second(plain.model, block))
    c, p = statistics.median(crm_rates), statistics.median(plain_rates)
    return c, p, c / p


def memory_ratio(n: int = 50_000) -> tuple[int, int, float]:
    from stable_baselines3.common.buffers import ReplayBuffer

    crm = make(HC1, "sac", "crm", buffer_size=n)
    buf = crm.model.replay_buffer
    plain = ReplayBuffer(n, crm.env.observation_space, crm.env.action_space, device="cpu")
    plain_bytes = sum(a.nbytes for a in (plain.observations, plain.next_observations, plain.actions, plain.rewards, plain.dones, plain.timeouts))
    return buf.nbytes, plain_bytes, buf.nbytes / plain_bytes


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="shorter blocks (noisier)")
    args = parser.parse_args()
    block, rounds, survey = (300, 3, 300) if args.quick else (1000, 5, 1000)
    th.set_num_threads(1)
    ok = True

    crm_sps, plain_sps, ratio = compare_crm_to_plain(block, rounds)
    passed = ratio >= 0.9
    ok &= passed
    print(f"SAC-CRM vs plain SAC, HalfCheetah task 1, batch 200, 2x256: {crm_sps:.1f} vs {plain_sps:.1f} steps/s, "
          f"ratio {ratio:.3f} (goal >= 0.9): {'PASS' if passed else 'FAIL'}")

    crm_bytes, plain_bytes, mem = memory_ratio()
    passed = mem <= 1.2
    ok &= passed
    print(f"replay memory for 50k real transitions: CRM {crm_bytes / 1e6:.1f} MB vs plain {plain_bytes / 1e6:.1f} MB, "
          f"ratio {mem:.3f} (goal <= 1.2): {'PASS' if passed else 'FAIL'}")

    two = make(HC1, "sac", "cross", batch=200, threads=2)
    one = make(HC1, "sac", "cross", batch=200, threads=1)
    r2 = statistics.median(steps_per_second(two.model, block // 2) for _ in range(3))
    r1 = statistics.median(steps_per_second(one.model, block // 2) for _ in range(3))
    print(f"torch threads for plain SAC (batch 200): 1 thread {r1:.1f} steps/s, 2 threads {r2:.1f} steps/s")

    print(f"\n{'task':<26} {'method':<14} {'steps/s':>8}")
    for task in ("rmdsl/HalfCheetah-Task1-v0", "rmdsl/HalfCheetah-Task5-v0", "rmdsl/Ant-Task3-v0"):
        for algo, method in (("sac", "crm"), ("td3", "crm"), ("ddpg", "crm"), ("ppo", "crm"), ("ddpg", "hrm"),
                             ("sac", "cross"), ("ddpg", "cross"), ("ppo", "cross")):
            extra = {"n_steps": 256} if algo == "ppo" else {}
            setup = make(task, algo, method, **extra)
            rate = steps_per_second(setup.model, max(survey, 512) if algo == "ppo" else survey)
            print(f"{task:<26} {algo + '-' + method:<14} {rate:>8.1f}")
            setup.env.close()
    return 0 if ok else 1


if __name__ == "__main__":
    np.random.seed(0)
    sys.exit(main())
