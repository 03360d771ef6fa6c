"""Where SBX SAC-CRM's time goes on Ant task 3, and what batch, network and XLA settings buy.

Issue 16: SBX (JAX) SAC-CRM on ``rmdsl/Ant-Task3-v0`` ran at 1.18x SB3 SAC-CRM's
steps/s (``learner_speed.py --backends``), where the goal is >= 1.3x. This
script measures why, and what the obvious levers buy, side by side.

What is measured (SAC, CRM, Ant task 3: 7 non-terminal machine states, so the
default ``crm_batch: per_state`` batch is 700; 2x256 networks; one torch
thread; every learner past ``learning_starts`` and SBX's JIT compilation done):

1. **Breakdown** (``--part breakdown``). For SB3 SAC-CRM and SBX SAC-CRM, the
   learn loop's work is timed component by component, with the calls SB3's
   ``OffPolicyAlgorithm.collect_rollouts`` and ``learn`` make, in one loop
   that does each in turn (so the components see the same load):

   * action selection: ``model._sample_action`` (the policy's stochastic
     ``predict``, scaling);
   * environment step: ``model.env.step`` (MuJoCo, the reward-machine
     wrapper, ``Monitor``, ``DummyVecEnv``);
   * storing the transition: ``model._update_info_buffer`` and
     ``model._store_transition`` (the CRM buffer's ``add``);
   * replay sampling: ``model.replay_buffer.sample(batch, env=...)`` (the
     counterfactual expansion and the torch tensors; for SBX also the
     ``.numpy()`` conversion its ``train`` does);
   * gradient update: ``model.train(gradient_steps=1, batch_size=batch)``
     with the buffer's ``sample`` replaced by one returning the batch just
     drawn, so the sampling is not counted twice.

   Blocks of that loop alternate with blocks of plain ``model.learn`` (the
   whole loop's µs per step); "rest of the learn loop" is the difference
   (callbacks, ``collect_rollouts``' per-call set-up, logger records). The
   replay sampling is also split into its parts and compared with the code
   it replaced (the same arrays, checked equal, but each stored array
   gathered twice and copied into its tensor); and
   SBX's action selection with one jitted call that splits the noise key and
   samples (the same actions and keys, checked equal) instead of SBX's
   un-jitted key split followed by the jitted sample.
2. **Settings** (``--part settings``). ``model.learn`` steps/s of SBX and SB3
   SAC-CRM with ``crm_batch: fixed`` (batch 100) and with 2x128 and 2x64
   networks, interleaved with the two baselines: each one's ratio to the SBX
   baseline, to SB3 SAC-CRM, and SBX/SB3 at the same setting. The update
   times at batch 700 and 100 give each backend's fixed cost per update and
   its cost per sample.
3. **XLA CPU settings** (``--part xla``). XLA reads ``XLA_FLAGS`` once, when
   JAX starts, so each setting runs in its own worker process (this script
   with ``--worker``): XLA's default (``XLA_FLAGS`` unset), the single-thread
   flags the sweep's runs use (``benchmarks/time_to_solve.py``:
   ``--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1``),
   the same pinned to one core (``os.sched_setaffinity``: XLA's thread
   pool then has one core, whatever the flags say), and XNNPACK kernels.
   The CPU time over the wall time of a block says how many cores a learner
   kept busy. All workers, and two SB3 SAC-CRM workers (one torch thread,
   rmdsl's default, and two: the fair reference where XLA gets both cores),
   are built first and stay alive; the parent then asks each in turn for one
   block of part 1's component loop and one of ``model.learn`` (the others
   wait on their pipe, idle), with the order reversed every round, and
   compares medians.

How: every figure is a median over blocks interleaved in time, the order
reversed every round, because this machine (2 cores, shared with other jobs)
is noisy; never trust one absolute time. Ratios are what the goal is about.
Each block is timed twice: wall clock (``time.perf_counter``: what steps/s
and the goal are about) and the process's CPU time (``time.process_time``,
every thread of the process, XLA's pool included: what a step costs, which
other jobs' load inflates far less than the wall clock, and which shows
whether a setting is faster by using more cores). Shares in part 1 are of
CPU time.

Goal (unchanged from issue 16): SBX SAC-CRM with default settings (per-state
batch 700, 2x256, the XLA settings of this process's environment) >= 1.3x SB3
SAC-CRM steps/s, read off the in-process ``model.learn`` blocks (off the XLA
workers' default setting with ``--part xla``). It counts as reached only when
both clocks say so: the wall-clock steps/s ratio and the ratio of CPU time
per step. Why both: when the second core is free, XLA spreads SBX's update
over both cores (with the sweep's flags too), while SB3 runs one torch
thread, so the wall clock alone compares one core with nearly two (2.0x on
the idle machine); and when the cores are oversubscribed, the wall clock
swung between runs (1.11x to 1.44x) while the CPU-time ratio stayed within
1.13-1.27x. The CPU-time condition keeps SBX from passing on a core that SB3
is not given, or on the scheduler's favour; it is what steps/s come to when
each run has one core, as in a sweep of two runs on two cores. Exit status 1
when the goal is missed.

Usage: ``python benchmarks/sbx_time_breakdown.py [--quick] [--part all|breakdown|settings|xla]``
(``--quick``: short blocks, noisier; ``all``, the default, is settings + xla).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np
import torch as th

TASK = "rmdsl/Ant-Task3-v0"
#: The issue's goal: SBX SAC-CRM steps/s over SB3 SAC-CRM's, default settings.
GOAL = 1.3
#: The XLA flags ``benchmarks/time_to_solve.py`` gives the sweep's runs.
SWEEP_XLA_FLAGS = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
#: Part 3's settings: label, ``XLA_FLAGS`` (``None``: unset, XLA's defaults)
#: and whether the worker is pinned to one core (``os.sched_setaffinity``).
XLA_VARIANTS = (
    ("XLA default (XLA_FLAGS unset)", None, False),
    ("single thread (the sweep's flags)", SWEEP_XLA_FLAGS, False),
    ("the sweep's flags, pinned to one core", SWEEP_XLA_FLAGS, True),
    ("XNNPACK kernels (--xla_cpu_use_xnnpack=true)", "--xla_cpu_use_xnnpack=true", False),
)
#: Set (to 1) in a worker's environment to pin it to one core before JAX starts.
ONE_CORE = "SBX_TIME_BREAKDOWN_ONE_CORE"

BASELINES = ("SB3 SAC-CRM", "SBX SAC-CRM")
#: Every in-process learner: label -> (backend, config keys beyond the baseline's).
LEARNERS: dict[str, tuple[str, dict]] = {
    "SB3 SAC-CRM": ("sb3", {}),
    "SBX SAC-CRM": ("sbx", {}),
    "SB3 fixed batch": ("sb3", {"crm_batch": "fixed"}),
    "SBX fixed batch": ("sbx", {"crm_batch": "fixed"}),
    "SB3 2x128": ("sb3", {"net_arch": [128, 128]}),
    "SBX 2x128": ("sbx", {"net_arch": [128, 128]}),
    "SB3 2x64": ("sb3", {"net_arch": [64, 64]}),
    "SBX 2x64": ("sbx", {"net_arch": [64, 64]}),
}
#: Part 1's components, in the order the learn loop runs them (key, label).
COMPONENTS = (
    ("action", "action selection (_sample_action: policy sample)"),
    ("env", "environment step (VecEnv.step)"),
    ("store", "store transition (buffer add, episode info)"),
    ("sample", "replay sampling (CRM sample -> learner arrays)"),
    ("update", "gradient update (train on the drawn batch)"),
)
SAMPLE_PARTS = (
    ("pairs", "draw (step, state) pairs"),
    ("expand", "expansion: machine step, gathers, one-hot concat"),
    ("tensors", "to torch tensors (copies)"),
    ("numpy", "SBX: tensors to numpy"),
)


@dataclass
class Timings:
    """Per-block figures of one learner, by key: µs per step of ``learn`` and of each component.

    Each key ``k`` is wall-clock time; ``k_cpu`` the process's CPU time
    over the same interval (every thread: XLA's pool included).
    """

    blocks: dict[str, list[float]] = field(default_factory=dict)

    def record(self, block: dict[str, float]) -> None:
        """Appends the figures of one :func:`measure_block`."""
        for key, value in block.items():
            self.blocks.setdefault(key, []).append(value)

    def median(self, key: str) -> float:
        """The median over blocks of ``key``."""
        return statistics.median(self.blocks[key])

    def cores(self, pick: Callable = statistics.median) -> float:
        """Cores kept busy in ``learn``: CPU time over wall-clock time, of the block ``pick`` picks."""
        return pick(c / w for c, w in zip(self.blocks["learn_cpu"], self.blocks["learn"]))

    def steps_per_second(self) -> float:
        """Wall-clock steps/s of ``model.learn``: the median block's."""
        return 1e6 / self.median("learn")


# -- building -------------------------------------------------------------------
def make(backend: str, **extra):
    """A SAC-CRM learner on Ant task 3, past ``learning_starts`` and (SBX) JIT-compiled.

    Args:
        backend: ``sb3`` or ``sbx``.
        **extra: Config keys beyond the baseline's (``crm_batch``, ``net_arch``).

    Returns:
        The :class:`rmdsl.learners.factory.Setup` (``model``, ``env``, ``batch_size``).
    """
    from rmdsl.learners.factory import build
    from rmdsl.runs.config import make_config

    cfg = {"task": TASK, "algo": "sac", "method": "crm", "backend": backend, "progress": False, "torch_threads": 1,
           "learning_starts": 200, "buffer_size": 200_000, **extra}
    setup = build(make_config(cfg))
    setup.model.learn(total_timesteps=300, log_interval=None)  # 100 updates: JIT done, caches warm
    return setup


def is_sbx(model) -> bool:
    """Whether ``model`` is an SBX (JAX) learner."""
    return type(model).__module__.startswith("sbx")


# -- timing ---------------------------------------------------------------------
def learn_block(model, steps: int) -> tuple[float, float]:
    """Wall-clock and process-CPU µs per step of ``steps`` more ``model.learn`` steps (learning started).

    The CPU time counts every thread of the process (XLA's pool included):
    what a step costs the machine, which other jobs' load does not inflate.
    """
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=steps, reset_num_timesteps=False, log_interval=None)
    return (time.perf_counter() - t0) / steps * 1e6, (time.process_time() - c0) / steps * 1e6


def sbx_arrays(data) -> tuple[np.ndarray, ...]:
    """The numpy arrays SBX's ``train`` makes of a torch sample (its conversion)."""
    return (data.observations.numpy(), data.actions.numpy(), data.next_observations.numpy(),
            data.dones.numpy().flatten(), data.rewards.numpy().flatten())


@contextlib.contextmanager
def replaying(buffer, data) -> Iterator[None]:
    """Makes ``buffer.sample`` return ``data`` (an instance attribute shadowing the method)."""
    buffer.sample = lambda *args, **kwargs: data
    try:
        yield
    finally:
        del buffer.sample


def component_block(model, batch: int, steps: int) -> dict[str, float]:
    """µs per step of each of :data:`COMPONENTS` over ``steps`` steps of the learn loop's calls.

    One iteration makes the calls one ``collect_rollouts`` step and one
    ``train`` make (the environment really steps and the buffer really
    grows), timing each call separately, in wall-clock (``key``) and
    process CPU time (``key_cpu``).
    """
    env, buffer, sbx = model.env, model.replay_buffer, is_sbx(model)
    keys = [k for k, _ in COMPONENTS]
    wall, cpu = np.zeros(len(keys)), np.zeros(len(keys))
    clock, cpu_clock = time.perf_counter, time.process_time
    for _ in range(steps):
        marks = [(clock(), cpu_clock())]
        actions, buffer_actions = model._sample_action(model.learning_starts, model.action_noise, env.num_envs)
        marks.append((clock(), cpu_clock()))
        new_obs, rewards, dones, infos = env.step(actions)
        marks.append((clock(), cpu_clock()))
        model.num_timesteps += env.num_envs
        model._update_info_buffer(infos, dones)
        model._store_transition(buffer, buffer_actions, new_obs, rewards, dones, infos)
        marks.append((clock(), cpu_clock()))
        data = buffer.sample(batch, env=model._vec_normalize_env)
        if sbx:
            sbx_arrays(data)
        marks.append((clock(), cpu_clock()))
        with replaying(buffer, data):
            model.train(gradient_steps=1, batch_size=batch)
        marks.append((clock(), cpu_clock()))
        m = np.asarray(marks)
        wall += np.diff(m[:, 0])
        cpu += np.diff(m[:, 1])
    out = {k: w / steps * 1e6 for k, w in zip(keys, wall)}
    out.update({f"{k}_cpu": c / steps * 1e6 for k, c in zip(keys, cpu)})
    return out


def previous_sample(buffer, batch: int, env=None):
    """What ``CRMReplayBuffer.sample`` returned before it gathered once (the code it replaced, kept to measure it).

    Same random draws and the same arrays (:func:`check_previous_sample`),
    but ``env_obs[t, e]`` and ``next_env_obs[t, e]`` are gathered twice (for
    the machine step's geometry arguments and for the concatenation) with
    two-index fancy indexing, and every fresh array is copied once more into
    its tensor (``to_torch(x)``). The buffer now gathers each stored array
    once with ``np.take`` on the flattened (time, env) axis and makes tensors
    without a copy.
    """
    from stable_baselines3.common.type_aliases import ReplayBufferSamples

    t, e, j = buffer._pairs(batch)
    u = buffer.machine.states[j]
    u2, r, done = buffer.machine.step(u, buffer.valuations[t, e], buffer.terms[t, e].astype(np.float64),
                                      buffer.env_terminated[t, e], buffer.env_obs[t, e], buffer.next_env_obs[t, e])
    obs = np.concatenate((buffer.env_obs[t, e], buffer._eye[u]), axis=1)
    next_obs = np.concatenate((buffer.next_env_obs[t, e], buffer._eye[u2]), axis=1)
    data = (
        buffer._normalize_obs(obs, env),
        buffer.actions[t, e],
        buffer._normalize_obs(next_obs, env),
        done.astype(np.float32).reshape(-1, 1),
        buffer._normalize_reward(r.astype(np.float32).reshape(-1, 1), env),
    )
    return ReplayBufferSamples(*(buffer.to_torch(x) for x in data))


def check_previous_sample(buffer, batch: int) -> None:
    """Fails unless :func:`previous_sample` returns exactly what ``buffer.sample`` does for the same draws."""
    state = np.random.get_state()
    expected = buffer.sample(batch)
    np.random.set_state(state)
    got = previous_sample(buffer, batch)
    for name, a, b in zip(expected._fields, expected, got):
        if a is None and b is None:
            continue
        if a.dtype != b.dtype or a.shape != b.shape or not th.equal(a, b):
            raise AssertionError(f"the previous sample differs from CRMReplayBuffer.sample in {name}")


def sample_block(model, batch: int, calls: int) -> dict[str, float]:
    """µs per call of the replay sample's parts (:data:`SAMPLE_PARTS`), as is and the previous way.

    ``as is`` and ``previous`` are ``buffer.sample`` and :func:`previous_sample` (for
    SBX both followed by the ``.numpy()`` conversion), timed in alternating
    halves of the block; the parts come from the buffer's own methods, with
    its ``_samples`` (the tensor conversion) timed apart from the expansion.
    """
    buffer, sbx, env = model.replay_buffer, is_sbx(model), model._vec_normalize_env
    out = dict.fromkeys([k for k, _ in SAMPLE_PARTS] + ["as is", "previous"], 0.0)
    clock = time.perf_counter
    raw_samples = type(buffer)._samples
    for _ in range(calls):
        t0 = clock()
        t, e, j = buffer._pairs(batch)
        t1 = clock()
        buffer._samples = lambda *arrays: arrays  # the expansion's arrays, before they become tensors
        try:
            arrays = buffer.expand(t, e, j, env)
        finally:
            del buffer._samples
        t2 = clock()
        data = raw_samples(buffer, *arrays)
        t3 = clock()
        if sbx:
            sbx_arrays(data)
        t4 = clock()
        for key, dt in zip(("pairs", "expand", "tensors", "numpy"), (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
            out[key] += dt
    for half in (("as is", "previous"), ("previous", "as is")):
        for key in half:
            fn: Callable = buffer.sample if key == "as is" else (lambda b, env=None: previous_sample(buffer, b, env))
            t0 = clock()
            for _ in range(calls // 2):
                data = fn(batch, env=env)
                if sbx:
                    sbx_arrays(data)
            out[key] += clock() - t0
    return {k: v / calls * 1e6 for k, v in out.items()}


def measure_block(model, batch: int, comp_steps: int, learn_steps: int, learn_first: bool) -> dict[str, float]:
    """One :func:`component_block` and one :func:`learn_block`, in the order ``learn_first`` says.

    Returns:
        µs per step of each component, of ``learn`` (wall clock) and of
        ``learn_cpu`` (process CPU time).
    """
    out: dict[str, float] = {}
    for what in (("learn", "comp") if learn_first else ("comp", "learn")):
        if what == "learn":
            out["learn"], out["learn_cpu"] = learn_block(model, learn_steps)
        else:
            out.update(component_block(model, batch, comp_steps))
    return out


_FUSED = None


def fused_predict(policy) -> Callable:
    """An SBX SAC policy's ``_predict`` with the noise-key split inside the jitted sample (the proposed change).

    SBX's ``SACPolicy._predict`` calls ``reset_noise`` first, which splits the
    key outside JIT (``self.key, self.noise_key = jax.random.split(self.key,
    2)``: one split and two slices, each a separate JAX dispatch), then the
    jitted ``sample_action``. Here one jitted call splits and samples and
    returns the new keys: the same keys and actions (:func:`check_fused_predict`).
    """
    global _FUSED
    import jax

    if _FUSED is None:
        @jax.jit
        def split_and_sample(actor_state, observations, key):
            key, noise_key = jax.random.split(key, 2)
            return actor_state.apply_fn(actor_state.params, observations).sample(seed=noise_key), key, noise_key

        _FUSED = split_and_sample
    original = type(policy)._predict

    def _predict(observation, deterministic: bool = False):
        if deterministic or policy.use_sde:
            return original(policy, observation, deterministic=deterministic)
        action, policy.key, policy.noise_key = _FUSED(policy.actor_state, observation, policy.key)
        return action

    return _predict


@contextlib.contextmanager
def fused_sampling(policy) -> Iterator[None]:
    """Uses :func:`fused_predict` for ``policy`` (an instance attribute shadowing ``_predict``)."""
    policy._predict = fused_predict(policy)
    try:
        yield
    finally:
        del policy._predict


def check_fused_predict(model) -> None:
    """Fails unless :func:`fused_predict` gives the actions and keys SBX's own ``_predict`` does."""
    policy = model.policy
    key = policy.key
    expected = model._sample_action(model.learning_starts, model.action_noise, model.env.num_envs)
    keys = (np.asarray(policy.key), np.asarray(policy.noise_key))
    policy.key = key
    with fused_sampling(policy):
        got = model._sample_action(model.learning_starts, model.action_noise, model.env.num_envs)
    if not all(np.array_equal(a, b) for a, b in zip(expected, got)) or not all(
            np.array_equal(a, np.asarray(b)) for a, b in zip(keys, (policy.key, policy.noise_key))):
        raise AssertionError("the fused key split changes SBX's actions or keys")


def action_block(model, calls: int) -> dict[str, float]:
    """µs per call of SBX's ``_sample_action`` as is and with :func:`fused_predict`, alternating halves."""
    out = {"as is": 0.0, "fused": 0.0}
    n = model.env.num_envs
    for half in (("as is", "fused"), ("fused", "as is")):
        for key in half:
            with fused_sampling(model.policy) if key == "fused" else contextlib.nullcontext():
                t0 = time.perf_counter()
                for _ in range(calls // 2):
                    model._sample_action(model.learning_starts, model.action_noise, n)
                out[key] += time.perf_counter() - t0
    return {k: v / calls * 1e6 for k, v in out.items()}


# -- part 1 and 2: in-process learners -------------------------------------------
def in_process(labels: list[str], rounds: int, comp_steps: int, learn_steps: int, sample_calls: int):
    """Builds ``labels``' learners and times them in interleaved rounds.

    Returns:
        ``(timings, samples, batches)``: :class:`Timings` per label; per
        baseline, the per-block :func:`sample_block` figures (with SBX's
        :func:`action_block` ones); each label's batch.
    """
    setups = {}
    for label in labels:
        backend, extra = LEARNERS[label]
        setups[label] = make(backend, **extra)
    batches = {label: s.batch_size for label, s in setups.items()}
    for label in BASELINES:
        check_previous_sample(setups[label].model.replay_buffer, batches[label])
    check_fused_predict(setups["SBX SAC-CRM"].model)
    timings = {label: Timings() for label in labels}
    samples: dict[str, list[dict[str, float]]] = {label: [] for label in BASELINES}
    for k in range(rounds):
        order = labels if k % 2 == 0 else list(reversed(labels))  # no learner always first
        for label in order:
            model, batch = setups[label].model, batches[label]
            timings[label].record(measure_block(model, batch, comp_steps, learn_steps, learn_first=k % 2 == 1))
            if label in samples:
                figures = sample_block(model, batch, sample_calls)
                if is_sbx(model):
                    figures.update({f"action {k2}": v for k2, v in action_block(model, sample_calls).items()})
                samples[label].append(figures)
        print(f"  round {k + 1}/{rounds} done, load average {os.getloadavg()[0]:.1f}", flush=True)
    for setup in setups.values():
        setup.env.close()
    return timings, samples, batches


def report_breakdown(timings: dict[str, Timings], samples, batches) -> None:
    """Prints part 1: per backend, µs per step and share of the whole loop of each component."""
    sb3, sbx = (timings[label] for label in BASELINES)
    print(f"\n1. Where a step's time goes, Ant task 3, batch {batches['SBX SAC-CRM']}, 2x256 "
          f"({len(sb3.blocks['learn'])} blocks each, medians of µs per step; CPU: the process's CPU time, every "
          "thread; share: of that backend's whole learn-loop step's CPU time)")
    print(f"{'component':<50} {'SB3 CPU':>8} {'share':>6} {'wall':>7} {'SBX CPU':>8} {'share':>6} {'wall':>7} "
          f"{'SB3/SBX CPU':>12} {'wall':>6}")
    rows = [(label, *(timings[b].median(k + suffix) for b in BASELINES for suffix in ("_cpu", "")))
            for k, label in COMPONENTS]
    whole = tuple(timings[b].median("learn" + suffix) for b in BASELINES for suffix in ("_cpu", ""))
    rest = tuple(w - sum(r[i + 1] for r in rows) for i, w in enumerate(whole))
    rows += [("rest of the learn loop (whole minus the above)", *rest), ("whole learn loop (model.learn)", *whole)]
    for label, a_cpu, a, b_cpu, b in rows:
        remainder = label.startswith("rest")  # a difference of noisy figures: no ratio
        ratio = f"{a_cpu / b_cpu:.2f}" if b_cpu > 0 and a_cpu > 0 and not remainder else "-"
        ratio_wall = f"{a / b:.2f}" if b > 0 and a > 0 and not remainder else "-"
        print(f"{label:<50} {a_cpu:>8.0f} {a_cpu / whole[0]:>6.1%} {a:>7.0f} {b_cpu:>8.0f} {b_cpu / whole[2]:>6.1%} "
              f"{b:>7.0f} {ratio:>12} {ratio_wall:>6}")
    for label in BASELINES:
        t = timings[label]
        print(f"{label}: {t.steps_per_second():.1f} steps/s (wall), {t.median('learn_cpu'):.0f} CPU µs per step, "
              f"{t.cores():.2f} cores busy; "
              "learn blocks (wall µs/step): " + ", ".join(f"{x:.0f}" for x in t.blocks["learn"]))
    print(f"\n   the replay sample's parts (wall µs per call, medians of {len(samples['SBX SAC-CRM'])} blocks)")
    print(f"   {'part':<50} {'SB3':>8} {'SBX':>8}")
    med = {label: {k: statistics.median(b[k] for b in samples[label]) for k in samples[label][0]} for label in BASELINES}
    for key, label in SAMPLE_PARTS + (("as is", "sample as is (gathered once, no copy)"),
                                      ("previous", "previous sample: two gathers, copied")):
        print(f"   {label:<50} {med['SB3 SAC-CRM'][key]:>8.0f} {med['SBX SAC-CRM'][key]:>8.0f}")
    for label in BASELINES:
        saved = med[label]["previous"] - med[label]["as is"]
        print(f"   {label}: gathering once saves {saved:.0f} µs per step ({med[label]['as is'] / med[label]['previous']:.2f}x "
              f"the time), {saved / timings[label].median('learn'):.1%} of the whole step")
    sbx_med = med["SBX SAC-CRM"]
    saved = sbx_med["action as is"] - sbx_med["action fused"]
    print(f"\n   SBX action selection (_sample_action, wall µs per call): as is {sbx_med['action as is']:.0f}, with the key "
          f"split inside the jitted sample {sbx_med['action fused']:.0f}: saves {saved:.0f} µs, "
          f"{saved / sbx.median('learn'):.1%} of the whole step")


def report_settings(timings: dict[str, Timings], batches) -> None:
    """Prints part 2: each setting's steps/s and its ratios to the baselines and across backends."""
    sps = {label: t.steps_per_second() for label, t in timings.items()}
    cpu = {label: t.median("learn_cpu") for label, t in timings.items()}
    print(f"\n2. What batch and network buy (model.learn, {len(timings['SBX SAC-CRM'].blocks['learn'])} interleaved "
          "blocks, medians; ratios of wall-clock steps/s, CPU: of CPU µs per step)")
    print(f"{'learner':<16} {'batch':>5} {'update CPU µs':>13} {'CPU µs/step':>12} {'cores':>6} {'steps/s':>8} "
          f"{'vs SBX base':>12} {'vs SB3 base':>12} {'SBX/SB3 same':>13} {'CPU':>5}")
    for label, t in timings.items():
        backend, _ = LEARNERS[label]
        twin = "SB3" + label[3:]
        same = f"{sps[label] / sps[twin]:.2f}" if backend == "sbx" and twin in sps else ""
        same_cpu = f"{cpu[twin] / cpu[label]:.2f}" if backend == "sbx" and twin in sps else ""
        print(f"{label:<16} {batches[label]:>5} {t.median('update_cpu'):>13.0f} {cpu[label]:>12.0f} {t.cores():>6.2f} "
              f"{sps[label]:>8.1f} "
              f"{sps[label] / sps['SBX SAC-CRM']:>12.2f} {sps[label] / sps['SB3 SAC-CRM']:>12.2f} {same:>13} {same_cpu:>5}")
    for prefix in ("SB3", "SBX"):
        big, small = (timings[f"{prefix} {name}"].median("update_cpu") for name in ("SAC-CRM", "fixed batch"))
        nb, ns = batches[f"{prefix} SAC-CRM"], batches[f"{prefix} fixed batch"]
        per_sample = (big - small) / (nb - ns)
        print(f"{prefix} update CPU time = {small - per_sample * ns:.0f} µs fixed + {per_sample:.1f} µs per sample "
              f"(a line through batch {ns} and {nb}, 2x256)")


# -- part 3: XLA settings in worker processes -------------------------------------
def worker(backend: str, threads: int = 1) -> int:
    """``--worker``: builds one baseline learner, then answers ``block`` requests from stdin.

    ``threads`` is the learner's ``torch_threads``.

    Prints ``READY {json}`` once built; for each ``block COMP LEARN FLIP``
    line, one :func:`measure_block` as ``BLOCK {json}``; exits at ``quit``
    or end of input.
    """
    if os.environ.get(ONE_CORE) == "1":  # before JAX starts its threads, which inherit it
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    setup = make(backend, torch_threads=threads)
    info = {"backend": backend, "torch threads": th.get_num_threads(), "XLA_FLAGS": os.environ.get("XLA_FLAGS"),
            "cores": sorted(os.sched_getaffinity(0))}
    if backend == "sbx":
        import jax

        info.update(jax=jax.__version__, device=str(jax.devices()[0]))
    print("READY " + json.dumps(info), flush=True)
    for line in sys.stdin:
        words = line.split()
        if not words or words[0] == "quit":
            break
        comp, learn, flip = (int(w) for w in words[1:4])
        print("BLOCK " + json.dumps(measure_block(setup.model, setup.batch_size, comp, learn, bool(flip))), flush=True)
    setup.env.close()
    return 0


class Worker:
    """A ``--worker`` subprocess with its own ``XLA_FLAGS``, driven over its pipes."""

    def __init__(self, label: str, backend: str, xla_flags: str | None, one_core: bool = False, threads: int = 1) -> None:
        env = dict(os.environ)
        env.pop("XLA_FLAGS", None)
        env.pop(ONE_CORE, None)
        if xla_flags is not None:
            env["XLA_FLAGS"] = xla_flags
        if one_core:
            env[ONE_CORE] = "1"
        self.label = label
        self.stderr = tempfile.TemporaryFile()
        self.proc = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--worker", backend,
                                      "--worker-threads", str(threads)], env=env,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.stderr, text=True)
        self.info = json.loads(self._expect("READY"))

    def _expect(self, prefix: str) -> str:
        for line in self.proc.stdout:
            if line.startswith(prefix + " "):
                return line[len(prefix) + 1:].strip()
        self.stderr.seek(0)
        tail = self.stderr.read().decode(errors="replace")[-3000:]
        raise RuntimeError(f"worker {self.label!r} ended (exit {self.proc.wait()}) before {prefix}:\n{tail}")

    def block(self, comp_steps: int, learn_steps: int, learn_first: bool) -> dict[str, float]:
        """One :func:`measure_block` in the worker."""
        self.proc.stdin.write(f"block {comp_steps} {learn_steps} {int(learn_first)}\n")
        self.proc.stdin.flush()
        return json.loads(self._expect("BLOCK"))

    def close(self) -> None:
        """Asks the worker to quit and waits for it."""
        with contextlib.suppress(BrokenPipeError, OSError):
            self.proc.stdin.write("quit\n")
            self.proc.stdin.close()
        try:
            self.proc.wait(timeout=120)
        except subprocess.TimeoutExpired:
            self.proc.kill()  # our own child
        self.stderr.close()


def xla_part(rounds: int, comp_steps: int, learn_steps: int) -> dict[str, Timings]:
    """:class:`Timings` of SB3 SAC-CRM and of SBX SAC-CRM under each of :data:`XLA_VARIANTS`, one worker each."""
    specs = [("SB3 SAC-CRM", "sb3", None, False, 1), ("SB3 SAC-CRM, 2 torch threads", "sb3", None, False, 2)]
    specs += [(f"SBX, {label}", "sbx", flags, one, 1) for label, flags, one in XLA_VARIANTS]
    workers = []
    try:
        for label, backend, flags, one, threads in specs:  # one at a time: a building worker slows the others' blocks
            workers.append(Worker(label, backend, flags, one, threads))
            print(f"  worker ready: {label} {workers[-1].info}", flush=True)
        timings = {w.label: Timings() for w in workers}
        for k in range(rounds):
            for w in workers if k % 2 == 0 else list(reversed(workers)):
                timings[w.label].record(w.block(comp_steps, learn_steps, learn_first=k % 2 == 1))
            print(f"  round {k + 1}/{rounds} done, load average {os.getloadavg()[0]:.1f}", flush=True)
        return timings
    finally:
        for w in workers:
            w.close()


def report_xla(timings: dict[str, Timings], steps: int) -> tuple[float, float]:
    """Prints part 3; returns SBX-with-XLA's-defaults over SB3 SAC-CRM: steps/s ratio and CPU-time ratio."""
    sps = {label: t.steps_per_second() for label, t in timings.items()}
    cpu = {label: t.median("learn_cpu") for label, t in timings.items()}
    base = f"SBX, {XLA_VARIANTS[0][0]}"  # the default setting
    print(f"\n3. XLA CPU settings, SAC-CRM batch 700, 2x256, one worker process each "
          f"({len(timings['SB3 SAC-CRM'].blocks['learn'])} interleaved blocks of {steps} learn steps, medians; "
          "ratios of wall-clock steps/s; CPU µs per step: the process's, every thread)")
    print(f"{'learner':<50} {'steps/s':>8} {'vs default':>11} {'vs SB3':>7} {'CPU µs':>7} {'CPU vs SB3':>11} "
          f"{'cores (max)':>11} {'action CPU':>11} {'update CPU':>11}   blocks (steps/s)")
    for label, t in timings.items():
        cores = f"{t.cores():.2f} ({t.cores(max):.2f})"
        print(f"{label:<50} {sps[label]:>8.1f} {sps[label] / sps[base]:>11.2f} {sps[label] / sps['SB3 SAC-CRM']:>7.2f} "
              f"{cpu[label]:>7.0f} {cpu['SB3 SAC-CRM'] / cpu[label]:>11.2f} {cores:>11} "
              f"{t.median('action_cpu'):>11.0f} {t.median('update_cpu'):>11.0f}   "
              + ", ".join(f"{1e6 / x:.1f}" for x in t.blocks["learn"]))
    return sps[base] / sps["SB3 SAC-CRM"], cpu["SB3 SAC-CRM"] / cpu[base]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="short blocks (noisier)")
    parser.add_argument("--part", choices=("all", "breakdown", "settings", "xla"), default="all",
                        help="breakdown: part 1; settings: parts 1 and 2; xla: part 3; all (default): 1 to 3")
    parser.add_argument("--worker", choices=("sb3", "sbx"), help=argparse.SUPPRESS)
    parser.add_argument("--worker-threads", type=int, default=1, help=argparse.SUPPRESS)
    args = parser.parse_args()
    th.set_num_threads(1)
    if args.worker:
        return worker(args.worker, args.worker_threads)
    rounds, comp_steps, learn_steps, sample_calls = (2, 15, 40, 40) if args.quick else (7, 40, 100, 200)
    xla_rounds, xla_comp, xla_steps = (2, 15, 40) if args.quick else (7, 30, 100)
    print(f"{TASK}, SAC-CRM; torch {th.__version__} on 1 thread; {os.cpu_count()} CPU cores, load average "
          f"{os.getloadavg()[0]:.1f} at the start; this process's XLA_FLAGS="
          f"{os.environ.get('XLA_FLAGS', '(unset: XLA picks its threads)')}", flush=True)
    ratio, source = None, ""
    if args.part != "xla":
        labels = list(BASELINES) if args.part == "breakdown" else list(LEARNERS)
        timings, samples, batches = in_process(labels, rounds, comp_steps, learn_steps, sample_calls)
        report_breakdown(timings, samples, batches)
        if args.part != "breakdown":
            report_settings(timings, batches)
        ratio = timings["SB3 SAC-CRM"].median("learn") / timings["SBX SAC-CRM"].median("learn")
        cpu_ratio = timings["SB3 SAC-CRM"].median("learn_cpu") / timings["SBX SAC-CRM"].median("learn_cpu")
        source = "in-process model.learn blocks"
    if args.part in ("all", "xla"):
        xla_ratio, xla_cpu_ratio = report_xla(xla_part(xla_rounds, xla_comp, xla_steps), xla_steps)
        if ratio is None:
            ratio, cpu_ratio, source = xla_ratio, xla_cpu_ratio, "worker blocks, XLA default"
    passed = ratio >= GOAL and cpu_ratio >= GOAL
    print(f"\nSBX SAC-CRM vs SB3 SAC-CRM on Ant task 3, default settings ({source}): {ratio:.3f}x in wall-clock "
          f"steps/s, {cpu_ratio:.3f}x in CPU time per step (goal >= {GOAL} on both): {'PASS' if passed else 'FAIL'}; "
          f"load average {os.getloadavg()[0]:.1f} at the end")
    return 0 if passed else 1


if __name__ == "__main__":
    np.random.seed(0)
    sys.exit(main())
