"""Learner speed and memory, measured side by side in one run.

1. SAC-CRM vs plain SB3 SAC (the cross-product baseline) on Half-Cheetah task 1
   with the same batch size and network: steps/s ratio (goal >= 0.9: the
   counterfactual expansion must be nearly free). Blocks of the two are
   interleaved and the medians compared, since this machine is noisy.
2. CRM replay memory vs the plain replay buffer for the same number of real
   transitions (goal <= 1.2; storing every counterfactual would be |U|x).
3. steps/s of every method (CRM with SAC/TD3/DDPG/PPO, HRM, cross-product
   baselines) on Half-Cheetah and Ant tasks.
4. Backends side by side (``--backends``, also part of a full run): SB3 and
   SBX (JAX) SAC-CRM, CrossQ-CRM and TQC-CRM, and plain SB3 SAC, at the same
   batch (CRM's 100·n) and 2x256 network on Half-Cheetah task 1 and Ant
   task 3, in interleaved blocks after learning has started (and SBX's JIT
   compilation is done); medians, every ratio. Goal: SBX SAC-CRM >= 1.3x SB3
   SAC-CRM steps/s on each task (moonshot: 2x).

torch runs with one intra-op thread (``torch.set_num_threads(1)``): on 2 cores
that leaves one core to MuJoCo and Python, and measured faster than 2 threads
for these 256x256 networks (the script prints both for SAC to show it).

JAX uses XLA's own CPU thread pool (``XLA_FLAGS``, printed with the results),
not ``torch.set_num_threads``.

Usage: ``python benchmarks/learner_speed.py [--quick] [--backends]``
(``--backends``: section 4 only, plus the memory ratio of both backends).
Exit status 1 when a goal is missed.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np
import torch as th

from rmdsl.runs.algorithms import ALGORITHMS
from rmdsl.runs.config import make_config
from rmdsl.learners.factory import build

HC1 = "rmdsl/HalfCheetah-Task1-v0"
ANT3 = "rmdsl/Ant-Task3-v0"


def steps_per_second(model, steps: int) -> float:
    """Wall-clock steps/s of ``steps`` more training steps (learning already started)."""
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False, log_interval=None)
    return steps / (time.perf_counter() - t0)


def make(task: str, algo: str, method: str, batch: int | None = None, threads: int = 1, **extra):
    cfg = {"task": task, "algo": algo, "method": method, "progress": False, "torch_threads": threads}
    if ALGORITHMS[algo].off_policy:  # PPO takes no replay settings (make_config refuses them)
        cfg.update(learning_starts=200, buffer_size=200_000)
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


def array_bytes(buffer) -> int:
    """Bytes of every numpy array a replay buffer holds."""
    return sum(v.nbytes for v in vars(buffer).values() if isinstance(v, np.ndarray))


def memory_ratio(n: int = 50_000, backend: str = "sb3") -> tuple[int, int, float]:
    from stable_baselines3.common.buffers import ReplayBuffer

    crm = make(HC1, "sac", "crm", buffer_size=n, backend=backend)
    buf = crm.model.replay_buffer
    plain = ReplayBuffer(n, crm.env.observation_space, crm.env.action_space, device="cpu")
    crm_bytes, plain_bytes = array_bytes(buf), array_bytes(plain)
    crm.env.close()
    return crm_bytes, plain_bytes, crm_bytes / plain_bytes


#: Section 4's learners: (label, algo, method, backend).
BACKEND_LEARNERS = (
    ("SB3 SAC-CRM", "sac", "crm", "sb3"),
    ("SBX SAC-CRM", "sac", "crm", "sbx"),
    ("SB3 CrossQ-CRM", "crossq", "crm", "sb3"),
    ("SBX CrossQ-CRM", "crossq", "crm", "sbx"),
    ("SB3 TQC-CRM", "tqc", "crm", "sb3"),
    ("SBX TQC-CRM", "tqc", "crm", "sbx"),
    ("SB3 SAC plain", "sac", "cross", "sb3"),
)


def compare_backends(task: str, block: int, rounds: int) -> dict[str, list[float]]:
    """Steps/s of each block of each of :data:`BACKEND_LEARNERS` on ``task``, blocks interleaved."""
    batch = None
    setups = {}
    for label, algo, method, backend in BACKEND_LEARNERS:
        setups[label] = make(task, algo, method, batch=batch, backend=backend)
        batch = setups[label].batch_size  # the first (SAC-CRM) sets the batch for all
    rates: dict[str, list[float]] = {label: [] for label in setups}
    for k in range(rounds):
        order = list(setups) if k % 2 == 0 else list(reversed(setups))  # no learner always first
        for label in order:
            rates[label].append(steps_per_second(setups[label].model, block))
    for setup in setups.values():
        setup.env.close()
    print(f"\n{task}: batch {batch}, 2x256, {rounds} blocks of {block} steps each (medians)")
    return rates


def report_backends(task: str, rates: dict[str, list[float]]) -> bool:
    """Prints steps/s and every ratio; returns whether SBX SAC-CRM reached 1.3x SB3 SAC-CRM."""
    medians = {label: statistics.median(r) for label, r in rates.items()}
    base = medians["SB3 SAC-CRM"]
    print(f"{'learner':<16} {'steps/s':>8} {'vs SB3 SAC-CRM':>15}   blocks")
    for label, rate in medians.items():
        blocks = ", ".join(f"{r:.1f}" for r in rates[label])
        print(f"{label:<16} {rate:>8.1f} {rate / base:>15.2f}   {blocks}")
    for algo in ("SAC", "CrossQ", "TQC"):
        sbx, sb3 = medians[f"SBX {algo}-CRM"], medians[f"SB3 {algo}-CRM"]
        print(f"SBX/SB3 {algo}-CRM: {sbx / sb3:.2f}x")
    print(f"SB3 SAC-CRM / plain SB3 SAC (same batch): {base / medians['SB3 SAC plain']:.2f}")
    print(f"SBX SAC-CRM / plain SB3 SAC (same batch): {medians['SBX SAC-CRM'] / medians['SB3 SAC plain']:.2f}")
    ratio = medians["SBX SAC-CRM"] / base
    passed = ratio >= 1.3
    moon = " (moonshot 2x reached)" if ratio >= 2 else ""
    print(f"SBX SAC-CRM vs SB3 SAC-CRM on {task}: {ratio:.2f}x (goal >= 1.3){moon}: {'PASS' if passed else 'FAIL'}")
    return passed


def backends_section(block: int, rounds: int) -> bool:
    import jax

    print(f"\nbackends: torch {th.__version__} with 1 thread; jax {jax.__version__} on {jax.devices()[0]}, "
          f"XLA_FLAGS={os.environ.get('XLA_FLAGS', '(unset: XLA picks its threads)')}; {os.cpu_count()} CPU cores")
    ok = True
    for task in (HC1, ANT3):
        ok &= report_backends(task, compare_backends(task, block, rounds))
    return ok


def memory_section() -> bool:
    """CRM replay memory against a plain buffer, on each backend; whether both are within 1.2x."""
    ok = True
    for backend in ("sb3", "sbx"):
        crm_bytes, plain_bytes, mem = memory_ratio(backend=backend)
        passed = mem <= 1.2
        ok &= passed
        print(f"replay memory ({backend}) for 50k real transitions: CRM {crm_bytes / 1e6:.1f} MB vs plain "
              f"{plain_bytes / 1e6:.1f} MB, ratio {mem:.3f} (goal <= 1.2): {'PASS' if passed else 'FAIL'}")
    return ok


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="shorter blocks (noisier)")
    parser.add_argument("--backends", action="store_true", help="only the backend comparison (section 4) and memory")
    args = parser.parse_args()
    block, rounds, survey = (300, 3, 300) if args.quick else (1000, 5, 1000)
    backend_block, backend_rounds = (300, 2) if args.quick else (1000, 3)
    th.set_num_threads(1)
    ok = True
    if args.backends:
        ok &= memory_section()
        ok &= backends_section(backend_block, backend_rounds)
        return 0 if ok else 1

    crm_sps, plain_sps, ratio = compare_crm_to_plain(block, rounds)
    passed = ratio >= 0.9
    ok &= passed
    print(f"SAC-CRM vs plain SAC, HalfCheetah task 1, batch 200, 2x256: {crm_sps:.1f} vs {plain_sps:.1f} steps/s, "
          f"ratio {ratio:.3f} (goal >= 0.9): {'PASS' if passed else 'FAIL'}")

    ok &= memory_section()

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
    ok &= backends_section(backend_block, backend_rounds)
    return 0 if ok else 1


if __name__ == "__main__":
    np.random.seed(0)
    sys.exit(main())
