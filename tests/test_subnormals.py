"""Runs flush subnormal floats to zero while they compute, restore the caller's float mode, and lose nothing that matters."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from rmdsl.runs.config import make_config
from rmdsl.learners.subnormals import flushing, flushing_subnormals

TINY_RUN = {
    "task": "rmdsl/Point1D-Task1-v0", "algo": "ddpg", "method": "crm", "total_steps": 200, "progress": False,
    "net_arch": [16], "learning_starts": 50, "max_episode_steps": 100, "buffer_size": 1000,
    "eval_every": 100, "eval_episodes": 1, "checkpoint_every": 100,
}


@pytest.fixture(autouse=True)
def ieee_first():
    if not th.set_flush_denormal(False):
        pytest.skip("this CPU cannot flush subnormals")
    yield  # tests/conftest.py turns the flush off after every test anyway


def test_flushing_reads_the_mode_torch_sets():
    assert not flushing() and np.nextafter(0.0, 1.0) * 1.0 > 0.0
    th.set_flush_denormal(True)
    # FTZ/DAZ is the CPU's mode, not torch's: float32 tensors, float64 and Python floats all flush.
    assert flushing() and float(th.tensor([1e-40], dtype=th.float32).mul(1.0)) == 0.0
    assert np.nextafter(0.0, 1.0) * 1.0 == 0.0
    th.set_flush_denormal(False)
    assert not flushing()


@pytest.mark.parametrize("before", [False, True])
def test_the_block_flushes_and_puts_back_the_mode_it_found(before):
    th.set_flush_denormal(before)
    with flushing_subnormals() as supported:
        assert supported and flushing()
    assert flushing() is before
    with pytest.raises(KeyError), flushing_subnormals():
        raise KeyError("an error inside the block")
    assert flushing() is before


def test_training_and_evaluation_flush_and_restore(tmp_path, monkeypatch):
    import importlib

    from rmdsl.learners import train

    # import_module: the package's `train` attribute is the function, not this module
    train_module = importlib.import_module("rmdsl.learners.training")
    evaluation = importlib.import_module("rmdsl.learners.evaluation")

    seen = []

    def recording(real):
        def wrapper(*args, **kwargs):
            seen.append((real.__name__, flushing()))
            return real(*args, **kwargs)
        return wrapper

    monkeypatch.setattr(train_module, "build", recording(train_module.build))
    monkeypatch.setattr(evaluation, "load_model", recording(evaluation.load_model))
    train(make_config(TINY_RUN), tmp_path / "run")
    assert not flushing()
    evaluation.evaluate_run(tmp_path / "run", episodes=1)
    assert not flushing()
    assert ("build", True) in seen and ("load_model", True) in seen and all(f for _, f in seen), seen


def test_flushing_subnormal_weights_changes_a_forward_pass_by_less_than_float_resolution():
    rng = np.random.default_rng(0)
    layer = th.nn.Linear(64, 64)
    with th.no_grad():
        dead = th.from_numpy(rng.random(64) < 0.5)
        layer.weight[dead] = th.from_numpy(rng.uniform(1e-42, 1e-39, (int(dead.sum()), 64)).astype(np.float32))
    x = th.randn(32, 64)
    exact = layer(x).detach()
    with flushing_subnormals():
        flushed = layer(x).detach()
    # a subnormal weight times an input of order 1 adds less than 1e-37 to a sum of order 1e-2
    np.testing.assert_allclose(flushed.numpy(), exact.numpy(), rtol=0, atol=1e-30)
