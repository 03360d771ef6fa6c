"""The environment layer: the reward-machine wrapper, its vector forms and ``rmc env``.

MuJoCo steps cost ~0.1 ms, so the MuJoCo checks teleport the robot (``qpos``)
instead of learning to walk; trajectories that need many steps run on the
point mass.
"""

from __future__ import annotations

import re
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import rmdsl.cli
from rmdsl.envs import TASK_IDS, RewardMachineEnv, StartStateWrapper, make_env
from rmdsl.envs.vec import RewardMachineVecEnv, make_vec_env
from rmdsl.errors import RmdslError
from tests.conftest import TASKS

RM_STEP_KEYS = {
    "rm_state",
    "rm_next_state",
    "rm_labels",
    "rm_valuation",
    "rm_terms",
    "rm_env_obs",
    "rm_env_next_obs",
    "rm_env_terminated",
    "rm_reward",
    "env_reward",
}
RM_RESET_KEYS = {"rm_state", "rm_labels", "rm_valuation"}
UNWRAPPED_WARNING = "is different from the unwrapped version"
# MuJoCo's own observation spaces are unbounded; the checker says so for the bare env too.
UNBOUNDED_WARNINGS = ("observation space minimum value is -infinity", "observation space maximum value is infinity")
# Humanoid's actions lie in [-0.4, 0.4], Pusher's in [-2, 2]: both checkers advise [-1, 1] for the bare env too.
ACTION_RANGE_WARNINGS = ("symmetric and normalized Box action space", "symmetric and normalized space")


def _is_mujoco(env_id: str) -> bool:
    """The robots simulated by MuJoCo, the mazes included (the point masses and MiniGrid are not)."""
    return not (env_id.startswith(("rmdsl/Point1D", "rmdsl/Point2D", "rmdsl/MiniGrid")))


def _teleport(env, **position) -> None:
    """Moves the MuJoCo robot to ``x``/``y`` at rest (between steps)."""
    base = env.unwrapped
    qpos, qvel = base.data.qpos.copy(), np.zeros_like(base.data.qvel)
    for q, v in position.items():
        qpos[{"x": 0, "y": 1, "z": 2}[q]] = v
    base.set_state(qpos, qvel)


# --------------------------------------------------------------- env checkers


def _checker_warnings(fn) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fn()
    return [str(w.message) for w in caught]


@pytest.mark.parametrize("env_id", sorted(TASK_IDS))
def test_env_checkers(env_id):
    env = make_env(env_id)
    # The MuJoCo robots' and MiniGrid's "human" mode would open a window.
    skip_render = not env_id.startswith(("rmdsl/Point1D", "rmdsl/Point2D"))
    allowed = [UNWRAPPED_WARNING]
    if not env_id.startswith(("rmdsl/Point1D", "rmdsl/Point2D")):
        # Tolerated only because the bare environment draws the same warnings.
        bare = gym.make(TASK_IDS[env_id][1] or make_env(env_id).task.env_id).unwrapped
        bare_msgs = _checker_warnings(lambda: gym_check_env(bare, skip_render_check=True))
        if _is_mujoco(env_id):
            for text in UNBOUNDED_WARNINGS:
                assert any(text in m for m in bare_msgs)
        if isinstance(bare.observation_space, gym.spaces.Box):  # MiniGrid's own is a dict with a mission text
            bare_msgs += _checker_warnings(lambda: sb3_check_env(bare, warn=True))
        allowed += [text for text in UNBOUNDED_WARNINGS + ACTION_RANGE_WARNINGS if any(text in m for m in bare_msgs)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for text in allowed:
            warnings.filterwarnings("ignore", message=f".*{re.escape(text)}")
        gym_check_env(env, skip_render_check=skip_render)
        sb3_check_env(env, warn=True)
    env.close()


def test_checkers_on_dict_observations():
    env = make_env("rmdsl/Point2D-Task3-v0", obs_mode="dict")
    assert isinstance(env.observation_space, gym.spaces.Dict)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=f".*{re.escape(UNWRAPPED_WARNING)}")
        gym_check_env(env)
        sb3_check_env(env, warn=True)


def test_spec_recreates_the_wrapper():
    env = make_env(TASKS / "half_cheetah" / "task1.rm", env_id="rmdsl/PointMass1D-v0", obs_mode="dict")
    again = env.spec.make()
    assert isinstance(again, RewardMachineEnv)
    assert again.task.name == env.task.name and again.obs_mode == "dict"  # Gymnasium deep-copies the task
    np.testing.assert_array_equal(again.tables.next_state, env.tables.next_state)
    assert again.observation_space == env.observation_space


# --------------------------------------------------------------- labels


def _reference_task1(xs: list[float]) -> list[bool]:
    """Steps at which `forever(at_b then at_a)` pays (B: x >= 2, A: x <= -2)."""
    seen_b, out = False, []
    for x in xs:
        pays = seen_b and x <= -2
        if pays:
            seen_b = False
        elif not seen_b and x >= 2:
            seen_b = True
        out.append(pays)
    return out


def test_point_mass_back_and_forth_pays_at_each_return_to_a():
    # Action ±1 at max_speed 1 and dt 0.1: 0.1 per step (pinned, whatever the registered defaults).
    env = make_env("rmdsl/Point1D-Task1-v0", env_kwargs={"max_speed": 1.0, "dt": 0.1})
    assert env.adapter.is_point and env.unwrapped.max_speed == 1.0 and env.unwrapped.dt == 0.1
    _, info = env.reset(seed=3)
    assert set(info) >= RM_RESET_KEYS
    heading, xs, rewards, ctrl, states = 1.0, [], [], [], []
    truncated = terminated = False
    while not (terminated or truncated):
        _, reward, terminated, truncated, info = env.step(np.array([heading], dtype=np.float32))
        x = info["x_position"]
        xs.append(x)
        rewards.append(reward)
        ctrl.append(info["reward_ctrl"])
        states.append((info["rm_state"], info["rm_next_state"]))
        assert set(info) >= RM_STEP_KEYS
        assert info["rm_reward"] == reward
        if x >= 2.5:
            heading = -1.0
        elif x <= -2.5:
            heading = 1.0
    assert truncated and not terminated and len(xs) == 1000
    pays = _reference_task1(xs)
    assert sum(pays) >= 8
    for t, (p, r, c) in enumerate(zip(pays, rewards, ctrl)):
        if p:
            assert r == 1000.0, t
        else:
            assert r == c, t
    assert [t for t, r in enumerate(rewards) if r == 1000.0] == [t for t, p in enumerate(pays) if p]


def test_half_cheetah_teleports_pay_on_a_after_b():
    env = make_env("rmdsl/HalfCheetah-Task1-v0")
    env.reset(seed=0)
    targets = [0, 3, 0, 3, -3, -3, 0, -3, 3, 3, -3, 1, 3, 0, -3]
    xs, rewards, ctrl = [], [], []
    for x in targets:
        _teleport(env, x=x)
        _, reward, terminated, truncated, info = env.step(np.zeros(6))
        assert not (terminated or truncated)
        assert abs(info["x_position"] - x) < 0.2
        xs.append(info["x_position"])
        rewards.append(reward)
        ctrl.append(info["reward_ctrl"])
    pays = _reference_task1(xs)
    assert [t for t, p in enumerate(pays) if p] == [4, 10, 14]
    for p, r, c in zip(pays, rewards, ctrl):
        assert r == (1000.0 if p else c)


def test_ant_task3_tour_completes_and_terminates():
    env = make_env("rmdsl/Ant-Task3-v0")
    env.reset(seed=0)
    tour = [(0, 0), (2, 0), (0, 0), (-2, 0), (0, -2), (0, 0), (2, 0)]
    for k, (x, y) in enumerate(tour):
        _teleport(env, x=x, y=y)
        _, reward, terminated, truncated, info = env.step(np.zeros(8))
        last = k == len(tour) - 1
        assert terminated is last and truncated is False
        assert not info["rm_env_terminated"]
        if last:
            assert reward == 1000.0 and info["rm_labels"] == ("at_a",)
            assert info["rm_next_state"] in env.machine.terminal
        else:
            assert reward == info["reward_ctrl"]
            assert info["rm_next_state"] not in env.machine.terminal


def test_labels_at_reset_are_reported_not_consumed():
    env = make_env("rmdsl/Point1D-Task1-v0", apply_start=False)
    _, info = env.reset(seed=0, options={"position": [3.0]})
    assert info["rm_labels"] == ("at_b",) and info["rm_state"] == env.machine.initial
    assert info["rm_valuation"] == env.tables.valuation_id({"at_b"})
    _, _, _, _, info = env.step(np.zeros(1, dtype=np.float32))
    assert info["rm_state"] == env.machine.initial and info["rm_next_state"] != env.machine.initial


PROBE_TASK = """task probe "every predicate shape the labeller's fast path knows, and some it does not"
env "Ant-v5"
point A = (2, 0)
point R = 0.8
point L = -1
prop p1 = near(A, 0.8)
prop p2 = near(A, R)
prop p3 = near(A, -1)
prop p4 = 1 <= x
prop p5 = L > y
prop p6 = x == 0
prop p7 = x != 0
prop p8 = -1 < x <= 1
prop p9 = dist(A) < 1 & !p4
prop p10 = abs(y) >= 0.5 | x_velocity < 0
prop p11 = distance_from_origin > 1.5
prop p12 = true
spec p1 then p2 then p3 then p4 then p5 then p6 then p7 then p8 then p9 then p10 then p11 then p12
"""


def test_fast_labelling_equals_the_compiled_predicates(tmp_path):
    from rmdsl.compiler.task import load_task
    from rmdsl.envs import Labeller
    from rmdsl.envs.adapters import task_quantity_keys

    path = tmp_path / "probe.rm"
    path.write_text(PROBE_TASK)
    tasks = [load_task(path)] + [make_env(i).task for i in ("rmdsl/HalfCheetah-Task2-v0", "rmdsl/Ant-Task3-v0")]
    special = [0.0, -0.0, 1.0, -1.0, 2.0, -2.0, 0.5, -0.5, 1.2, 2.8, 4.0, 6.0, np.nan, np.inf, -np.inf]
    rng = np.random.default_rng(0)
    for task in tasks:
        env_id = task.env_id
        labeller = Labeller(task, task_quantity_keys(task, env_id))
        assert task.label_plan.thresholds or task.label_plan.discs  # the fast path is in use
        for k in range(600):
            x, y, v = (rng.choice(special) if rng.random() < 0.5 else rng.uniform(-7, 7) for _ in range(3))
            info = {"x_position": x, "y_position": y, "x_velocity": v, "y_velocity": -v,
                    "distance_from_origin": float(np.hypot(x, y))}
            if k % 2:
                info = {key: np.float64(val) for key, val in info.items()}
            with np.errstate(invalid="ignore"):
                want = labeller.valuation_id(labeller.values(info))
                assert labeller.info_valuation(info) == want, (task.name, info)


# --------------------------------------------------------------- episode ends


def test_machine_terminal_is_termination_not_truncation():
    env = make_env("rmdsl/Point1D-Task4-v0")  # either(A, B) then C then D, stop
    env.reset(seed=0)
    for _ in range(200):
        _, reward, terminated, truncated, info = env.step(np.ones(1, dtype=np.float32))
        if terminated:
            break
    assert terminated and not truncated and reward == 1000.0
    assert info["rm_env_terminated"] is False and info["x_position"] >= 6


@pytest.mark.parametrize("env_id", ["rmdsl/Point1D-Task1-v0", "rmdsl/HalfCheetah-Task1-v0"])
def test_time_limit_is_truncation_not_termination(env_id):
    env = make_env(env_id, max_episode_steps=4)
    env.reset(seed=0)
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    ends = [env.step(zero)[2:4] for _ in range(4)]
    assert ends == [(False, False)] * 3 + [(False, True)]


def test_shipped_ant_tasks_keep_a_fallen_ant_in_the_episode():
    env = make_env("rmdsl/Ant-Task1-v0")
    env.reset(seed=0)
    _teleport(env, z=2.0)  # the torso above the healthy range
    _, _, terminated, truncated, info = env.step(np.zeros(8))
    assert not terminated and not truncated
    assert info["rm_env_terminated"] is False


def test_ant_unhealthy_end_is_termination_by_the_env(tmp_path):
    # The study's setting (termination on) stays expressible in a task file.
    text = (TASKS / "ant" / "task1.rm").read_text().replace("terminate_when_unhealthy = false", "terminate_when_unhealthy = true")
    path = tmp_path / "ant_terminating.rm"
    path.write_text(text)
    env = make_env(path)
    env.reset(seed=0)
    _teleport(env, z=2.0)  # the torso above the healthy range
    _, _, terminated, truncated, info = env.step(np.zeros(8))
    assert terminated and not truncated
    assert info["rm_env_terminated"] is True
    assert info["rm_next_state"] not in env.machine.terminal


# --------------------------------------------------------------- bad inputs


def test_missing_quantity_names_it_and_what_is_available():
    with pytest.raises(RmdslError, match=r"quantity y; available: x, x_velocity"):
        make_env(TASKS / "ant" / "task1.rm", env_id="rmdsl/PointMass1D-v0")
    with pytest.raises(RmdslError, match=r"quantity y; available"):
        make_vec_env(TASKS / "ant" / "task1.rm", 2, env_id="rmdsl/PointMass1D-v0")


def test_unknown_ids_are_rmdsl_errors():
    with pytest.raises(RmdslError, match="not an rmdsl task id"):
        make_env("rmdsl/NoSuch-Task-v0")
    with pytest.raises(RmdslError, match="cannot make environment"):
        make_env("rmdsl/Point1D-Task1-v0", env_id="NoSuchEnv-v9")


def test_start_needs_a_placeable_env(tmp_path):
    path = tmp_path / "cart.rm"
    path.write_text('task cart "x"\nenv "CartPole-v1"\nstart x ~ uniform(0, 1)\nprop p = x >= 1\nspec p\n')
    with pytest.raises(RmdslError, match="cannot place the robot"):
        make_env(path)


def test_vec_wrapper_refuses_wrapped_or_unplaced_sub_envs():
    task = make_env("rmdsl/Point1D-Task1-v0").task
    inner = DummyVecEnv([lambda: make_env("rmdsl/Point1D-Task1-v0")])
    with pytest.raises(RmdslError, match="already run a reward machine"):
        RewardMachineVecEnv(inner, task, env_id="rmdsl/PointMass1D-v0")
    bare = DummyVecEnv([lambda: gym.make("rmdsl/PointMass1D-v0")])
    with pytest.raises(RmdslError, match="StartStateWrapper"):
        RewardMachineVecEnv(bare, task, env_id="rmdsl/PointMass1D-v0")


# --------------------------------------------------------------- actions


def test_out_of_range_actions_are_clamped_by_mujoco():
    a, b = make_env("rmdsl/HalfCheetah-Task1-v0"), make_env("rmdsl/HalfCheetah-Task1-v0")
    a.reset(seed=5)
    b.reset(seed=5)
    act = np.array([3.0, -7.0, 0.5, 20.0, -1.0, 2.0])
    for _ in range(5):
        _, _, _, _, ia = a.step(act)
        _, _, _, _, ib = b.step(np.clip(act, -1, 1))
    np.testing.assert_array_equal(a.unwrapped.data.qpos, b.unwrapped.data.qpos)
    assert ia["rm_next_state"] == ib["rm_next_state"] and ia["x_position"] == ib["x_position"]
    assert ia["rm_reward"] == ia["reward_ctrl"]  # the penalty is on the action as given


def test_bad_point_mass_actions_raise_and_leave_the_machine_alone():
    env = make_env("rmdsl/Point1D-Task1-v0", apply_start=False)
    env.reset(seed=0)
    env.unwrapped.set_position([3.0])
    env.step(np.zeros(1, dtype=np.float32))
    state, before = env.state, env.unwrapped.position
    for bad in (np.full(1, np.nan), np.full(1, np.inf), np.zeros(2), [float("nan")]):
        with pytest.raises(ValueError):
            env.step(bad)
        assert env.state == state
    np.testing.assert_array_equal(env.unwrapped.position, before)
    _, _, _, _, info = env.step(np.zeros(1, dtype=np.float32))
    assert info["rm_state"] == state and info["rm_labels"] == ("at_b",)


def test_bad_mujoco_actions_never_desynchronise_the_machine():
    env, twin = make_env("rmdsl/HalfCheetah-Task1-v0"), make_env("rmdsl/HalfCheetah-Task1-v0")
    for e in (env, twin):
        e.reset(seed=0)
        _teleport(e, x=3.0)
        e.step(np.zeros(6))
    state = env.state
    with pytest.raises(ValueError, match="dimension"):
        env.step(np.zeros(5))
    assert env.state == state
    # MuJoCo would replace a control vector holding NaN by zeros and report a NaN
    # control penalty (a NaN machine reward); the wrapper refuses it first, as on the point mass.
    qpos = env.unwrapped.data.qpos.copy()
    for bad in (np.full(6, np.nan), np.array([0, 0, np.inf, 0, 0, 0])):
        with pytest.raises(ValueError, match="not finite"):
            env.step(bad)
        assert env.state == state
        np.testing.assert_array_equal(env.unwrapped.data.qpos, qpos)
    _, reward, _, _, info = env.step(np.zeros(6))
    _, _, _, _, twin_info = twin.step(np.zeros(6))
    np.testing.assert_array_equal(env.unwrapped.data.qpos, twin.unwrapped.data.qpos)
    assert info["rm_next_state"] == twin_info["rm_next_state"] == env.state
    assert np.isfinite(reward) and reward == twin_info["rm_reward"]


def test_vec_bad_actions_raise_and_leave_the_machines_alone():
    venv = make_vec_env("rmdsl/Point1D-Task1-v0", 2, seed=0)
    venv.reset()
    venv.step(np.ones((2, 1), dtype=np.float32))
    states = venv.states.copy()
    with pytest.raises(ValueError):
        venv.step(np.array([[0.0], [np.nan]], dtype=np.float32))
    np.testing.assert_array_equal(venv.states, states)
    venv.close()


# --------------------------------------------------------------- seeding


def test_same_seed_same_trajectory_and_starts_in_range():
    a, b = make_env("rmdsl/HalfCheetah-Task1-v0"), make_env("rmdsl/HalfCheetah-Task1-v0")
    oa, _ = a.reset(seed=11)
    ob, _ = b.reset(seed=11)
    np.testing.assert_array_equal(oa, ob)
    acts = np.random.default_rng(0).uniform(-1, 1, (20, 6))
    for act in acts:
        ra, rb = a.step(act), b.step(act)
        np.testing.assert_array_equal(ra[0], rb[0])
        assert ra[1:4] == rb[1:4]
    starts = []
    for seed in range(15):
        _, info = a.reset(seed=seed)
        starts.append(info["x_position"])
    assert all(-2 <= x <= 2 for x in starts) and len(set(starts)) == len(starts)
    assert max(starts) - min(starts) > 1.0
    ant = make_env("rmdsl/Ant-Task2-v0")
    for seed in range(10):
        _, info = ant.reset(seed=seed)
        assert -0.5 <= info["x_position"] <= 0.5 and -0.5 <= info["y_position"] <= 0.5
        assert ant.unwrapped.data.qpos[0] == info["x_position"]


def test_start_state_wrapper_applies_the_start_at_every_reset():
    task = make_env("rmdsl/Point1D-Task1-v0").task
    env = StartStateWrapper(gym.make("rmdsl/PointMass1D-v0"), task, env_id="rmdsl/PointMass1D-v0")
    xs = [env.reset(seed=s)[1]["x_position"] for s in range(5)]
    assert all(-2 <= x <= 2 for x in xs) and len(set(xs)) == 5
    single = make_env("rmdsl/Point1D-Task1-v0")
    assert xs == [single.reset(seed=s)[1]["x_position"] for s in range(5)]


# --------------------------------------------------------------- vector envs


def _scripted_actions(env_id: str, n_envs: int, steps: int) -> np.ndarray:
    """Sub-env 0 heads right (machines complete), the others act at random."""
    dim = 1 if "1D" in env_id else 2
    acts = np.random.default_rng(7).uniform(-1, 1, (steps, n_envs, dim)).astype(np.float32)
    acts[:, 0, :] = 1.0
    if dim == 2:
        acts[:, 0, 1] = 0.0
    return acts


def _single_reference(env_id, n_envs, seed, acts, **kw):
    """Per-step (obs, reward, done, terminal obs, infos) from single envs with SB3's auto-reset."""
    envs = [make_env(env_id, **kw) for _ in range(n_envs)]
    obs = [e.reset(seed=seed + i)[0] for i, e in enumerate(envs)]
    out = [(np.stack(obs), None, None, None, None)]
    for step_acts in acts:
        row_obs, rews, dones, finals, infos = [], [], [], [], []
        for e, a in zip(envs, step_acts):
            o, r, te, tr, info = e.step(a)
            final = None
            if te or tr:
                final = o
                o, reset_info = e.reset()
                info = dict(info, _reset_info=reset_info)
            row_obs.append(o)
            rews.append(r)
            dones.append(te or tr)
            finals.append(final)
            infos.append(dict(info, **{"TimeLimit.truncated": tr and not te}))
        out.append((np.stack(row_obs), np.array(rews), np.array(dones), finals, infos))
    return out


def _compare_info(got: dict, want: dict) -> None:
    for key in RM_STEP_KEYS | {"TimeLimit.truncated"}:
        g, w = got[key], want[key]
        if isinstance(w, np.ndarray):
            np.testing.assert_array_equal(g, w, err_msg=key)
        else:
            assert g == w, key


def _check_vec(venv, ref, acts):
    obs = venv.reset()
    np.testing.assert_array_equal(obs, ref[0][0])
    for info in venv.reset_infos:
        assert set(info) >= RM_RESET_KEYS
    for step_acts, (r_obs, r_rew, r_done, r_final, r_infos) in zip(acts, ref[1:]):
        obs, rew, done, infos = venv.step(step_acts)
        np.testing.assert_array_equal(obs, r_obs)
        np.testing.assert_array_equal(np.asarray(rew, dtype=np.float32), r_rew.astype(np.float32))
        np.testing.assert_array_equal(done, r_done)
        for i, info in enumerate(infos):
            _compare_info(info, r_infos[i])
            if r_done[i]:
                np.testing.assert_array_equal(info["terminal_observation"], r_final[i])
                want = r_infos[i]["_reset_info"]
                got = venv.reset_infos[i]
                assert {k: got[k] for k in want} == want  # the start drawn and its labels
    venv.close()


POINT_CASE = ("rmdsl/Point1D-Task4-v0", 3, 100, 250)  # id, envs, time limit, steps


@pytest.fixture(scope="module")
def point_reference():
    env_id, n, limit, steps = POINT_CASE
    acts = _scripted_actions(env_id, n, steps)
    return acts, _single_reference(env_id, n, 100, acts, max_episode_steps=limit)


def _ends(ref, terminal) -> tuple[int, int]:
    machine = sum(1 for r in ref[1:] for info in r[4] if info["rm_next_state"] in terminal)
    limits = sum(1 for r in ref[1:] for info in r[4] if info["TimeLimit.truncated"])
    return machine, limits


@pytest.mark.parametrize(
    "how",
    ["batched-dummy", "batched-subproc", "dummy", "subproc"],
)
def test_vec_envs_match_single_envs(point_reference, how):
    env_id, n, limit, _ = POINT_CASE
    acts, ref = point_reference
    terminal = make_env(env_id).machine.terminal
    machine_ends, limits = _ends(ref, terminal)
    assert machine_ends >= 2 and limits >= 2  # the case covers both kinds of end
    batched = how.startswith("batched")
    if how.endswith("subproc"):
        n, acts = 2, acts[:, :2]
        ref = [(r[0][:2], *(None if x is None else x[:2] for x in r[1:])) for r in ref]
        vec_cls, kw = SubprocVecEnv, {"start_method": "fork"}
    else:
        vec_cls, kw = DummyVecEnv, {}
    venv = make_vec_env(
        env_id, n, vec_cls=vec_cls, seed=100, batched=batched, max_episode_steps=limit, vec_env_kwargs=kw
    )
    assert isinstance(venv, RewardMachineVecEnv) is batched
    _check_vec(venv, ref, acts)


def test_gymnasium_sync_vector_env_matches_single_envs(point_reference):
    env_id, n, limit, _ = POINT_CASE
    acts, ref = point_reference
    venv = gym.vector.SyncVectorEnv(
        [lambda: make_env(env_id, max_episode_steps=limit) for _ in range(n)],
        autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,
    )
    obs, _ = venv.reset(seed=[100 + i for i in range(n)])
    np.testing.assert_array_equal(obs, ref[0][0])
    for step_acts, (r_obs, r_rew, r_done, r_final, r_infos) in zip(acts, ref[1:]):
        obs, rew, term, trunc, infos = venv.step(step_acts)
        np.testing.assert_array_equal(obs, r_obs)
        np.testing.assert_array_equal(rew, r_rew)
        np.testing.assert_array_equal(term | trunc, r_done)
        for i in range(n):
            # Sub-envs that ended report the reset's info and keep the step's in final_info.
            step_info = infos["final_info"] if r_done[i] else infos
            assert step_info["rm_next_state"][i] == r_infos[i]["rm_next_state"]
            assert step_info["rm_reward"][i] == r_infos[i]["rm_reward"]
            if r_done[i]:
                np.testing.assert_array_equal(infos["final_obs"][i], r_final[i])
                assert infos["rm_state"][i] == 0 and not infos.get("_rm_next_state", np.zeros(n, bool))[i]
    venv.close()


def test_batched_2d_and_dict_observations_match():
    env_id, n, steps = "rmdsl/Point2D-Task1-v0", 2, 60
    acts = _scripted_actions(env_id, n, steps)
    for obs_mode in ("flat", "dict"):
        a = make_vec_env(env_id, n, seed=4, batched=True, max_episode_steps=25, obs_mode=obs_mode)
        b = make_vec_env(env_id, n, seed=4, batched=False, max_episode_steps=25, obs_mode=obs_mode)
        assert a.observation_space == b.observation_space
        oa, ob = a.reset(), b.reset()
        for step_acts in acts:
            for x, y in ((oa, ob),):
                if obs_mode == "dict":
                    for k in ("env", "machine"):
                        np.testing.assert_array_equal(x[k], y[k])
                else:
                    np.testing.assert_array_equal(x, y)
            oa, ra, da, ia = a.step(step_acts)
            ob, rb, db, ib = b.step(step_acts)
            np.testing.assert_array_equal(ra, rb)
            np.testing.assert_array_equal(da, db)
            for x, y in zip(ia, ib):
                _compare_info(x, y)
                if "terminal_observation" in y:
                    tx, ty = x["terminal_observation"], y["terminal_observation"]
                    if obs_mode == "dict":
                        for k in ("env", "machine"):
                            np.testing.assert_array_equal(tx[k], ty[k])
                    else:
                        np.testing.assert_array_equal(tx, ty)
        a.close()
        b.close()


@pytest.mark.parametrize("batched", [True, False])
def test_machine_end_at_the_time_limit_is_not_a_truncation(batched):
    env_id = "rmdsl/Point1D-Task4-v0"
    probe = make_env(env_id, apply_start=False)
    probe.reset(seed=0)
    k = next(k for k in range(1, 200) if probe.step(np.ones(1, dtype=np.float32))[2])
    single = make_env(env_id, apply_start=False, max_episode_steps=k)
    single.reset(seed=0)
    ends = [single.step(np.ones(1, dtype=np.float32))[2:4] for _ in range(k)]
    assert ends[-1] == (True, True)  # Gymnasium reports both
    venv = make_vec_env(env_id, 2, seed=0, batched=batched, apply_start=False, max_episode_steps=k)
    venv.reset()
    for _ in range(k):
        _, rewards, dones, infos = venv.step(np.ones((2, 1), dtype=np.float32))
    assert dones.all() and rewards.tolist() == [1000.0, 1000.0]
    for info in infos:
        assert info["TimeLimit.truncated"] is False and info["rm_env_terminated"] is False
        assert info["rm_next_state"] in probe.machine.terminal
        assert info["terminal_observation"][-probe.num_states :].argmax() == info["rm_next_state"]
    assert venv.reset_infos[0]["rm_state"] == probe.machine.initial
    venv.close()


def test_batched_mujoco_matches_unbatched():
    env_id, n, steps = "rmdsl/HalfCheetah-Task1-v0", 2, 25
    acts = np.random.default_rng(1).uniform(-1, 1, (steps, n, 6))
    a = make_vec_env(env_id, n, seed=9, batched=True, max_episode_steps=10)
    b = make_vec_env(env_id, n, seed=9, batched=False, max_episode_steps=10)
    np.testing.assert_array_equal(a.reset(), b.reset())
    dones = 0
    for step_acts in acts:
        oa, ra, da, ia = a.step(step_acts)
        ob, rb, db, ib = b.step(step_acts)
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(da, db)
        dones += int(da.sum())
        for x, y in zip(ia, ib):
            _compare_info(x, y)
            if "terminal_observation" in y:
                np.testing.assert_array_equal(x["terminal_observation"], y["terminal_observation"])
    assert dones == 4
    a.close()
    b.close()


# --------------------------------------------------------------- rmc env


def test_rmc_env_runs(capsys):
    assert rmdsl.cli.main(["env", "rmdsl/Point1D-Task1-v0", "--steps", "300"]) == 0
    out = capsys.readouterr().out
    assert "episode 1: start x=" in out and "u0 -> u1" in out
    assert "summary:" in out and "steps 300" in out and "states reached" in out


def test_rmc_env_reports_episode_ends(capsys):
    assert rmdsl.cli.main(["env", "rmdsl/Point1D-Task1-v0", "--steps", "1500", "--seed", "1", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "episode 1 truncated (time limit) after 1000 steps" in out
    assert "episode 2 still running after 500 steps" in out
    assert "+at_b" not in out  # --quiet


@pytest.mark.parametrize(
    "argv,message",
    [
        (["env", "rmdsl/NoSuch-v0"], "not an rmdsl task id"),
        (["env", "no/such/file.rm"], "cannot read file"),
        (["env", "rmdsl/Point1D-Task1-v0", "--env-id", "NoSuchEnv-v9"], "cannot make environment"),
        (["env", "rmdsl/Point1D-Task1-v0", "--steps", "-1"], "--steps"),
    ],
)
def test_rmc_env_bad_input_exits_2(capsys, argv, message):
    assert rmdsl.cli.main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_discrete_point_mass_for_dqn():
    import gymnasium as gym

    from rmdsl.envs import make_env

    env = make_env("tasks/half_cheetah/task1.rm", env_id="rmdsl/PointMass1DDiscrete-v0")
    assert isinstance(env.action_space, gym.spaces.Discrete) and env.action_space.n == 3
    obs, info = env.reset(seed=0)
    x0 = info["x_position"]
    obs, r, term, trunc, info = env.step(2)  # right at full speed
    assert info["x_position"] == pytest.approx(x0 + 0.25)
    obs, r, term, trunc, info = env.step(1)  # stay: no control cost
    assert info["reward_ctrl"] == 0.0 and r == 0.0
    with pytest.raises(ValueError):
        env.step(3)
    two = make_env("tasks/ant/task1.rm", env_id="rmdsl/PointMass2DDiscrete-v0")
    assert two.action_space.n == 9


@pytest.mark.parametrize("env_id", ["rmdsl/Point1D-Task1-v0", "rmdsl/HalfCheetah-Task1-v0"])
def test_envs_pickle_and_step_alike_after_a_reset(env_id):
    import pickle

    env = gym.make(env_id)
    env.reset(seed=0)
    copy = pickle.loads(pickle.dumps(env))
    obs = [e.reset(seed=3)[0] for e in (env, copy)]
    np.testing.assert_array_equal(obs[0], obs[1])
    action = np.full(env.action_space.shape, 0.5, dtype=np.float32)
    for _ in range(5):
        a, b = env.step(action), copy.step(action)
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1:4] == b[1:4] and a[4]["rm_labels"] == b[4]["rm_labels"]


@pytest.mark.parametrize("env_id", ["rmdsl/Point1D-Task1-v0", "rmdsl/HalfCheetah-Task1-v0", "rmdsl/Ant-Task1-v0"])
@pytest.mark.parametrize("batched", [None, True, False])
def test_out_of_range_actions_are_clipped_to_the_action_space_on_every_env(env_id, batched):
    """Issue: 1e308 gave a reward of -inf on the MuJoCo envs, which charged the control cost on the unclipped value."""
    def first_step(value: float):
        if batched is None:
            env = make_env(env_id)
            env.reset(seed=0)
            _, r, *_ = env.step(np.full(env.action_space.shape, value, dtype=np.float64))
            return r
        venv = make_vec_env(env_id, 1, seed=0, batched=batched)
        venv.reset()
        _, r, _, _ = venv.step(np.full((1, *venv.action_space.shape), value, dtype=np.float32))
        return float(r[0])

    big, edge = first_step(1e30), first_step(1.0)
    assert np.isfinite(big) and big == pytest.approx(edge)


def test_rmc_train_on_half_cheetah_leaves_the_folder_clean_and_the_output_quiet(tmp_path):
    """Issue: MuJoCo 4 printed a deprecation of Gymnasium's model files and wrote MUJOCO_LOG.TXT into the folder."""
    import os
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "rmdsl", "train", "rmdsl/HalfCheetah-Task1-v0", "--steps", "50", "--out", "run",
           "--no-progress", "--set", "learning_starts=20", "--set", "net_arch=[16, 16]", "--set", "eval_every=0",
           "--set", "buffer_size=1000"]
    proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, OMP_NUM_THREADS="1"))
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    assert "settotalmass" not in proc.stdout + proc.stderr
