"""HRM: options from machine edges, the option buffer against the machine itself, the controller, the learner API."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor

import rmdsl
from rmdsl.envs.factory import make_env
from rmdsl.runs.config import make_config
from rmdsl.learners.backends import backend
from rmdsl.learners.hrm import HRM, Controller, OptionMachine, OptionReplayBuffer, hrm_options, option_edges
from rmdsl.learners.methods import HRM_METHOD
from rmdsl.learners.resolved_run import ResolvedRun
from rmdsl.learners.shaping import potentials
from tests.conftest import TASKS

th.set_num_threads(1)

TASK_FILES = sorted(p.relative_to(TASKS).as_posix() for p in TASKS.glob("*/*.rm"))
EXPECTED_OPTIONS = {
    "half_cheetah/task1.rm": 2,
    "half_cheetah/task2.rm": 5,
    "half_cheetah/task3.rm": 6,
    "half_cheetah/task4.rm": 3,
    "half_cheetah/task5.rm": 5,
    "ant/task1.rm": 2,
    "ant/task2.rm": 5,
    "ant/task3.rm": 8,
    # The MuJoCo suite's example tasks: marks or targets in order, one option per step of the order.
    "hopper/task1.rm": 3,
    "humanoid/task1.rm": 2,
    "pusher/task1.rm": 2,
    "reacher/task1.rm": 3,
    "swimmer/task1.rm": 2,
    "walker2d/task1.rm": 3,
    # MiniGrid's office: coffee or mail first (2), the other (2), the office (1), and a plant from each of those 4.
    "minigrid/office.rm": 9,
    # The maze's rooms in order (bottom-left, top-right, bottom-left): one option per step of the order.
    "point_maze/task1.rm": 3,
}
ENV_DIM = 3
POINT5 = "rmdsl/Point1D-Task5-v0"
#: The point mass with actions left, stay, right: HRM's options are then learned with DQN.
DISCRETE = "rmdsl/PointMass1DDiscrete-v0"


def _machine(rel):
    return rmdsl.load_task(TASKS / rel).machine


def _possible_label_sets(m):
    t = m.tables
    return [t.labels_of(v) for v in np.flatnonzero(t.possible)]


# -- options -------------------------------------------------------------------
def test_every_task_file_is_covered():
    assert set(TASK_FILES) == set(EXPECTED_OPTIONS)


@pytest.mark.parametrize("rel", TASK_FILES)
def test_option_edges_are_the_state_changing_edges(rel):
    m = _machine(rel)
    options = option_edges(m)
    assert len(options) == EXPECTED_OPTIONS[rel]
    # From the edge list (several edges between one pair count once) ...
    assert options == sorted({(e.source, e.target) for e in m.edges if e.source != e.target})
    # ... and from stepping the machine on every possible valuation (BDD guards, no tables).
    terms = {name: 0.0 for e in m.edges for name in e.reward.term_names}  # the values do not matter here
    stepped = {
        (u, m.step(u, labels, terms)[0])
        for u in m.states
        if u not in m.terminal
        for labels in _possible_label_sets(m)
    }
    assert options == sorted(p for p in stepped if p[0] != p[1])
    with_loops = option_edges(m, self_loops=True)
    assert with_loops == sorted(stepped)
    assert set(options) < set(with_loops)
    assert all(u not in m.terminal for u, _ in with_loops)
    # None of the benchmark machines has a dead end, so HRM adds nothing.
    assert hrm_options(m) == options


def test_dead_ends_get_their_self_loop():
    m = _machine("half_cheetah/task5.rm")
    # Make state 2 a non-terminal sink: every valuation keeps it there.
    edges = [e for e in m.edges if e.source != 2] + [
        rmdsl.Edge(2, 2, rmdsl.Guard.true(), rmdsl.Reward.of(0.0, {"reward_ctrl": 1.0}))
    ]
    sink = m.with_changes(edges=tuple(edges))
    assert (2, 3) not in option_edges(sink) and (2, 2) not in option_edges(sink)
    assert (2, 2) in hrm_options(sink)
    assert set(hrm_options(sink)) == set(option_edges(sink)) | {(2, 2)}


# -- the option buffer ------------------------------------------------------------
def _fill(rel, size=60, shaping=False, r_min=-5.0, r_max=7.0, seed=0, prune=True, act_space=None):
    task = rmdsl.load_task(TASKS / rel)
    m = task.machine
    options = hrm_options(m)
    phi = potentials(m.tables, 0.9) if shaping else None
    om = OptionMachine(m.tables, options, r_min, r_max, phi, gamma=0.99)
    obs_space = spaces.Box(-10, 10, shape=(ENV_DIM + len(options),), dtype=np.float32)
    act_space = act_space or spaces.Box(-1, 1, shape=(2,), dtype=np.float32)
    buf = OptionReplayBuffer(size, obs_space, act_space, device="cpu", machine=om, prune=prune)
    rng = np.random.default_rng(seed)
    possible = np.flatnonzero(m.tables.possible)
    stored = []
    for _ in range(size):
        # Wrapped observations: env part, then a one-hot machine state (ignored by the buffer).
        obs = np.concatenate([rng.normal(size=ENV_DIM), np.eye(m.num_states)[0]]).astype(np.float32)
        nxt = np.concatenate([rng.normal(size=ENV_DIM), np.eye(m.num_states)[0]]).astype(np.float32)
        if isinstance(act_space, spaces.Discrete):
            act = np.array([rng.integers(act_space.n)])
        else:
            act = rng.uniform(-1, 1, size=2).astype(np.float32)
        vid = int(rng.choice(possible))
        term = float(rng.normal(-0.3, 0.1))
        env_term = bool(rng.random() < 0.05)
        done = env_term or bool(rng.random() < 0.1)
        info = {"rm_valuation": vid, "rm_terms": [term], "rm_env_terminated": env_term}
        buf.add(obs[None], nxt[None], act[None], np.zeros(1), np.array([done]), [info])
        stored.append((obs, nxt, act, vid, term, env_term, done))
    return m, options, phi, buf, stored


def _reference(m, option, labels, term, env_term, phi, r_min, r_max, gamma=0.99):
    """The option experience straight from the machine definition."""
    u1, u2 = option
    un, r = m.step(u1, labels, {"reward_ctrl": term})
    if phi is not None:
        r += gamma * (0.0 if env_term else phi[un]) - phi[u1]
    done = env_term or un != u1
    if u1 != u2 and un == u2:
        r += r_max
    elif done:
        r += r_min
    return r, done


def _valid_reference(m, options, stored):
    """(t, option id) pairs the original keeps: u1 reachable from an option source under the previous labels."""
    sources = sorted({u for u, _ in options})
    valid, prev = [], None
    for t, (*_, vid, _term, _et, done) in enumerate(stored):
        if prev is None:
            allowed = set(sources)
        else:
            allowed = {m.step(u, m.tables.labels_of(prev), {"reward_ctrl": 0.0})[0] for u in sources}
        valid += [(t, o) for o, (u1, _) in enumerate(options) if u1 in allowed]
        prev = None if done else vid
    return valid


@pytest.mark.parametrize("rel", ["half_cheetah/task3.rm", "ant/task3.rm"])
@pytest.mark.parametrize("shaping", [False, True])
def test_expansion_matches_machine(rel, shaping):
    m, options, phi, buf, stored = _fill(rel, shaping=shaping)
    k = len(options)
    reached = ended = 0
    for t, (obs, nxt, act, vid, term, env_term, _) in enumerate(stored):
        for o, option in enumerate(options):
            s = buf._expand(np.array([t]), np.array([0]), np.array([o]))
            r, done = _reference(m, option, m.tables.labels_of(vid), term, env_term, phi, -5.0, 7.0)
            so, sn = s.observations.numpy()[0], s.next_observations.numpy()[0]
            np.testing.assert_allclose(so[:ENV_DIM], obs[:ENV_DIM])
            np.testing.assert_allclose(sn[:ENV_DIM], nxt[:ENV_DIM])
            np.testing.assert_array_equal(so[ENV_DIM:], np.eye(k)[o])
            np.testing.assert_array_equal(sn[ENV_DIM:], np.eye(k)[o])
            np.testing.assert_allclose(s.actions.numpy()[0], act)
            assert s.rewards.item() == pytest.approx(r, rel=1e-5, abs=1e-4)
            assert bool(s.dones.item()) == done
            reached += option[0] != option[1] and m.transition(option[0], m.tables.labels_of(vid))[0] == option[1]
            ended += done
    assert reached > 0 and ended > reached  # both the r_max and the r_min branches were exercised


@pytest.mark.parametrize("rel", ["half_cheetah/task3.rm", "minigrid/office.rm"])
def test_expansion_with_discrete_actions_matches_machine(rel):
    # DQN options: the action is stored as an integer and comes back as SB3's DQN gathers it,
    # a [batch, 1] tensor that .long() turns into indices of the Q-values.
    m, options, _, buf, stored = _fill(rel, act_space=spaces.Discrete(7))
    assert np.issubdtype(buf.actions.dtype, np.integer)
    t = np.repeat(np.arange(len(stored)), len(options))
    o = np.tile(np.arange(len(options)), len(stored))
    s = buf._expand(t, np.zeros_like(t), o)
    assert s.actions.shape == (len(t), 1)
    q = th.arange(7.0).repeat(len(t), 1)
    gathered = th.gather(q, dim=1, index=s.actions.long()).numpy()[:, 0]
    np.testing.assert_array_equal(gathered, [stored[i][2][0] for i in t])
    for row, (ti, oi) in enumerate(zip(t, o)):
        obs, nxt, _, vid, term, env_term, _ = stored[ti]
        r, done = _reference(m, options[oi], m.tables.labels_of(vid), term, env_term, None, -5.0, 7.0)
        np.testing.assert_allclose(s.observations.numpy()[row], np.concatenate([obs[:ENV_DIM], np.eye(len(options))[oi]]))
        np.testing.assert_allclose(s.next_observations.numpy()[row], np.concatenate([nxt[:ENV_DIM], np.eye(len(options))[oi]]))
        assert s.rewards[row].item() == pytest.approx(r, rel=1e-5, abs=1e-4)
        assert bool(s.dones[row].item()) == done


@pytest.mark.parametrize("rel", ["half_cheetah/task5.rm", "ant/task3.rm"])
def test_sampling_respects_pruning_and_is_uniform(rel):
    m, options, _, buf, stored = _fill(rel, size=40, seed=3)
    valid = _valid_reference(m, options, stored)
    assert len(valid) < len(stored) * len(options)  # pruning removed something
    for t in range(len(stored)):
        prev = stored[t - 1][3] if t and not stored[t - 1][6] else -1
        states = buf.machine.valid_states(prev)
        expected = {u for (tt, o) in valid if tt == t for u in [options[o][0]]}
        assert (states is None and expected == {u for u, _ in options}) or (
            states & {u for u, _ in options}
        ) == expected
    t_idx, _, o_idx = buf._pairs(60_000)
    pairs = list(zip(t_idx.tolist(), o_idx.tolist()))
    assert set(pairs) == set(valid)
    counts = dict.fromkeys(valid, 0)
    for p in pairs:
        counts[p] += 1
    expected = len(pairs) / len(valid)
    chi2 = sum((c - expected) ** 2 / expected for c in counts.values())
    dof = len(valid) - 1
    assert chi2 < dof + 5 * np.sqrt(2 * dof), (chi2, dof)
    # SB3's own sample() path (via _get_samples) keeps to relevant options too.
    s = buf._get_samples(np.arange(len(stored)))
    o = np.argmax(s.observations.numpy()[:, ENV_DIM:], axis=1)
    assert set(zip(range(len(stored)), o.tolist())) <= set(valid)


def test_without_pruning_every_pair_is_used():
    _, options, _, buf, stored = _fill("ant/task3.rm", size=20, prune=False)
    t_idx, _, o_idx = buf._pairs(20_000)
    assert len(set(zip(t_idx.tolist(), o_idx.tolist()))) == len(stored) * len(options)


def test_buffer_memory_is_one_transition_per_step():
    _, options, _, buf, _ = _fill("ant/task3.rm", size=1000)
    plain_obs = 2 * 1000 * (ENV_DIM + len(options)) * 4
    assert buf.nbytes < plain_obs + 1000 * (2 * 4 + 4 + 4 + 4 + 1) + 1


# -- controller -------------------------------------------------------------------
def _controller(rel="ant/task3.rm", exploration=0.5, seed=0):
    m = _machine(rel)
    om = OptionMachine(m.tables, hrm_options(m))
    obs_dim = ENV_DIM + m.num_states
    c = Controller(obs_dim, om.in_state, [16], th.nn.ReLU, 1e-3, 8, exploration, 100, 0, 10, th.device("cpu"), seed)
    return m, om, c, obs_dim


@pytest.mark.parametrize("exploration", [0.0, 0.5, 1.0])
def test_controller_never_picks_invalid_options(exploration):
    m, om, c, _ = _controller(exploration=exploration)
    rng = np.random.default_rng(0)
    with th.no_grad():  # make invalid options look best everywhere
        c.q[-1].bias.copy_(th.tensor([100.0 * (i + 1) for i in range(om.num_options)]))
    picked = set()
    for _ in range(100):
        for u in m.states:
            if u in m.terminal:
                continue
            obs = np.concatenate([rng.normal(size=ENV_DIM), np.eye(m.num_states)[u]])
            o = c.act(obs, u, explore=True)
            assert om.options[o][0] == u
            picked.add(o)
    if exploration > 0:
        assert picked == set(range(om.num_options))  # state 0's two options both get explored


def test_controller_target_maxes_over_valid_options_only():
    m, om, c, obs_dim = _controller()
    rng = np.random.default_rng(1)
    n = 32
    batch = {
        "obs": rng.normal(size=(n, obs_dim)).astype(np.float32),
        "option": rng.integers(0, om.num_options, size=n),
        "reward": rng.normal(size=n).astype(np.float32),
        "next_obs": rng.normal(size=(n, obs_dim)).astype(np.float32),
        "done": (rng.random(n) < 0.3).astype(np.float32),
        "discount": (0.99 ** rng.integers(1, 50, size=n)).astype(np.float32),
        "next_state": rng.integers(0, m.num_states, size=n),
    }
    with th.no_grad():
        c.q_target[-1].bias.copy_(th.linspace(-50, 50, om.num_options))
        q_next = c.q_target(th.as_tensor(batch["next_obs"])).numpy()
    expected = []
    for i in range(n):
        valid = [o for o, (u1, _) in enumerate(om.options) if u1 == batch["next_state"][i]]
        best = max(q_next[i, valid]) if valid else 0.0
        expected.append(batch["reward"][i] + batch["discount"][i] * (1 - batch["done"][i]) * best)
    np.testing.assert_allclose(c.target(batch).numpy(), expected, rtol=1e-5, atol=1e-4)


def test_controller_learns_a_two_way_choice():
    # State 0 of Ant task 3 has two options; the SMDP rewards favour option 1.
    m, om, c, _ = _controller(exploration=0.0)
    first = [o for o, (u1, _) in enumerate(om.options) if u1 == 0]
    obs = np.concatenate([np.zeros(ENV_DIM), np.eye(m.num_states)[0]])
    for _ in range(300):
        for o in first:
            nxt_state = om.options[o][1]
            nxt = np.concatenate([np.zeros(ENV_DIM), np.eye(m.num_states)[nxt_state]])
            c.add(obs, o, 1.0 if o == first[1] else 0.0, nxt, True, 0.9, nxt_state)
            c.train_step()
    assert c.act(obs, 0, explore=False) == first[1]


# -- the learner -------------------------------------------------------------------
FAST = {
    "task": POINT5,
    "method": "hrm",
    "algo": "ddpg",
    "net_arch": [32, 32],
    "learning_starts": 100,
    "buffer_size": 5000,
    "batch_size": 64,
    "hrm_r_max": 100.0,
    "hrm_controller_batch_size": 16,
}


def _hrm(steps_env=200, **overrides):
    if overrides.get("algo") == "dqn":
        overrides.setdefault("env_id", DISCRETE)
    cfg = make_config(FAST, overrides)
    task = rmdsl.load_task(TASKS / "half_cheetah/task5.rm")
    env = Monitor(make_env(POINT5, max_episode_steps=steps_env, env_id=cfg.env_id))
    return HRM_METHOD.from_config(cfg, task, env, batch_size=cfg.batch_size, controller_learning_starts=2), env, task, cfg


class _Recorder(BaseCallback):
    def __init__(self):
        super().__init__()
        self.calls = 0
        self.episodes = 0
        self.started = self.ended = False
        self.n_envs = None

    def _on_training_start(self):
        self.started = True
        self.n_envs = self.training_env.num_envs

    def _on_step(self):
        self.calls += 1
        (info,) = self.locals["infos"]
        assert {"rm_state", "rm_next_state", "rm_valuation"} <= set(info)
        if self.locals["dones"][0]:
            self.episodes += 1
            assert "episode" in info  # Monitor's summary
        return True

    def _on_training_end(self):
        self.ended = True


@pytest.mark.parametrize("algo", ["ddpg", "sac", "td3", "tqc", "dqn"])
def test_learn_save_load_predict(tmp_path, algo):
    model, env, task, cfg = _hrm(algo=algo)
    assert model.options == [(0, 1), (1, 2), (2, 3), (3, 4), (4, 5)]
    rec = _Recorder()
    model.learn(total_timesteps=300, callback=rec, log_interval=None)
    assert model.num_timesteps == 300 and rec.calls == 300 and rec.started and rec.ended
    assert rec.n_envs == 1 and rec.episodes == 1  # 200-step episodes
    assert model.replay_buffer.pos == 300
    assert model.option_model._n_updates > 0
    assert model.controller.steps >= 2  # at least the truncated episode's option
    model.learn(total_timesteps=50, reset_num_timesteps=False)
    assert model.num_timesteps == 350

    model.save(tmp_path / "model.zip")
    model.save_replay_buffer(tmp_path / "replay_buffer.pkl")
    loaded = HRM_METHOD.load(ResolvedRun.resolve(cfg, task=task), tmp_path / "model.zip", env, backend(cfg))
    loaded.load_replay_buffer(tmp_path / "replay_buffer.pkl")
    assert loaded.num_timesteps == 350
    assert loaded.replay_buffer.pos == 350 and loaded.controller.replay.pos == model.controller.replay.pos
    for p, q in zip(model.option_model.policy.parameters(), loaded.option_model.policy.parameters()):
        assert th.equal(p, q)
    for p, q in zip(model.controller.q.parameters(), loaded.controller.q.parameters()):
        assert th.equal(p, q)
    if algo in ("sac", "tqc"):
        assert th.equal(model.option_model.log_ent_coef, loaded.option_model.log_ent_coef)

    obs, _ = env.reset(seed=5)
    a1, state = model.predict(obs, deterministic=True)
    a2, _ = loaded.predict(obs, deterministic=True)
    assert state is None and a1.shape == env.action_space.shape and env.action_space.contains(a1)
    np.testing.assert_allclose(a1, a2)
    batch, _ = model.predict(np.stack([obs, obs]), deterministic=True)
    assert batch.shape == (2, *env.action_space.shape)
    # Loaded models keep learning (on a fresh episode).
    loaded.learn(total_timesteps=20, reset_num_timesteps=False)
    assert loaded.num_timesteps == 370


def test_dqn_options_copy_their_target_and_anneal_epsilon_as_sb3s_own_loop_does():
    # HRM steps the env itself, so DQN's per-step hook (target copy, ε schedule) must run once per step.
    interval, fraction, starts, total = 40, 0.5, 50, 200
    model, _, _, _ = _hrm(algo="dqn", target_update_interval=interval, exploration_fraction=fraction,
                          learning_starts=starts)
    dqn = model.option_model
    seen = []

    class Check(BaseCallback):
        def _on_step(self):
            same = all(th.equal(p, q) for p, q in zip(dqn.q_net.parameters(), dqn.q_net_target.parameters()))
            seen.append((model.num_timesteps, same, dqn.exploration_rate))
            return True

    model.learn(total, callback=Check())
    assert [n for n, _, _ in seen] == list(range(1, total + 1))
    for n, same, eps in seen:
        # The first update runs at the end of step starts + 1; from then on the target equals
        # the online network exactly at the copies.
        assert same == (n <= starts + 1 or n % interval == 0), n
        # SB3's LinearSchedule(1.0, final, fraction) at progress n / total.
        expected = 1.0 + (dqn.exploration_final_eps - 1.0) * min(n / total / fraction, 1.0)
        assert eps == pytest.approx(expected), n
    assert dqn._n_calls == total


def test_predict_rechooses_the_option_when_the_machine_state_changes():
    model, env, _, _ = _hrm()
    obs, _ = env.reset(seed=0)
    model.predict(obs, deterministic=True)
    assert model._eval_state == 0 and model.options[model._eval_option][0] == 0
    moved = obs.copy()
    moved[-model.num_states :] = np.eye(model.num_states)[3]
    model.predict(moved, deterministic=True)
    assert model._eval_state == 3 and model.options[model._eval_option][0] == 3
    model.predict(obs, episode_start=np.array([True]), deterministic=True)
    assert model._eval_state == 0


def test_same_seed_same_learning():
    # Like SB3, HRM seeds the global RNGs when it is built: build and learn one run at a time.
    a, _, _, _ = _hrm(seed=3)
    a.learn(150)
    b, _, _, _ = _hrm(seed=3)
    b.learn(150)
    for p, q in zip(a.option_model.policy.parameters(), b.option_model.policy.parameters()):
        assert th.equal(p, q)
    np.testing.assert_array_equal(a.replay_buffer.actions[:150], b.replay_buffer.actions[:150])


def test_keyboard_interrupt_propagates():
    class Stop(BaseCallback):
        def _on_step(self):
            if self.num_timesteps == 30:
                raise KeyboardInterrupt
            return True

    model, _, _, _ = _hrm(steps_env=30)
    with pytest.raises(KeyboardInterrupt):
        model.learn(100, callback=Stop())
    assert model.num_timesteps == 30
    # Interrupted on the episode's last step: learning goes on with a fresh episode.
    model.learn(10, reset_num_timesteps=False)
    assert model.num_timesteps == 40


def test_load_rejects_other_tasks(tmp_path):
    model, env, _, _ = _hrm()
    model.save(tmp_path / "m.zip")
    other = rmdsl.load_task(TASKS / "half_cheetah/task1.rm")
    env1 = Monitor(make_env("rmdsl/Point1D-Task1-v0", max_episode_steps=50))
    with pytest.raises(rmdsl.RmdslError, match="options"):
        HRM.load(tmp_path / "m.zip", env=env1, task=other)
    with pytest.raises(rmdsl.RmdslError, match="option policies"):
        HRM.load(tmp_path / "m.zip", env=env, task=model.task, option_algo="td3")


def test_train_driver_checkpoints_and_resumes(tmp_path):
    from rmdsl.runs.run_dir import EPISODES, EVAL, RunDir
    from rmdsl.learners.training import train

    cfg = make_config(
        FAST,
        {
            "total_steps": 240,
            "checkpoint_every": 120,
            "eval_every": 120,
            "eval_episodes": 1,
            "max_episode_steps": 60,
            "progress": False,
        },
    )
    result = train(cfg, tmp_path / "run")
    assert result.steps == 240 and not result.interrupted and result.episodes == 4
    run = RunDir(tmp_path / "run")
    assert (run.path / "final_model.zip").exists()
    assert len(run.read_rows(EVAL)) == 2 and len(run.read_rows(EPISODES)) == 4
    ckpt = run.latest_checkpoint()
    assert (ckpt / "replay_buffer.pkl").exists()
    resumed = train(make_config(cfg.to_dict(), {"total_steps": 300}), tmp_path / "run", resume=True)
    assert resumed.steps == 300 and resumed.episodes == 5


# -- learning -------------------------------------------------------------------
LEARN = {
    "task": POINT5,
    "method": "hrm",
    "algo": "ddpg",
    "net_arch": [64, 64],
    "learning_starts": 1000,
    "hrm_r_max": 1000.0,
}
LEARN_STEPS = 4000


# Two seeds run in CI (about 30 s each on 2 cores); the third with -m slow.
@pytest.mark.parametrize("seed", [0, 1, pytest.param(2, marks=pytest.mark.slow)])
def test_hrm_solves_point_task5(seed):
    from rmdsl.learners.training import evaluate

    cfg = make_config(LEARN, {"seed": seed})
    task = rmdsl.load_task(TASKS / "half_cheetah/task5.rm")
    model = HRM_METHOD.from_config(cfg, task, Monitor(make_env(POINT5)))
    model.learn(LEARN_STEPS)
    stats = evaluate(model, Monitor(make_env(POINT5)), episodes=3, seed=100 + seed)
    assert stats["mean_return"] >= 900, stats


# DQN options on the point mass with actions left, stay, right (about 45 s on a loaded 2-core machine).
LEARN_DQN = dict(LEARN, algo="dqn", env_id=DISCRETE, learning_starts=300, learning_rate=1e-3,
                 exploration_fraction=0.2, target_update_interval=250)


@pytest.mark.parametrize("seed", [0, pytest.param(1, marks=pytest.mark.slow), pytest.param(2, marks=pytest.mark.slow)])
def test_hrm_with_dqn_options_solves_discrete_point_task5(seed):
    from rmdsl.learners.training import evaluate

    cfg = make_config(LEARN_DQN, {"seed": seed})
    task = rmdsl.load_task(TASKS / "half_cheetah/task5.rm")
    model = HRM_METHOD.from_config(cfg, task, Monitor(make_env(POINT5, env_id=DISCRETE)))
    model.learn(3000)
    stats = evaluate(model, Monitor(make_env(POINT5, env_id=DISCRETE)), episodes=3, seed=100 + seed)
    assert stats["mean_return"] >= 900, stats


# TQC's updates cost about 3x DDPG's, so its runs (3-4 minutes each on a loaded 2-core machine) run with -m slow.
@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_hrm_with_tqc_options_solves_point_task5(seed):
    from rmdsl.learners.training import evaluate

    cfg = make_config(LEARN, {"seed": seed, "algo": "tqc"})
    task = rmdsl.load_task(TASKS / "half_cheetah/task5.rm")
    model = HRM_METHOD.from_config(cfg, task, Monitor(make_env(POINT5)))
    model.learn(LEARN_STEPS)
    stats = evaluate(model, Monitor(make_env(POINT5)), episodes=3, seed=100 + seed)
    assert stats["mean_return"] >= 900, stats


@pytest.mark.parametrize("rel, scale", [("half_cheetah/task1.rm", 1000.0), ("ant/task3.rm", 1000.0),
                                        ("minigrid/office.rm", 1.0)])
def test_the_option_reward_is_the_tasks_largest_reward_by_default(rel, scale):
    from rmdsl.learners.hrm import reward_scale

    task = rmdsl.load_task(TASKS / rel)
    tables = task.machine.tables
    # From the definition: the largest constant reward over every possible valuation of every live state.
    want = max(float(tables.reward_constant[u, v]) for u in range(tables.num_states) if not tables.terminal[u]
               for v in np.flatnonzero(tables.possible))
    assert reward_scale(tables) == want == scale
    assert make_config({"task": str(TASKS / rel), "method": "hrm"}).hrm_r_max is None


def test_a_task_paying_nothing_positive_gets_an_option_reward_of_1():
    from rmdsl.compiler.task import parse_and_compile
    from rmdsl.learners.hrm import reward_scale

    task = parse_and_compile('task t "t"\nenv "rmdsl/PointMass1D-v0"\nprop far = x > 1\nspec far\nreward complete -1\n')
    assert reward_scale(task.machine.tables) == 1.0


def test_runs_stored_with_the_former_option_reward_default_still_load():
    """Every run directory written before stores hrm_r_max: 1000.0, CRM runs too: not a stray HRM setting."""
    from rmdsl.errors import RmdslError

    task = str(TASKS / "half_cheetah/task1.rm")
    assert make_config({"task": task, "method": "crm", "hrm_r_max": 1000.0}).hrm_r_max == 1000.0
    assert make_config({"task": task, "method": "hrm", "hrm_r_max": 1000.0}).hrm_r_max == 1000.0  # as trained
    with pytest.raises(RmdslError, match="hrm_r_max applies to --method hrm, not crm"):
        make_config({"task": task, "method": "crm", "hrm_r_max": 5.0})
