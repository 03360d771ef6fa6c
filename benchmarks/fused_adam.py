"""Fused Adam against torch's default (per-tensor) Adam in SB3 SAC updates, side by side.

The skills' learner (:mod:`rmdsl.learners.skills`) builds SAC with
``optimizer_kwargs={"fused": True}``. This measures what that buys: two SAC
learners on the same environment, identical but for the optimizer, each
trained a little so its buffer holds data, then timed in alternating rounds
(the order flips every round) of ``--updates`` gradient steps each, as the
process's CPU time. Prints the median milliseconds per update of each and
the median of the per-round ratios (default / fused: above 1 means fused is
faster). One torch thread, as the runs use.

    python benchmarks/fused_adam.py
    python benchmarks/fused_adam.py --env Ant-v5 --batch 256 --rounds 10
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import SAC


def build(env_id: str, batch: int, net: list[int], fused: bool) -> SAC:
    env = gym.make(env_id)
    kwargs = {"net_arch": net, "optimizer_kwargs": {"fused": True} if fused else {}}
    model = SAC("MlpPolicy", env, batch_size=batch, learning_starts=0, policy_kwargs=kwargs, seed=0, device="cpu")
    model.learn(batch * 4, progress_bar=False)
    return model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="HalfCheetah-v5")
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--net", type=int, nargs="+", default=[256, 256])
    parser.add_argument("--updates", type=int, default=150)
    parser.add_argument("--rounds", type=int, default=8)
    args = parser.parse_args()
    th.set_num_threads(1)
    models = {"default": build(args.env, args.batch, args.net, False), "fused": build(args.env, args.batch, args.net, True)}
    assert models["fused"].actor.optimizer.defaults["fused"] and not models["default"].actor.optimizer.defaults["fused"]
    times: dict[str, list[float]] = {name: [] for name in models}
    for r in range(args.rounds):
        for name in (("default", "fused") if r % 2 == 0 else ("fused", "default")):
            start = time.process_time()
            models[name].train(gradient_steps=args.updates, batch_size=args.batch)
            times[name].append((time.process_time() - start) / args.updates * 1e3)
    ratio = float(np.median(np.array(times["default"]) / np.array(times["fused"])))
    print(f"{args.env}, batch {args.batch}, net {args.net}, {args.rounds} rounds of {args.updates} updates")
    for name, t in times.items():
        print(f"  {name:8s} {np.median(t):.2f} ms per update (quartiles {np.percentile(t, 25):.2f}-{np.percentile(t, 75):.2f})")
    print(f"  default / fused: {ratio:.3f}")


if __name__ == "__main__":
    main()
