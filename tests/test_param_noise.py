"""Adaptive parameter noise and the baselines-style DDPG (rmdsl.learners.baselines_ddpg)."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from rmdsl.envs import make_env
from rmdsl.learners.baselines_ddpg import BaselinesDDPG
from rmdsl.learners.crm_buffer import CounterfactualMachine, CRMReplayBuffer
from rmdsl.learners.param_noise import AdaptiveParamNoise, action_distance, perturb_into, perturbed_copy
from rmdsl.learners.resolved_run import ResolvedRun


def _actor(seed=0):
    th.manual_seed(seed)
    return th.nn.Sequential(th.nn.Linear(6, 32), th.nn.ReLU(), th.nn.Linear(32, 3), th.nn.Tanh())


@pytest.mark.parametrize("initial", [3.0, 1e-4])
def test_adaptation_moves_sigma_towards_the_desired_action_stddev(initial):
    actor = _actor()
    obs = th.randn(256, 6, generator=th.Generator().manual_seed(1))
    noise = AdaptiveParamNoise(initial_stddev=initial, desired_action_stddev=0.2)
    probe = perturbed_copy(actor)
    gen = th.Generator().manual_seed(2)
    distances = []
    for _ in range(1500):
        perturb_into(probe, actor, noise.current_stddev, gen)
        d = action_distance(actor, probe, obs)
        noise.adapt(d)
        distances.append(d)
    late = np.array(distances[-300:])
    # The first distance is far from the target; the adapted ones straddle it.
    assert abs(distances[0] - 0.2) > 0.1
    assert 0.12 < np.median(late) < 0.3
    assert (late > 0.2).any() and (late < 0.2).any()


def test_adapt_is_the_multiplicative_rule():
    noise = AdaptiveParamNoise(0.2, 0.2, adoption_coefficient=1.01)
    noise.adapt(0.5)
    assert noise.current_stddev == pytest.approx(0.2 / 1.01)
    noise.adapt(0.1)
    noise.adapt(0.1)
    assert noise.current_stddev == pytest.approx(0.2 * 1.01)


@pytest.mark.parametrize("kwargs", [{"initial_stddev": 0.0}, {"desired_action_stddev": float("nan")}, {"adoption_coefficient": 1.0}])
def test_bad_noise_settings_are_refused(kwargs):
    with pytest.raises(ValueError):
        AdaptiveParamNoise(**kwargs)


def test_perturbation_has_the_requested_stddev_and_leaves_the_source_alone():
    actor = _actor()
    before = [p.clone() for p in actor.parameters()]
    probe = perturbed_copy(actor)
    perturb_into(probe, actor, 0.05, th.Generator().manual_seed(0))
    with th.no_grad():
        diffs = th.cat([(a - b).flatten() for a, b in zip(probe.parameters(), actor.parameters())])
    assert float(diffs.std()) == pytest.approx(0.05, rel=0.1)
    assert all(th.equal(a, b) for a, b in zip(before, actor.parameters()))
    assert not any(p.requires_grad for p in probe.parameters())


def _model(**kwargs):
    env = make_env("rmdsl/Point1D-Task1-v0")
    task = env.task
    defaults = dict(
        actor_lr=1e-4,
        critic_lr=1e-3,
        critic_l2=1e-2,
        param_noise=0.2,
        train_freq=100,
        gradient_steps=50,
        learning_starts=100,
        tau=0.01,
        batch_size=64 * task.machine.non_terminal_count,
        seed=0,
        replay_buffer_class=CRMReplayBuffer,
        replay_buffer_kwargs={"machine": CounterfactualMachine(task.machine.tables)},
    )
    defaults.update(kwargs)
    return BaselinesDDPG("MlpPolicy", env, **defaults)


def test_separate_learning_rates_and_save_load(tmp_path):
    model = _model()
    assert model.actor.optimizer.param_groups[0]["lr"] == 1e-4
    assert model.critic.optimizer.param_groups[0]["lr"] == 1e-3
    model.learn(600)
    assert model._n_updates == 250  # 50 updates after each 100 steps, from step 200 (learning_starts=100)
    sigma = model.param_noise.current_stddev
    assert sigma != 0.2  # adapted
    model.save(tmp_path / "m.zip")
    loaded = BaselinesDDPG.load(tmp_path / "m.zip", env=model.get_env())
    assert loaded.param_noise.current_stddev == sigma
    assert loaded.actor.optimizer.param_groups[0]["lr"] == 1e-4
    assert loaded.critic.optimizer.param_groups[0]["lr"] == 1e-3
    obs = model.get_env().reset()
    np.testing.assert_allclose(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])


def test_critic_penalty_is_half_the_squared_hidden_weights():
    model = _model(critic_l2=0.5)
    linears = [m for m in model.critic.qf0.modules() if isinstance(m, th.nn.Linear)]
    expected = 0.5 * sum(0.5 * float((m.weight.detach() ** 2).sum()) for m in linears[:-1])
    assert model.critic_penalty().item() == pytest.approx(expected, rel=1e-6)


def test_exploration_uses_one_perturbation_per_episode():
    model = _model()
    obs = np.zeros((1, model.observation_space.shape[0]), dtype=np.float32)
    first = model.exploration_action(obs)
    np.testing.assert_array_equal(first, model.exploration_action(obs))  # same episode: same policy
    model.episode_started()
    assert not np.array_equal(first, model.exploration_action(obs))  # new episode: new perturbation
    clean = model.actor(model.policy.obs_to_tensor(obs)[0]).detach().numpy()
    assert not np.allclose(first, clean)


def test_hrm_options_learn_with_baselines_ddpg_and_keep_sigma_across_save(tmp_path):
    from rmdsl.runs.config import make_config
    from rmdsl.learners.factory import build, load_model
    from rmdsl.runs.presets import load_preset

    config = make_config(load_preset("original-ddpg-hrm").settings, {"task": "rmdsl/Point1D-Task5-v0", "total_steps": 400})
    setup = build(config)
    model = setup.model
    assert isinstance(model.option_model, BaselinesDDPG)
    assert model.controller.learning_starts == 100
    assert [m.out_features for m in model.controller.q.modules() if isinstance(m, th.nn.Linear)][:2] == [64, 64]
    model.learn(400)
    assert model.option_model._n_updates == 200  # 50 updates after each 100 steps (learning_starts 0)
    model.option_model.param_noise.current_stddev = sigma = 0.1234  # as if adapted
    model.save(tmp_path / "hrm.zip")
    loaded = load_model(ResolvedRun.resolve(config, setup.task), tmp_path / "hrm.zip", setup.env)
    assert loaded.option_model.param_noise.current_stddev == sigma
