"""Runs flush subnormal floats to zero, which keeps L2-shrunk critics fast and changes no result that matters."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from rmdsl.learners.config import make_config
from rmdsl.learners.factory import build, configure_torch, load_model
from rmdsl.learners.resolved_run import ResolvedRun

SUBNORMAL = 1e-40  # below float32's smallest normal, 1.18e-38


def flushing() -> bool:
    """Whether torch currently treats subnormal float32 values as zero (torch has no getter for it)."""
    return float(th.tensor([SUBNORMAL], dtype=th.float32).mul(1.0)) == 0.0


@pytest.fixture
def flush_off():
    if not th.set_flush_denormal(False):
        pytest.skip("this CPU cannot flush subnormals")
    yield  # tests/conftest.py turns the flush off again after every test


def test_configure_torch_flushes_subnormals_and_sets_threads(flush_off):
    assert not flushing()
    threads = th.get_num_threads()
    try:
        configure_torch(make_config({"task": "rmdsl/Point1D-Task1-v0", "torch_threads": 1}))
        assert flushing()
        assert th.get_num_threads() == 1
    finally:
        th.set_num_threads(threads)


def test_build_and_load_model_configure_torch(flush_off, tmp_path):
    config = make_config({"task": "rmdsl/Point1D-Task1-v0", "algo": "ddpg", "method": "crm", "progress": False, "torch_threads": 0})
    setup = build(config)
    assert flushing()
    setup.model.save(tmp_path / "m.zip")
    th.set_flush_denormal(False)
    load_model(ResolvedRun.resolve(config), tmp_path / "m.zip", setup.env)
    assert flushing()


def test_flushing_subnormal_weights_changes_a_forward_pass_by_less_than_float_resolution(flush_off):
    rng = np.random.default_rng(0)
    layer = th.nn.Linear(64, 64)
    with th.no_grad():
        dead = th.from_numpy(rng.random(64) < 0.5)
        layer.weight[dead] = th.from_numpy(rng.uniform(1e-42, 1e-39, (int(dead.sum()), 64)).astype(np.float32))
    x = th.randn(32, 64)
    exact = layer(x).detach()
    th.set_flush_denormal(True)
    flushed = layer(x).detach()
    # a subnormal weight times an input of order 1 adds less than 1e-37 to a sum of order 1e-2
    np.testing.assert_allclose(flushed.numpy(), exact.numpy(), rtol=0, atol=1e-30)


def test_a_run_flushes_python_floats_too():
    # FTZ/DAZ is the CPU's state, not torch's: float64, numpy and Python's own floats flush as well.
    configure_torch(make_config({"task": "rmdsl/Point1D-Task1-v0", "torch_threads": 0}))
    if not flushing():
        pytest.skip("this CPU cannot flush subnormals")
    tiny = np.nextafter(0.0, 1.0)  # 5e-324, the smallest float64
    assert tiny * 1.0 == 0.0 and float(tiny) * 1.0 == 0.0


def test_the_next_test_gets_ieee_subnormals_back():
    # Runs after the test above (file order): the conftest fixture undid its flush, so
    # Hypothesis's st.floats, which refuses to run under a flush, works in later tests.
    assert not flushing()
    assert np.nextafter(0.0, 1.0) * 1.0 > 0.0
