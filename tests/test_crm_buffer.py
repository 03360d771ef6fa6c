"""The CRM replay buffer against an explicit expansion computed from the machine itself."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer

import rmdsl
from rmdsl.learners.crm_buffer import CounterfactualMachine, CRMReplayBuffer
from rmdsl.learners.shaping import potentials
from tests.conftest import TASKS

ENV_DIM = 3


def _setup(rel="half_cheetah/task3.rm", n_envs=2, size=64, prune=False, shaping=False, seed=0, env_end=0.0):
    task = rmdsl.load_task(TASKS / rel)
    m = task.machine
    n = m.num_states
    obs_space = spaces.Box(-10, 10, shape=(ENV_DIM + n,), dtype=np.float32)
    act_space = spaces.Box(-1, 1, shape=(2,), dtype=np.float32)
    phi = potentials(m.tables, 0.9) if shaping else None
    cm = CounterfactualMachine(m.tables, phi, gamma=0.99, env_end=env_end)
    buf = CRMReplayBuffer(size, obs_space, act_space, device="cpu", n_envs=n_envs, machine=cm, prune=prune)
    rng = np.random.default_rng(seed)
    possible = np.flatnonzero(m.tables.possible)
    stored = []  # (t, e) -> what was added
    for t in range(size // n_envs):
        obs = rng.normal(size=(n_envs, ENV_DIM + n)).astype(np.float32)
        nxt = rng.normal(size=(n_envs, ENV_DIM + n)).astype(np.float32)
        act = rng.uniform(-1, 1, size=(n_envs, 2)).astype(np.float32)
        vids = rng.choice(possible, size=n_envs)
        terms = rng.normal(-0.3, 0.1, size=n_envs)
        env_term = rng.random(n_envs) < (0.3 if env_end else 0.05)
        truncated = rng.random(n_envs) < 0.05
        dones = env_term | truncated | (rng.random(n_envs) < 0.1)
        infos = [
            {
                "rm_valuation": int(vids[i]),
                "rm_terms": [float(terms[i])],
                "rm_env_terminated": bool(env_term[i]),
                "TimeLimit.truncated": bool(truncated[i]),
            }
            for i in range(n_envs)
        ]
        buf.add(obs, nxt, act, np.zeros(n_envs), dones, infos)
        stored.append((obs, nxt, act, vids, terms, env_term, dones))
    return task, m, buf, stored, phi


def _reference(m, labels, u, term, env_term, phi, gamma=0.99, env_end=0.0):
    """Straight from the machine's definition (BDD guards, no tables) and ``reward env_end``'s."""
    u2, r = m.step(u, labels, {"reward_ctrl": term})
    done = (u2 in m.terminal) or env_term
    if env_term and u2 not in m.terminal:
        r += env_end
    if phi is not None:
        after = 0.0 if env_term else phi[u2]
        r += gamma * after - phi[u]
    return u2, r, done


@pytest.mark.parametrize("shaping, env_end", [(False, 0.0), (True, 0.0), (False, -250.0), (True, -250.0)])
def test_expansion_matches_machine(shaping, env_end):
    task, m, buf, stored, phi = _setup(shaping=shaping, env_end=env_end)
    n = m.num_states
    tables = m.tables
    for t, (obs, nxt, act, vids, terms, env_term, _) in enumerate(stored):
        for e in range(buf.n_envs):
            for u in [s for s in m.states if s not in m.terminal]:
                s = buf._expand(np.array([t]), np.array([e]), np.array([u]))
                u2, r, done = _reference(m, tables.labels_of(int(vids[e])), u, terms[e], env_term[e], phi, env_end=env_end)
                o, no = s.observations.numpy()[0], s.next_observations.numpy()[0]
                np.testing.assert_allclose(o[:ENV_DIM], obs[e, :ENV_DIM])
                np.testing.assert_allclose(no[:ENV_DIM], nxt[e, :ENV_DIM])
                assert np.argmax(o[ENV_DIM:]) == u and o[ENV_DIM:].sum() == 1
                assert np.argmax(no[ENV_DIM:]) == u2 and no[ENV_DIM:].sum() == 1
                np.testing.assert_allclose(s.actions.numpy()[0], act[e])
                assert s.rewards.item() == pytest.approx(r, rel=1e-5, abs=1e-4)
                assert bool(s.dones.item()) == done
    assert n == m.num_states


def test_every_state_appears_with_the_right_frequency():
    task, m, buf, stored, _ = _setup(n_envs=1, size=50)
    live = [u for u in m.states if u not in m.terminal]
    s = buf.sample(60_000)
    us = np.argmax(s.observations.numpy()[:, ENV_DIM:], axis=1)
    counts = np.bincount(us, minlength=m.num_states)[live]
    expected = 60_000 / len(live)
    # Chi-square with len(live)-1 dof; 99.9% quantile for 5 dof is 20.5.
    chi2 = ((counts - expected) ** 2 / expected).sum()
    assert chi2 < 25, counts
    assert all(np.bincount(us, minlength=m.num_states)[u] == 0 for u in m.terminal)


def test_pruned_sampling_is_uniform_over_valid_pairs():
    task, m, buf, stored, _ = _setup(n_envs=1, size=30, prune=True, seed=3)
    tables = m.tables
    live = [u for u in m.states if u not in m.terminal]
    # Explicit expansion: for each step, the states reachable after the previous step's labels.
    valid = []
    prev = None
    for t, (_, _, _, vids, _, _, dones) in enumerate(stored):
        if prev is None:
            allowed = set(live)
        else:
            allowed = {int(tables.next_state[u, prev]) for u in live} - set(m.terminal)
        valid += [(t, u) for u in sorted(allowed)]
        prev = None if dones[0] else int(vids[0])
    assert len(valid) < len(stored) * len(live)  # pruning removed something
    t_idx, e_idx, j_idx = buf._pairs(80_000)
    pairs = list(zip(t_idx.tolist(), buf.machine.states[j_idx].tolist()))
    assert set(pairs) <= set(valid)
    counts = {p: 0 for p in valid}
    for p in pairs:
        counts[p] += 1
    expected = len(pairs) / len(valid)
    chi2 = sum((c - expected) ** 2 / expected for c in counts.values())
    dof = len(valid) - 1
    assert chi2 < dof + 5 * np.sqrt(2 * dof), (chi2, dof)


def test_truncation_is_never_done():
    task, m, buf, stored, _ = _setup()
    checked = 0
    for t, (_, _, _, vids, _, env_term, dones) in enumerate(stored):
        for e in range(buf.n_envs):
            for u in (s for s in m.states if s not in m.terminal):
                u2 = int(m.tables.next_state[u, vids[e]])
                smp = buf._expand(np.array([t]), np.array([e]), np.array([u]))
                expected = (u2 in m.terminal) or bool(env_term[e])
                assert bool(smp.dones.item()) == expected
                if dones[e] and not expected:
                    checked += 1  # a truncated (or otherwise ended) real episode, not done here
    assert checked > 0


def test_memory_is_not_multiplied_by_the_number_of_states():
    task, m, buf, _, _ = _setup(size=1000, n_envs=1)
    n = m.num_states
    obs_space = spaces.Box(-10, 10, shape=(ENV_DIM + n,), dtype=np.float32)
    plain = ReplayBuffer(1000, obs_space, spaces.Box(-1, 1, shape=(2,), dtype=np.float32), device="cpu")
    plain_bytes = sum(a.nbytes for a in (plain.observations, plain.next_observations, plain.actions, plain.rewards, plain.dones, plain.timeouts))
    assert buf.nbytes <= 1.2 * plain_bytes


def test_buffer_rejects_bad_setup():
    m = rmdsl.load_task(TASKS / "half_cheetah/task1.rm").machine
    cm = CounterfactualMachine(m.tables)
    with pytest.raises(ValueError, match="optimize_memory_usage"):
        CRMReplayBuffer(10, spaces.Box(-1, 1, (5,)), spaces.Box(-1, 1, (1,)), machine=cm, optimize_memory_usage=True)
    with pytest.raises(ValueError, match="machine"):
        CRMReplayBuffer(10, spaces.Box(-1, 1, (5,)), spaces.Box(-1, 1, (1,)))


def test_shaping_potentials_from_value_iteration():
    """Φ = -V by default (the original code), V from value iteration on constant rewards."""
    task = rmdsl.load_task(TASKS / "half_cheetah/task5.rm")
    tables = task.machine.tables
    phi = potentials(tables, 0.9)
    # Five goals in a row, 1000 on the last: V(u_k) = 0.9**(4-k) * 1000, terminal 0.
    live = [u for u in task.machine.states if u not in task.machine.terminal]
    values = sorted(-phi[u] for u in live)
    np.testing.assert_allclose(values, [1000 * 0.9**k for k in range(4, -1, -1)], rtol=1e-6)
    assert all(phi[u] == 0 for u in task.machine.terminal)
    np.testing.assert_allclose(potentials(tables, 0.9, sign=1), -phi)


def test_buffer_runs_replay_buffers_constructor_and_drops_only_its_arrays():
    """The expanding buffers build on SB3's ReplayBuffer through its constructor.

    Every attribute a plain ReplayBuffer has is there, except the full-size
    arrays this storage replaces; if a later SB3 renames or adds arrays, this
    fails and DROPPED_ARRAYS must be revisited.
    """
    from rmdsl.learners.expanding_buffer import DROPPED_ARRAYS

    _, _, buf, _, _ = _setup(size=16)
    plain = ReplayBuffer(16, buf.observation_space, buf.action_space, device="cpu", n_envs=2)
    ours, theirs = set(vars(buf)), set(vars(plain))
    assert theirs - ours == set(DROPPED_ARRAYS)
    big = {k for k, v in vars(plain).items() if isinstance(v, np.ndarray) and v.shape[:2] == (8, 2)}
    assert big - {"actions"} == set(DROPPED_ARRAYS)  # our storage keeps its own actions array
    assert buf.buffer_size == plain.buffer_size == 8 and buf.handle_timeout_termination == plain.handle_timeout_termination


def test_reachable_after_matches_its_definition():
    from rmdsl.learners.expanding_buffer import reachable_after

    rng = np.random.default_rng(3)
    for _ in range(50):
        n, v = rng.integers(1, 6), rng.integers(1, 9)
        table = rng.integers(-1, n, size=(n, v))
        sources = rng.choice(n, size=rng.integers(1, n + 1), replace=False)
        got = reachable_after(table, sources)
        want = np.zeros((v, n), dtype=bool)
        for k in range(v):
            for u in sources:
                if table[u, k] >= 0:
                    want[k, table[u, k]] = True
        assert np.array_equal(got, want)


def test_samples_own_their_memory():
    """The tensors of a sample share no memory with the buffer: writing to them leaves the stored steps as they were."""
    task, m, buf, stored, _ = _setup(n_envs=2, size=16)
    before = (buf.env_obs.copy(), buf.next_env_obs.copy(), buf.actions.copy())
    s = buf.sample(32)
    for tensor in (s.observations, s.actions, s.next_observations, s.dones, s.rewards):
        tensor.fill_(123.0)
    for kept, now in zip(before, (buf.env_obs, buf.next_env_obs, buf.actions)):
        np.testing.assert_array_equal(kept, now)
