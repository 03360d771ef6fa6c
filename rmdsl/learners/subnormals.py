"""Subnormal floats flushed to zero while a run computes, and restored after it.

Why: weights that critic L2 (``critic_l2``, the original DDPG's 1e-2) drives
towards zero become subnormal (float32 below 1.2e-38), and CPU arithmetic on
subnormal operands takes a slow path. In the ``original-ddpg-crm`` reference
run at 185k steps, 55% of the critic's second-layer weights were subnormal
and one critic forward pass took 35 ms instead of 0.7 ms; the run went from
16 to about 190 steps/s once they were flushed (``benchmarks/README.md``).
TensorFlow, which the original code ran on, flushes them on CPU by default.

What flushing is: the CPU's flush-to-zero and denormals-are-zero modes
(FTZ/DAZ, set by ``torch.set_flush_denormal``). They are per-thread CPU
state, not torch state, so they reach everything the thread computes:
float32 and float64, torch, numpy and Python's own floats. That is why
:func:`flushing_subnormals` is a context manager around a run's
computation (``rmdsl.learners.training.train`` and ``rmc eval``), which puts
back the mode it found: code that uses rmdsl as a library keeps IEEE
arithmetic outside a run. Values below 1.2e-38 (float32) or 2.2e-308
(float64) are all that change, and GPUs are unaffected.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch as th

__all__ = ["flushing", "flushing_subnormals"]

#: The smallest normal float64; half of it is subnormal, so it flushes to zero under FTZ.
_SMALLEST_NORMAL = float.fromhex("0x1p-1022")


def flushing() -> bool:
    """Whether this thread flushes subnormal results to zero now (neither torch nor Python has a getter)."""
    return _SMALLEST_NORMAL * 0.5 == 0.0  # a global operand, so Python cannot fold it at compile time


@contextlib.contextmanager
def flushing_subnormals() -> Iterator[bool]:
    """Flushes subnormals to zero inside the block, then restores the mode found on entry.

    Also a decorator (``@flushing_subnormals()``), as ``train`` and
    ``evaluate_run`` use it: each call then gets its own block.

    Yields:
        Whether this CPU can flush (``torch.set_flush_denormal`` says False
        where it cannot, e.g. without SSE3; the block then runs unchanged).
    """
    was = flushing()
    supported = th.set_flush_denormal(True)
    try:
        yield supported
    finally:
        th.set_flush_denormal(was)
