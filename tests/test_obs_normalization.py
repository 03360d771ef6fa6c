"""Observation normalisation inside the networks (rmdsl.learners.obs_normalization)."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from rmdsl.cli import main
from rmdsl.runs.config import make_config
from rmdsl.learners.factory import build, load_model
from rmdsl.learners.obs_normalization import ObservationNormalizer, ObsNormalizationCallback, find_normalizer
from rmdsl.learners.resolved_run import ResolvedRun

TASK = "rmdsl/Point1D-Task1-v0"


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        hnp.arrays(np.float64, st.tuples(st.integers(1, 6), st.just(5)), elements=st.floats(-1e3, 1e3)),
        min_size=1,
        max_size=6,
    )
)
def test_running_statistics_equal_those_of_all_observations(batches):
    norm = ObservationNormalizer(env_dim=3, epsilon=1e-12)
    for b in batches:
        norm.update(b)
    data = np.concatenate(batches)[:, :3]
    np.testing.assert_allclose(norm.mean.numpy(), data.mean(axis=0), rtol=1e-7, atol=1e-6)
    np.testing.assert_allclose(norm.var.numpy(), data.var(axis=0), rtol=1e-6, atol=1e-5)
    assert float(norm.count) == pytest.approx(len(data))


def test_machine_part_untouched_and_env_part_the_same_for_every_machine_state():
    norm = ObservationNormalizer(env_dim=2, clip=5.0)
    norm.update(np.array([[0.0, 10.0, 1, 0], [2.0, 30.0, 0, 1]]))
    real = th.tensor([[1.0, 20.0], [100.0, -3.0]])
    outs = []
    for u in range(3):  # the same real observation with each one-hot machine state, as CRM samples it
        one_hot = th.zeros(2, 3)
        one_hot[:, u] = 1
        out = norm(th.cat((real, one_hot), dim=1))
        assert th.equal(out[:, 2:], one_hot)
        outs.append(out[:, :2])
    assert all(th.equal(outs[0], o) for o in outs[1:])
    expected = (real.double() - th.tensor([1.0, 20.0])) / th.sqrt(th.tensor([1.0, 100.0]) + 1e-8)
    np.testing.assert_allclose(outs[0].numpy(), expected.clamp(-5, 5).numpy(), rtol=1e-5)
    assert float(outs[0][1, 0]) == 5.0  # clipped


def _config(**kw):
    return make_config({"task": TASK, "algo": "sac", "method": "crm", "normalize_obs": True, "learning_starts": 50, **kw})


def test_one_normalizer_shared_by_every_network_and_fed_real_observations_only():
    setup = build(_config())
    model = setup.model
    norm = find_normalizer(model)
    assert norm is not None and norm.env_dim == model.observation_space.shape[0] - setup.task.machine.num_states
    extractors = [model.actor.features_extractor, model.critic.features_extractor, model.critic_target.features_extractor]
    assert all(e.normalizer is norm for e in extractors)
    model.learn(300, callback=ObsNormalizationCallback())
    assert float(norm.count) == pytest.approx(300)  # one update per real step, none per counterfactual sample
    batch = model.replay_buffer.sample(64)
    out = norm(batch.observations)
    assert th.equal(out[:, norm.env_dim :], batch.observations[:, norm.env_dim :])


def test_statistics_survive_save_and_load(tmp_path):
    setup = build(_config())
    model = setup.model
    model.learn(200, callback=ObsNormalizationCallback())
    model.save(tmp_path / "m.zip")
    loaded = load_model(ResolvedRun.resolve(_config(), setup.task), tmp_path / "m.zip", setup.env)
    a, b = find_normalizer(model), find_normalizer(loaded)
    assert th.equal(a.mean, b.mean) and th.equal(a.var, b.var) and th.equal(a.count, b.count)
    assert loaded.actor.features_extractor.normalizer is loaded.critic.features_extractor.normalizer


def test_resume_continues_the_statistics(tmp_path, capsys):
    run = tmp_path / "run"
    common = ["--no-progress", "--set", "normalize_obs=true", "--set", "learning_starts=50", "--set", "eval_every=0"]
    assert main(["train", TASK, "--steps", "300", "--out", str(run), "--set", "checkpoint_every=100", *common]) == 0
    assert main(["train", "--resume", str(run), "--steps", "500", "--no-progress"]) == 0
    from stable_baselines3 import SAC

    norm = find_normalizer(SAC.load(run / "final_model.zip"))
    assert float(norm.count) == pytest.approx(500)


def test_hrm_options_normalise_the_env_part():
    config = make_config({"task": "rmdsl/Point1D-Task5-v0", "method": "hrm", "normalize_obs": True, "learning_starts": 50})
    setup = build(config)
    norm = find_normalizer(setup.model)
    assert norm is not None and norm.env_dim == setup.model.env_dim
    setup.model.learn(200, callback=ObsNormalizationCallback())
    assert float(norm.count) == pytest.approx(200)


def test_ppo_is_refused():
    from rmdsl.errors import RmdslError

    with pytest.raises(RmdslError, match="normalize_obs applies to the off-policy learners and HRM"):
        make_config({"task": TASK, "algo": "ppo", "normalize_obs": True})
