"""HRM's controller settings go through the batch and memory checks like the main keys.

Each case must fail with exit 2 and a message naming the key before anything
large is allocated (the checks run before the model is built), so these run
with a few steps and no memory guard.
"""

from __future__ import annotations

import pytest

from rmdsl.cli import main
from rmdsl.learners import factory
from rmdsl.learners.resolved_run import ResolvedRun


@pytest.fixture(autouse=True)
def _sixteen_gib(monkeypatch):
    # The memory check compares with physical memory: fix it so the cases
    # fail the same way on a machine with terabytes.
    monkeypatch.setattr(factory, "physical_memory", lambda: 16 * 1024**3)


def _train(tmp_path, capsys, *sets: str) -> tuple[int, str]:
    argv = ["train", "rmdsl/Point1D-Task5-v0", "--method", "hrm", "--steps", "10", "--no-progress",
            "--out", str(tmp_path / "run")]
    for s in sets:
        argv += ["--set", s]
    capsys.readouterr()
    code = main(argv)
    err = capsys.readouterr().err
    assert "internal error" not in err and "Traceback" not in err, err
    return code, err


@pytest.mark.parametrize("setting, names", [
    ("hrm_controller_buffer_size=1e12", ["controller replay", "hrm_controller_buffer_size"]),
    ("hrm_controller_net_arch=[65536, 65536, 65536]", ["controller networks", "hrm_controller_net_arch"]),
])
def test_controller_memory_is_checked(tmp_path, capsys, setting, names):
    code, err = _train(tmp_path, capsys, setting)
    assert code == 2, err
    assert "GiB of memory" in err
    for name in names:
        assert name in err, err
    assert not (tmp_path / "run" / "checkpoints").exists()


@pytest.mark.parametrize("sets", [
    ["hrm_controller_batch_size=1e12"],
    ["hrm_controller_buffer_size=100", "hrm_controller_batch_size=101"],
])
def test_controller_batch_at_most_its_buffer(tmp_path, capsys, sets):
    code, err = _train(tmp_path, capsys, *sets)
    assert code == 2, err
    assert "hrm_controller_batch_size" in err and "hrm_controller_buffer_size" in err, err


def test_controller_net_arch_falls_back_to_net_arch(tmp_path, capsys):
    code, err = _train(tmp_path, capsys, "net_arch=[65536, 65536, 65536]")
    assert code == 2, err
    assert "controller networks" in err, err


def test_estimate_counts_the_controller_for_hrm_only():
    from rmdsl.compiler.shipped import resolve_task
    from rmdsl.runs.config import make_config

    task = resolve_task("rmdsl/Point1D-Task5-v0")
    hrm = make_config({"task": "rmdsl/Point1D-Task5-v0", "method": "hrm"})
    cross = make_config({"task": "rmdsl/Point1D-Task5-v0", "method": "cross"})
    env = factory.build_env(ResolvedRun.resolve(cross, task), shaped=False)
    try:
        parts = factory.memory_estimate(hrm, task, env, 100)
        obs_dim = env.observation_space.shape[0]
        assert parts["controller replay"] == hrm.hrm_controller_buffer_size * (2 * obs_dim * 4 + 28)
        assert "controller replay" not in factory.memory_estimate(cross, task, env, 100)
    finally:
        env.close()
