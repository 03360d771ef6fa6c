"""PPO-CRM: relabelled copies against the BDD machine, buffer layout, truncation, save/load, cost."""

from __future__ import annotations


import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

import rmdsl
from rmdsl.envs.registration import task_for_id
from rmdsl.envs.vec import make_vec_env
from rmdsl.errors import RmdslError
from rmdsl.learners.crm_buffer import CounterfactualMachine
from rmdsl.learners.crm_ppo import CRMPPO
from rmdsl.learners.shaping import potentials
from rmdsl.learners.resolved_run import ResolvedRun

# Labels change every few steps under a random policy: copies move, terminate and restart often.
TOY = """
task toy "Right, then left, then right again."
env "HalfCheetah-v5" { exclude_current_positions_from_observation = false }
max_steps 20
start x ~ uniform(-0.3, 0.3)
prop right = x >= 0.1
prop left  = x <= -0.1
spec right then left then right
reward complete 10
reward step     reward_ctrl
"""
TASK5 = "rmdsl/Point1D-Task5-v0"
SMALL = {"n_steps": 64, "batch_size": 64, "n_epochs": 2, "policy_kwargs": {"net_arch": [32, 32]}, "device": "cpu"}


@pytest.fixture(autouse=True)
def _one_thread():
    before = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(before)


def _task(name):
    return rmdsl.parse_and_compile(TOY) if name == "toy" else task_for_id(name)


def _vec_env(task, n_envs=2, max_episode_steps=None):
    def make():
        if isinstance(task, str):
            return Monitor(rmdsl.make_env(task, max_episode_steps=max_episode_steps))
        return Monitor(rmdsl.make_env(task, env_id="rmdsl/PointMass1D-v0", max_episode_steps=max_episode_steps))

    return DummyVecEnv([make] * n_envs)


class _Recorder(BaseCallback):
    """Keeps every step's infos and dones."""

    def __init__(self):
        super().__init__()
        self.infos, self.dones = [], []

    def _on_rollout_start(self):
        self.infos, self.dones = [], []  # only the last rollout

    def _on_step(self):
        self.infos.append([dict(i) for i in self.locals["infos"]])
        self.dones.append(np.array(self.locals["dones"], dtype=bool))
        return True


def _rollout(model, rollouts=1):
    """Collects ``rollouts`` rollouts without training; returns the last one's infos."""
    model.train = lambda: None
    rec = _Recorder()
    model.learn(rollouts * model.n_steps * model.n_envs, callback=rec)
    return rec


def _model(task, *, n_envs=2, shaping=False, max_counterfactuals=None, seed=0, max_episode_steps=None, **kw):
    t = _task(task) if isinstance(task, str) else task
    env = _vec_env(t if task != TASK5 else TASK5, n_envs, max_episode_steps)
    phi = potentials(t.machine.tables, 0.9) if shaping else None
    cm = CounterfactualMachine(t.machine.tables, phi, gamma=0.99)
    model = CRMPPO("MlpPolicy", env, machine=cm, max_counterfactuals=max_counterfactuals, seed=seed, **{**SMALL, **kw})
    return t, model


def _values(model, obs):
    with th.no_grad():
        return model.policy.predict_values(th.as_tensor(np.asarray(obs, dtype=np.float32))).numpy().reshape(-1)


def _brute_force(task, model, rec, phi):
    """Copies recomputed from the recorded labels with the BDD-based machine (no tables)."""
    m = task.machine
    cf = model.last_counterfactuals
    n_steps, n_envs, d = model.n_steps, model.n_envs, model.env_dim
    out = {}
    for k, ubar in enumerate(cf.states.tolist()):
        for e in range(n_envs):
            u, start = ubar, True
            for t in range(n_steps):
                if start:
                    u = ubar
                info = rec.infos[t][e]
                u2, r = m.step(u, info["rm_labels"], info)
                env_term = info["rm_env_terminated"]
                done = (u2 in m.terminal) or env_term
                if phi is not None:
                    r += 0.99 * (0.0 if env_term else phi[u2]) - phi[u]
                boot = bool(rec.dones[t][e]) and not done
                if boot:
                    final = np.concatenate((info["terminal_observation"][:d], np.eye(m.num_states)[u2]))
                    r_boot = r + model.gamma * _values(model, final[None])[0]
                else:
                    r_boot = r
                out[t, k, e] = (u, start, u2, r, done, boot, r_boot)
                start = done or bool(rec.dones[t][e])
                u = u2
    return out


# (1) relabelled copies == brute force with the BDD machine ---------------------------
@pytest.mark.parametrize("shaping", [False, True])
@pytest.mark.parametrize("name", ["toy", TASK5])
def test_copies_match_the_machine(name, shaping):
    task, model = _model(name, shaping=shaping, max_episode_steps=20 if name == TASK5 else None)
    rec = _rollout(model)
    cf = model.last_counterfactuals
    phi = potentials(task.machine.tables, 0.9) if shaping else None
    ref = _brute_force(task, model, rec, phi)
    buf, E, n = model.rollout_buffer, model.n_envs, task.machine.num_states
    for (t, k, e), (u, start, u2, r, done, boot, r_boot) in ref.items():
        col = (1 + k) * E + e
        assert cf.u[t, k, e] == u and cf.next_u[t, k, e] == u2
        assert bool(cf.episode_starts[t, k, e]) == start and bool(buf.episode_starts[t, col]) == start
        assert bool(cf.dones[t, k, e]) == done and bool(cf.bootstrap[t, k, e]) == boot
        assert cf.rewards[t, k, e] == pytest.approx(r, abs=1e-6)
        assert buf.rewards[t, col] == pytest.approx(r_boot, rel=1e-5, abs=1e-4)
        assert np.argmax(buf.observations[t, col, -n:]) == u
    # The real column: the machine's rewards for the real states (+ SB3's truncation bootstrap).
    for t in range(model.n_steps):
        for e in range(E):
            info = rec.infos[t][e]
            assert np.argmax(buf.observations[t, e, -n:]) == info["rm_state"]
            r = info["rm_reward"]
            if phi is not None:
                r += 0.99 * (0.0 if info["rm_env_terminated"] else phi[info["rm_next_state"]]) - phi[info["rm_state"]]
            if info.get("TimeLimit.truncated", False):
                r += model.gamma * _values(model, info["terminal_observation"][None])[0]
            assert buf.rewards[t, e] == pytest.approx(r, rel=1e-5, abs=1e-4)
    if not shaping:
        np.testing.assert_allclose(buf.rewards[:, :E], model.real_rollout_buffer.rewards, rtol=1e-5, atol=1e-4)
    if name == "toy":  # the toy exercises every path
        assert cf.dones.any() and cf.bootstrap.any()
        # Restarts after a copy's own end, not at a real episode start.
        assert (cf.episode_starts[1:] & ~np.asarray(rec.dones[:-1])[:, None, :]).any()
        assert len(set(cf.u.reshape(-1).tolist())) == len(cf.states)


# (2) the augmented buffer ---------------------------------------------------------------
@pytest.mark.parametrize("max_cf", [None, 2])
def test_augmented_buffer_layout(max_cf):
    task, model = _model("toy", max_counterfactuals=max_cf)
    live = [u for u in task.machine.states if u not in task.machine.terminal]
    k = len(live) if max_cf is None else max_cf
    E, n, d = model.n_envs, task.machine.num_states, model.env_dim
    chosen = set()
    for _ in range(4):
        rec = _rollout(model)
        buf, real, cf = model.rollout_buffer, model.real_rollout_buffer, model.last_counterfactuals
        assert buf.n_envs == E * (1 + k) and buf.buffer_size == model.n_steps
        assert buf.observations.shape == (model.n_steps, E * (1 + k), d + n)
        assert len(cf.states) == k and list(cf.states) == sorted(set(cf.states.tolist()))
        assert set(cf.states) <= set(live)
        chosen.add(tuple(cf.states.tolist()))
        np.testing.assert_array_equal(buf.observations[:, :E], real.observations)
        np.testing.assert_array_equal(buf.values[:, :E], real.values)
        np.testing.assert_array_equal(buf.log_probs[:, :E], real.log_probs)
        for j in range(k):
            cols = slice((1 + j) * E, (2 + j) * E)
            np.testing.assert_array_equal(buf.observations[:, cols, :d], real.observations[:, :, :d])
            np.testing.assert_array_equal(buf.observations[:, cols, d:], np.eye(n)[cf.u[:, j]])
            np.testing.assert_array_equal(buf.actions[:, cols], real.actions)
            with th.no_grad():
                obs = th.as_tensor(buf.observations[:, cols].reshape(-1, d + n))
                v, lp, _ = model.policy.evaluate_actions(obs, th.as_tensor(real.actions.reshape(-1, 1)))
            np.testing.assert_allclose(buf.values[:, cols], v.numpy().reshape(model.n_steps, E), rtol=1e-5, atol=1e-6)
            lp = lp.numpy().reshape(model.n_steps, E)
            np.testing.assert_allclose(buf.log_probs[:, cols], lp, rtol=1e-5, atol=1e-6)
        assert rec.dones  # a rollout was recorded
    if max_cf is not None:
        assert len(chosen) > 1  # a fresh draw per rollout


def test_without_copies_it_is_ppo():
    """``max_counterfactuals=0`` reproduces SB3's PPO buffer (GAE, truncation bootstrap) exactly."""
    task, model = _model("toy", max_counterfactuals=0)
    _rollout(model)
    ppo = PPO("MlpPolicy", _vec_env(task), seed=0, **SMALL)  # seeds torch again: build it after the rollout
    ppo.train = lambda: None
    ppo.learn(ppo.n_steps * ppo.n_envs)
    a, b = model.rollout_buffer, ppo.rollout_buffer
    assert a.n_envs == b.n_envs
    for name in ("observations", "actions", "episode_starts", "values", "log_probs"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for name in ("rewards", "advantages", "returns"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-5, atol=1e-4, err_msg=name)


# (3) truncation is never termination ----------------------------------------------------
def test_truncation_bootstraps_and_is_never_done():
    _, model = _model(TASK5, max_episode_steps=20)
    rec = _rollout(model)
    buf, cf, m = model.rollout_buffer, model.last_counterfactuals, model.machine
    E, d, n = model.n_envs, model.env_dim, m.num_states
    truncated = np.array([[i.get("TimeLimit.truncated", False) for i in step] for step in rec.infos])
    assert truncated.sum() >= 4  # steps 19, 39, 59 of each env
    env_term = np.array([[i["rm_env_terminated"] for i in step] for step in rec.infos])
    # Copies end only on their own termination.
    np.testing.assert_array_equal(cf.dones, m.terminal[cf.next_u] | env_term[:, None, :])
    checked = 0
    for t, e in zip(*np.nonzero(truncated)):
        for j in range(len(cf.states)):
            col = (1 + j) * E + e
            if cf.dones[t, j, e]:
                continue
            assert cf.bootstrap[t, j, e]
            final = np.concatenate((rec.infos[t][e]["terminal_observation"][:d], np.eye(n)[cf.next_u[t, j, e]]))
            v = _values(model, final[None])[0]
            assert v != 0
            assert buf.rewards[t, col] == pytest.approx(cf.rewards[t, j, e] + model.gamma * v, rel=1e-5, abs=1e-5)
            # Cut off, not terminated: the return is the bootstrapped reward, the next step a new episode.
            assert buf.returns[t, col] == pytest.approx(buf.rewards[t, col], rel=1e-5, abs=1e-5)
            if t + 1 < model.n_steps:
                assert buf.episode_starts[t + 1, col] == 1
            checked += 1
    assert checked > 0


# Task 5, 60 steps: the rollout ends with a truncation; the toy: copies' states change often.
@pytest.mark.parametrize("name,n_steps", [(TASK5, 60), (TASK5, 64), ("toy", 64)])
def test_gae_per_column(name, n_steps):
    _, model = _model(name, max_episode_steps=20, n_steps=n_steps, batch_size=n_steps)
    rec = _rollout(model)
    buf, cf = model.rollout_buffer, model.last_counterfactuals
    E, d, n, T = model.n_envs, model.env_dim, model.machine.num_states, n_steps
    if name == TASK5:
        assert rec.dones[-1].all() == (n_steps == 60)
    last_obs = np.asarray(model._last_obs)
    for c in range(buf.n_envs):
        j, e = divmod(c, E)
        if j == 0:
            last_end, last_obs_c = rec.dones[-1][e], last_obs[e]
        else:
            last_end = rec.dones[-1][e] or cf.dones[-1, j - 1, e]
            last_obs_c = np.concatenate((last_obs[e, :d], np.eye(n)[cf.next_u[-1, j - 1, e]]))
        next_v = 0.0 if last_end else _values(model, last_obs_c[None])[0]
        gae, adv = 0.0, np.zeros(T)
        for t in reversed(range(T)):
            if t < T - 1:
                end, next_v = buf.episode_starts[t + 1, c], buf.values[t + 1, c]
            else:
                end = last_end
            delta = buf.rewards[t, c] + model.gamma * next_v * (1 - end) - buf.values[t, c]
            gae = delta + model.gamma * model.gae_lambda * (1 - end) * gae
            adv[t] = gae
        np.testing.assert_allclose(buf.advantages[:, c], adv, rtol=1e-4, atol=1e-4)


# (4) learn, save, load, predict ---------------------------------------------------------
def test_learn_save_load_predict(tmp_path):
    from rmdsl.runs.config import make_config
    from rmdsl.learners.factory import build_env, load_model
    from rmdsl.learners.training import train

    config = make_config(
        {
            "task": TASK5,
            "algo": "ppo",
            "method": "crm",
            "n_steps": 64,
            "batch_size": 96,
            "n_epochs": 2,
            "net_arch": [32, 32],
            "total_steps": 128,
            "max_episode_steps": 50,
            "checkpoint_every": 0,
            "eval_every": 0,
            "progress": False,
        }
    )
    result = train(config, tmp_path / "run")
    assert result.steps == 128
    path = tmp_path / "run" / "final_model.zip"
    data, _, _ = load_from_zip_file(path)
    assert {"real_rollout_buffer", "rollout_buffer", "last_counterfactuals", "_record"}.isdisjoint(data)
    assert data["max_counterfactuals"] is None and isinstance(data["machine"], CounterfactualMachine)
    assert path.stat().st_size < 200_000

    task = task_for_id(TASK5)
    env = build_env(ResolvedRun.resolve(config, task), shaped=False)
    model = load_model(ResolvedRun.resolve(config, task), path, env)
    assert isinstance(model, CRMPPO) and model.num_copies == 5
    assert model.rollout_buffer.n_envs == 6 and model.real_rollout_buffer.n_envs == 1
    np.testing.assert_array_equal(model.machine.next_state, task.machine.tables.next_state)
    obs = np.stack([env.reset(seed=s)[0] for s in range(5)])
    again = CRMPPO.load(path, device="cpu")  # no env: predict only
    np.testing.assert_allclose(model.predict(obs, deterministic=True)[0], again.predict(obs, deterministic=True)[0])
    for a, b in zip(model.policy.state_dict().values(), again.policy.state_dict().values()):
        th.testing.assert_close(a, b)
    model.learn(64, reset_num_timesteps=False)  # the rebuilt buffers train
    assert model.num_timesteps == 192
    action, _ = model.predict(obs[0], deterministic=True)
    assert action.shape == (1,) and np.isfinite(action).all()


def test_batched_vec_env_gives_the_same_buffer():
    cm = CounterfactualMachine(task_for_id(TASK5).machine.tables)
    buffers = []
    for batched in (True, False):
        env = make_vec_env(TASK5, 2, seed=0, batched=batched, max_episode_steps=30)
        model = CRMPPO("MlpPolicy", env, machine=cm, seed=0, **SMALL)
        _rollout(model)
        buffers.append(model.rollout_buffer)
    a, b = buffers
    for name in ("observations", "actions", "rewards", "episode_starts", "values", "log_probs", "advantages"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-6, atol=1e-6, err_msg=name)


def test_bad_setups():
    task = _task("toy")
    cm = CounterfactualMachine(task.machine.tables)
    with pytest.raises(RmdslError, match="machine"):
        CRMPPO("MlpPolicy", _vec_env(task, 1), **SMALL)
    with pytest.raises(RmdslError, match="max_counterfactuals"):
        CRMPPO("MlpPolicy", _vec_env(task, 1), machine=cm, max_counterfactuals=-1, **SMALL)
    with pytest.raises(RmdslError, match="VecNormalize"):
        CRMPPO("MlpPolicy", VecNormalize(_vec_env(task, 1)), machine=cm, **SMALL)
    dict_env = DummyVecEnv([lambda: Monitor(rmdsl.make_env(task, env_id="rmdsl/PointMass1D-v0", obs_mode="dict"))])
    with pytest.raises(RmdslError, match="flat"):
        CRMPPO("MultiInputPolicy", dict_env, machine=cm, **SMALL)
    with pytest.warns(UserWarning, match="augmented buffer"):
        CRMPPO("MlpPolicy", _vec_env(task, 1), machine=cm, **{**SMALL, "batch_size": 100})


# (5) cost grows linearly with the number of copies --------------------------------------
def test_cost_is_linear_in_the_number_of_copies():
    """The work, counted in network rows, not wall-clock time (which a loaded machine distorts).

    Each copy costs one evaluation of every recorded step; the value network
    also sees each column's last observation and the bootstrapped
    truncations, at most one row per step and column.
    """
    n_steps, n_envs = 256, 2
    for k in (1, 2, 4):
        _, model = _model(TASK5, max_counterfactuals=k, n_envs=n_envs, n_steps=n_steps, policy_kwargs={"net_arch": [64, 64]})
        _rollout(model)
        rows = {"evaluate_actions": 0, "predict_values": 0}
        for name in rows:
            inner = getattr(model.policy, name)

            def counted(obs, *args, _inner=inner, _name=name):
                rows[_name] += len(obs)
                return _inner(obs, *args)

            setattr(model.policy, name, counted)
        model._fill_augmented(model.rollout_buffer)
        assert rows["evaluate_actions"] == k * n_steps * n_envs, (k, rows)
        assert (1 + k) * n_envs <= rows["predict_values"] <= (1 + k) * n_envs * (n_steps + 1), (k, rows)


# (6) learning ---------------------------------------------------------------------------
# gSDE (state-dependent exploration noise, drawn once per rollout) drives the point mass
# consistently in one direction, which is what finds the only reward (1000 at x >= 10);
# with PPO's default independent Gaussian noise the mass random-walks and never got
# there in 30k steps. 8 envs give 8 noise draws per rollout; with 4 envs, 1 seed in 6
# stayed unsolved. With this config every seed of 0-13 was solved (deterministic
# evaluation, all 5 episodes > 900) at every evaluation from 20k steps to 30k.
LEARN = {
    "n_steps": 256,
    "batch_size": 512,
    "n_epochs": 5,
    "learning_rate": 1e-3,
    "use_sde": True,
    "sde_sample_freq": -1,
    "policy_kwargs": {"net_arch": [64, 64]},
    "device": "cpu",
}
LEARN_ENVS = 8
LEARN_STEPS = 12 * 256 * LEARN_ENVS  # 24,576 steps, 12 rollouts


# Two seeds run in CI (about 12 s each on 2 cores); the third with -m slow.
@pytest.mark.parametrize("seed", [0, 1, pytest.param(2, marks=pytest.mark.slow)])
def test_ppo_crm_solves_point1d_task5(seed):
    from rmdsl.learners.training import evaluate

    task = task_for_id(TASK5)
    env = DummyVecEnv([lambda: Monitor(rmdsl.make_env(TASK5))] * LEARN_ENVS)
    model = CRMPPO("MlpPolicy", env, machine=CounterfactualMachine(task.machine.tables), seed=seed, **LEARN)
    model.learn(LEARN_STEPS)
    stats = evaluate(model, rmdsl.make_env(TASK5), episodes=5, seed=100)
    assert stats["min_return"] > 900, stats
