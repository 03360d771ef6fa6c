"""Subnormal weights and the DDPG update, with and without flush-to-zero, side by side.

Critic L2 (``critic_l2``; the original DDPG's 1e-2) drives the weights of
dead hidden units towards zero until they are subnormal floats (below
1.2e-38). CPU matrix products over subnormal operands take a slow path: the
``original-ddpg-crm`` reference run fell from 45 to 16 steps/s by 185k steps,
when 55% of its critic's second-layer weights were subnormal. Runs now
flush them to zero (:mod:`rmdsl.learners.subnormals`).

This script builds the ``original-ddpg-crm`` learner on Half-Cheetah task 1,
fills its buffer, and times one round (50 gradient steps on CRM batches) of
its update's network passes (:func:`passes_seconds`) in interleaved blocks,
medians compared:

* **subnormal**: a fraction (``--fraction``, default the run's 0.55) of the
  critic's second-hidden-layer units made dead with subnormal incoming
  weights, as the reference run had them (:func:`kill_units`), with flushing
  off and on. Goal: flushing makes the
  update >= 5x faster.
* **normal**: freshly initialised weights, flushing off and on. Goal: flushing
  costs nothing (on/off >= 0.9; the noise of this machine).

Weights are reset before every block, since the update itself moves them
(and with flushing on, turns the subnormal ones into zeros).

Usage: ``python benchmarks/denormal_speed.py [--blocks 5]``; exit status 1 when
a goal is missed.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np
import torch as th

from rmdsl.runs.config import make_config
from rmdsl.learners.factory import build
from rmdsl.runs.presets import load_preset

TASK = "rmdsl/HalfCheetah-Task1-v0"
SUBNORMAL_GOAL = 5.0
NORMAL_GOAL = 0.9


def make_model():
    overrides = {"task": TASK, "seed": 0, "progress": False, "torch_threads": 1, "buffer_size": 20_000}
    config = make_config(load_preset("original-ddpg-crm").settings, overrides)
    model = build(config).model
    model.learn(total_timesteps=2_000, log_interval=None)  # fills the buffer, one update round per 100 steps
    return model


def hidden_to_hidden(model) -> list[th.nn.Linear]:
    """The critic's layers between two hidden layers (where the reference run's subnormal weights were)."""
    linears = [m for m in model.critic.modules() if isinstance(m, th.nn.Linear)]
    return linears[1:-1]


def kill_units(layers: list[th.nn.Linear], fraction: float, rng: np.random.Generator) -> None:
    """Makes ``fraction`` of each layer's units dead the way critic L2 left them in the reference run.

    There, 141 of the second hidden layer's 256 units had a negative bias
    (-0.23 to -0.001) and every incoming weight subnormal (about 1e-41): the
    unit never fires, so its weights get no gradient but L2's, which keeps
    them subnormal. Scattered subnormal weights of live units would not
    last: their first gradient step makes them normal again.
    """
    with th.no_grad():
        for layer in layers:
            rows = th.from_numpy(rng.random(layer.out_features) < fraction)
            shape = (int(rows.sum()), layer.in_features)
            tiny = rng.uniform(1e-42, 1e-40, shape) * rng.choice([-1.0, 1.0], size=shape)
            layer.weight[rows] = th.from_numpy(tiny.astype(np.float32))
            layer.bias[rows] = th.from_numpy(-rng.uniform(1e-3, 0.25, shape[0]).astype(np.float32))


def subnormal_share(layers: list[th.nn.Linear]) -> float:
    return float(np.mean([float(((m.weight != 0) & (m.weight.abs() < 1.18e-38)).float().mean()) for m in layers]))


def passes_seconds(model, state: dict, flush: bool, steps: int) -> float:
    """Seconds of ``steps`` gradient steps' network passes from the saved state, without the optimiser steps.

    Each step is what ``BaselinesDDPG.train`` computes before its optimiser
    steps: a CRM batch, the target from the target networks, the critic
    loss with its L2 term and the actor loss, with both backward passes.
    The optimiser steps are left out because Adam, fresh here, would move
    the planted subnormal weights out of the subnormal range at its first
    step, whereas in the reference run they stayed there for 100k steps.
    """
    model.policy.load_state_dict(state)
    th.set_flush_denormal(flush)
    t0 = time.perf_counter()
    for _ in range(steps):
        data = model.replay_buffer.sample(model.batch_size)
        with th.no_grad():
            next_q = model.critic_target.q1_forward(data.next_observations, model.actor_target(data.next_observations))
            target = data.rewards + (1 - data.dones) * model.gamma * next_q
        critic_loss = th.nn.functional.mse_loss(model.critic.q1_forward(data.observations, data.actions), target)
        (critic_loss + model.critic_penalty()).backward()
        actor_loss = -model.critic.q1_forward(data.observations, model.actor(data.observations)).mean()
        actor_loss.backward()
        model.policy.zero_grad(set_to_none=True)
    return time.perf_counter() - t0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--blocks", type=int, default=5)
    p.add_argument("--fraction", type=float, default=0.55)
    args = p.parse_args()
    if not th.set_flush_denormal(True):
        print("this CPU cannot flush subnormals (torch.set_flush_denormal returned False): nothing to measure")
        return 1
    th.set_num_threads(1)
    model = make_model()
    th.set_flush_denormal(False)  # writing and counting the subnormal values must not see zeros
    normal = {k: v.clone() for k, v in model.policy.state_dict().items()}
    kill_units(hidden_to_hidden(model), args.fraction, np.random.default_rng(0))
    subnormal = {k: v.clone() for k, v in model.policy.state_dict().items()}
    share = subnormal_share(hidden_to_hidden(model))
    print(f"original-ddpg-crm on {TASK}: batch {model.batch_size}, {model.gradient_steps} gradient steps per round; "
          f"subnormal share of the critic's hidden-to-hidden weights in the 'subnormal' case: {share:.2f}")

    times: dict[tuple[str, bool], list[float]] = {(w, f): [] for w in ("subnormal", "normal") for f in (False, True)}
    for _ in range(args.blocks):
        for weights, state in (("subnormal", subnormal), ("normal", normal)):
            for flush in (False, True):
                times[weights, flush].append(passes_seconds(model, state, flush, model.gradient_steps))
    th.set_flush_denormal(False)  # IEEE again for whatever follows

    ok = True
    for weights, goal in (("subnormal", SUBNORMAL_GOAL), ("normal", NORMAL_GOAL)):
        off, on = statistics.median(times[weights, False]), statistics.median(times[weights, True])
        ratio = off / on
        verdict = "PASS" if ratio >= goal else "FAIL"
        ok &= ratio >= goal
        print(f"{weights:>9} weights: {model.gradient_steps} steps' passes {off * 1e3:8.1f} ms without flush, {on * 1e3:8.1f} ms with it: "
              f"speed-up {ratio:5.2f}x (goal >= {goal}x) {verdict}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
