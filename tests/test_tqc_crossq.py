"""TQC and CrossQ (sb3-contrib) with CRM: learning, shaping, observation normalisation, run files.

Both read exactly what SAC reads from a CRM batch (observations, actions,
next observations, rewards, dones; ``tests/test_sbx_backend.py`` checks the
batches are the same on every learner): TQC's quantile critics regress on
``r + γ(1 - done)·Z(s', a')``, and CrossQ puts observations and next
observations through its batch-renormalised critic in one pass, so its
statistics are those of the counterfactual mixture, which is the data it
learns from. CrossQ has no target networks, hence no ``tau``.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from rmdsl.cli import main
from rmdsl.errors import RmdslError
from rmdsl.learners import evaluate, make_config, train
from rmdsl.learners.crm_buffer import CRMReplayBuffer
from rmdsl.learners.factory import build, build_env, load_model
from rmdsl.learners.obs_normalization import ObsNormalizationCallback, find_normalizer
from rmdsl.learners.resolved_run import ResolvedRun
from rmdsl.runs.run_dir import RunDir
from tests.test_learning import SETTINGS

TOY = "rmdsl/Point1D-Task1-v0"


# -- learning ---------------------------------------------------------------
#: Steps per run, within the torch SAC-CRM test's 8000 (tests/test_learning.py).
#: On seed 0 (evaluated every 1000 steps), CrossQ-CRM first made >= 5 round
#: trips after 2000 steps (17) and TQC-CRM after 4000 (28).
BUDGETS = {"tqc": 5_000, "crossq": 4_000}


def _final_eval(tmp_path, algo: str, seed: int) -> dict:
    out = tmp_path / f"{algo}-{seed}"
    over = {"method": "crm", "algo": algo, "seed": seed, "total_steps": BUDGETS[algo]}
    assert train(make_config(SETTINGS, over), out).steps == BUDGETS[algo]
    run = ResolvedRun.resolve(make_config(SETTINGS, over, {"max_episode_steps": 1000}))
    env = build_env(run, shaped=False)
    model = load_model(run, out / "final_model.zip", env)
    return evaluate(model, env, episodes=3, seed=1000 + seed)


# Slow: torch's TQC and CrossQ updates cost about 3x SAC's here (about 35 ms a
# step on the loaded 2-core machine), so one run takes 2-3 minutes, more than
# this file's share of the suite. ``pytest -m slow tests/test_tqc_crossq.py``.
@pytest.mark.slow
@pytest.mark.parametrize("algo", ["crossq", "tqc"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_crm_makes_at_least_five_round_trips(tmp_path, algo, seed):
    result = _final_eval(tmp_path, algo, seed)
    assert result["mean_completions"] >= 5, result  # per 1000-step episode


# -- settings -----------------------------------------------------------------
def test_crm_uses_the_counterfactual_buffer_with_shaping():
    for algo in ("tqc", "crossq"):
        config = make_config({"task": "rmdsl/Point1D-Task3-v0", "algo": algo, "shaping": True, "net_arch": [16],
                              "learning_starts": 0})
        setup = build(config)
        buf = setup.model.replay_buffer
        assert isinstance(buf, CRMReplayBuffer)
        expected = ResolvedRun.resolve(config).potentials
        np.testing.assert_array_equal(buf.machine.potentials, expected)
        assert setup.batch_size == setup.model.batch_size == 100 * setup.task.machine.non_terminal_count
        assert setup.model.gamma == 0.99 and setup.model.learning_rate == 3e-4
    assert not hasattr(setup.model, "critic_target")  # CrossQ: no target networks, tau does not apply


def test_hrm_learns_options_with_tqc_not_crossq():
    from rmdsl.runs.algorithms import names

    assert names(hrm_option=True) == ("sac", "td3", "ddpg", "dqn", "tqc")
    assert make_config({"task": TOY, "method": "hrm", "algo": "tqc"}).algo == "tqc"
    with pytest.raises(RmdslError, match="HRM's option policies are learned with ddpg, sac, td3, tqc"):
        make_config({"task": TOY, "method": "hrm", "algo": "crossq"})


def test_crossq_refuses_a_batch_of_one():
    with pytest.raises(RmdslError, match="batch_size must be at least 2 for crossq"):
        make_config({"task": TOY, "algo": "crossq", "batch_size": 1})


@pytest.mark.parametrize("algo", ["tqc", "crossq"])
def test_observation_normaliser_is_shared_and_fed_real_observations(algo):
    config = make_config({"task": TOY, "algo": algo, "normalize_obs": True, "learning_starts": 50, "net_arch": [16]})
    setup = build(config)
    model = setup.model
    norm = find_normalizer(model)
    assert norm is not None and norm.env_dim == model.observation_space.shape[0] - setup.task.machine.num_states
    nets = [model.actor, model.critic] + ([model.critic_target] if algo == "tqc" else [])
    assert all(net.features_extractor.normalizer is norm for net in nets)  # one set of statistics
    model.learn(150, callback=ObsNormalizationCallback())
    assert float(norm.count) == pytest.approx(150)  # the real observations only, not the counterfactual ones
    obs = th.as_tensor(np.stack([setup.env.observation_space.sample() for _ in range(4)]))
    normed = model.actor.features_extractor(obs)
    k = setup.task.machine.num_states
    assert th.equal(normed[:, -k:], obs[:, -k:])  # the machine state is left as it is


# -- run directories -------------------------------------------------------------
FAST = ["--set", "net_arch=[32, 32]", "--set", "learning_starts=100", "--set", "max_episode_steps=100",
        "--set", "eval_episodes=1", "--set", "buffer_size=5000", "--set", "eval_every=0", "--no-progress"]


@pytest.mark.parametrize("algo,extra", [("tqc", ["--shaping"]), ("crossq", ["--set", "normalize_obs=true"])])
def test_checkpoint_resume_and_eval(tmp_path, capsys, algo, extra):
    out = tmp_path / "run"
    assert main(["train", TOY, "--algo", algo, "--steps", "200", "--out", str(out), "--set", "checkpoint_every=100",
                 *FAST, *extra]) == 0
    assert main(["train", "--resume", str(out), "--steps", "300", "--no-progress"]) == 0
    assert "resuming from checkpoint step-000000200" in capsys.readouterr().err
    run = RunDir(out)
    assert run.latest_checkpoint().name == "step-000000300"
    assert sum(int(r["length"]) for r in run.read_rows("episodes.csv")) == 300
    config = make_config(run.read_config())
    resolved = ResolvedRun.resolve(config, run.read_task())
    model = load_model(resolved, out / "final_model.zip", build_env(resolved, shaped=False))
    assert type(model).__name__ == {"tqc": "TQC", "crossq": "CrossQ"}[algo] and model.num_timesteps == 300
    if algo == "crossq":
        assert float(find_normalizer(model).count) == pytest.approx(300)  # statistics resumed, not restarted
    capsys.readouterr()
    assert main(["eval", str(out), "--episodes", "1"]) == 0
    assert "completions:" in capsys.readouterr().out
