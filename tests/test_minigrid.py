"""MiniGrid as a shipped domain (issue 19 item 3): the office task, the facts in ``info``, learning.

The office task passes ``rmc check``; the rooms pass Gymnasium's checker (the
task id's check is ``tests/test_registered_specs.py``'s); the facts
:class:`~rmdsl.envs.minigrid.MiniGridDomain` reports are compared with
MiniGrid's own state, and its full observation with MiniGrid's
``FullyObsWrapper``; scripted walks through the office pay what the task
says, computed here from the cells visited; DQN-CRM and PPO-CRM train
briefly from the command line, and DQN-CRM learns the task on a 3x3 room
(slow: 20k steps, minutes on two loaded cores).
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from minigrid.wrappers import FullyObsWrapper

from rmdsl.cli import main
from rmdsl.envs import make_env
from rmdsl.envs.minigrid import INFO_KEYS, MiniGridDomain
from rmdsl.envs.minigrid_office import OFFICE, OfficeEnv
from rmdsl.envs.registration import MINIGRID_IDS
from rmdsl.errors import RmdslError
from rmdsl.runs.run_dir import RunDir
from tests.conftest import TASKS

OFFICE_TASK = TASKS / "minigrid" / "office.rm"
LEFT, RIGHT, FORWARD = 0, 1, 2
PICKUP, TOGGLE = 3, 5


def test_the_office_task_passes_rmc_check_and_is_drawn(tmp_path, capsys):
    assert main(["check", str(OFFICE_TASK)]) == 0
    assert capsys.readouterr().out.strip() == f"{OFFICE_TASK}: ok"
    svg = tmp_path / "office.svg"
    assert main(["render", str(OFFICE_TASK), "-o", str(svg)]) == 0
    assert "<svg" in svg.read_text()


@pytest.mark.parametrize("env_id", sorted(MINIGRID_IDS))
def test_the_rooms_pass_gymnasiums_checker(env_id):
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # advice that the checked env is wrapped
        check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs) and set(INFO_KEYS) <= set(info)
    env.close()


def test_a_task_names_only_the_domains_quantities(tmp_path, capsys):
    bad = tmp_path / "bad.rm"
    bad.write_text(OFFICE_TASK.read_text().replace("on_lava == 1", "on_lav == 1"))
    assert main(["check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "on_lav" in err and "on_lava" in err  # did you mean


# ----------------------------------------------------------- the facts in info


def _seen_by_brute_force(base, kind: str) -> int:
    """Objects of ``kind`` in the agent's view, from MiniGrid's view grid and visibility mask, cell by cell."""
    grid, visible = base.gen_obs_grid()
    view = base.agent_view_size
    count = 0
    for i in range(view):
        for j in range(view):
            if (i, j) == (view // 2, view - 1) or not visible[i, j]:
                continue  # the agent's own cell holds what it carries
            cell = grid.get(i, j)
            count += cell is not None and cell.type == kind
    return count


def _facts_from_minigrid(base) -> dict[str, float]:
    """What the facts must be, read from MiniGrid's state by its own attributes."""
    x, y = base.agent_pos
    carried = base.carrying.type if base.carrying else None
    doors = [o for o in base.grid.grid if o is not None and o.type == "door"]
    under = base.grid.get(x, y)
    out = {"agent_x": x, "agent_y": y, "agent_dir": base.agent_dir,
           "doors_open": sum(d.is_open for d in doors), "doors_locked": sum(d.is_locked for d in doors),
           "on_goal": under is not None and under.type == "goal", "on_lava": under is not None and under.type == "lava"}
    out |= {f"carrying_{t}": carried == t for t in ("key", "ball", "box")}
    out |= {f"seeing_{t}": _seen_by_brute_force(base, t) for t in ("key", "ball", "box", "door", "goal", "lava")}
    return {k: float(v) for k, v in out.items()}


def test_doorkey_facts_follow_the_grid_through_picking_the_key_and_opening_the_door():
    env = gym.make("rmdsl/MiniGrid-DoorKey-5x5-v0")
    base = env.unwrapped
    rng = np.random.default_rng(3)
    seen: dict[str, set[float]] = {k: set() for k in INFO_KEYS}
    for seed in range(6):
        _, info = env.reset(seed=seed)
        assert {k: info[k] for k in INFO_KEYS} == _facts_from_minigrid(base)
        for _ in range(200):
            # Mostly moves, often pickup and toggle: keys get carried and doors opened within an episode.
            action = int(rng.choice([LEFT, RIGHT, FORWARD, PICKUP, TOGGLE], p=[0.2, 0.2, 0.3, 0.15, 0.15]))
            _, _, terminated, truncated, info = env.step(action)
            assert {k: info[k] for k in INFO_KEYS} == _facts_from_minigrid(base)
            for k in INFO_KEYS:
                seen[k].add(info[k])
            if terminated or truncated:
                break
    # The walk did what the test is about: carried the key, opened the door, saw a key and a door.
    assert seen["carrying_key"] == {0.0, 1.0} and 1.0 in seen["doors_open"] and 0.0 in seen["doors_open"]
    assert 1.0 in seen["seeing_key"] and 1.0 in seen["seeing_door"] and 1.0 in seen["doors_locked"]


def test_the_full_observation_is_minigrids_full_encoding_scaled():
    reference = FullyObsWrapper(OfficeEnv(max_steps=1000))
    env = MiniGridDomain(OfficeEnv(max_steps=1000), "full")
    obs, _ = env.reset(seed=0)
    ref, _ = reference.reset(seed=0)
    for action in [FORWARD, LEFT, FORWARD, RIGHT, RIGHT, FORWARD, FORWARD]:
        scale = np.array([10.0, 5.0, 3.0], dtype=np.float32)
        expected = np.concatenate([(ref["image"].astype(np.float32) / scale).ravel(), [0.0, 0.0]])
        assert np.array_equal(obs, expected.astype(np.float32)) and env.observation_space.contains(obs)
        obs, *_ = env.step(action)
        ref, *_ = reference.step(action)


def test_the_view_observation_is_the_agents_view_and_direction():
    env = MiniGridDomain(OfficeEnv(max_steps=1000), "view")
    inner = OfficeEnv(max_steps=1000)
    obs, _ = env.reset(seed=0)
    ref, _ = inner.reset(seed=0)
    for action in [LEFT, FORWARD, RIGHT, FORWARD]:
        image = (ref["image"].astype(np.float32) / np.array([10.0, 5.0, 3.0], dtype=np.float32)).ravel()
        assert np.array_equal(obs[:-4], image) and obs[-4:].tolist() == [float(d == ref["direction"]) for d in range(4)]
        obs, *_ = env.step(action)
        ref, *_ = inner.step(action)


def test_a_domain_of_something_else_is_refused():
    with pytest.raises(RmdslError, match="needs a MiniGrid environment"):
        MiniGridDomain(gym.make("CartPole-v1"))
    with pytest.raises(RmdslError, match="observation must be one of"):
        MiniGridDomain(OfficeEnv(), "pixels")


# ----------------------------------------------------------- scripted walks


def _reference_rewards(cells: list[tuple[int, int]]) -> list[tuple[float, bool]]:
    """(reward, episode over) per step of the office task, from the cells the agent reached, by its definition.

    ``G !plant & F(coffee & X F office) & F(mail & X F office)``: it fails on the
    first plant (0), completes (1) at the first office strictly after both coffee
    and mail were visited; every other step pays 0.
    """
    coffee, mail = OFFICE["coffee"], OFFICE["mail"]
    had_coffee = had_mail = False
    out = []
    for cell in cells:
        if cell in OFFICE["plants"]:
            out.append((0.0, True))
            break
        if cell == OFFICE["office"] and had_coffee and had_mail:
            out.append((1.0, True))
            break
        out.append((0.0, False))
        had_coffee |= cell == coffee
        had_mail |= cell == mail
    return out


# From the start (3, 3) facing up: coffee, mail, then the office.
DELIVER = [FORWARD, FORWARD, LEFT, FORWARD, FORWARD, RIGHT, RIGHT, FORWARD, FORWARD, FORWARD, FORWARD,
           RIGHT, FORWARD, FORWARD, RIGHT, FORWARD, FORWARD, LEFT, FORWARD, FORWARD]
SCRIPTS = {
    "deliver": DELIVER,
    "office first": [LEFT, LEFT, FORWARD, FORWARD, LEFT, LEFT, FORWARD, FORWARD] + DELIVER,  # visits it, not done
    "mail first": [FORWARD, FORWARD, RIGHT, FORWARD, FORWARD, LEFT, LEFT, FORWARD, FORWARD, FORWARD, FORWARD,
                   LEFT, FORWARD, FORWARD, LEFT, FORWARD, FORWARD, RIGHT, FORWARD, FORWARD],
    "plant": [LEFT, FORWARD, RIGHT, FORWARD],  # (2, 3), then up into the lava at (2, 2)
    "walls": [FORWARD, FORWARD, FORWARD, FORWARD, LEFT, FORWARD, FORWARD, FORWARD],  # bumps, ends at coffee
}


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_scripted_walks_pay_exactly_what_the_task_says(name):
    env = make_env(OFFICE_TASK)
    env.reset(seed=0)
    cells, rewards = [], []
    for action in SCRIPTS[name]:
        _, reward, terminated, truncated, info = env.step(action)
        cells.append((int(info["agent_x"]), int(info["agent_y"])))
        assert cells[-1] == tuple(env.unwrapped.agent_pos) and not truncated
        rewards.append((reward, terminated))
        if terminated:
            break
    assert rewards == _reference_rewards(cells)
    if name in ("deliver", "mail first", "office first"):
        assert rewards[-1] == (1.0, True)
    if name == "plant":
        assert info["rm_env_terminated"] and info["rm_labels"] == ("plant",)
    if name == "walls":
        assert cells[-1] == OFFICE["coffee"] and not rewards[-1][1]


def test_rmc_env_prints_the_office_events(capsys):
    assert main(["env", str(OFFICE_TASK), "--steps", "300", "--seed", "0"]) == 0
    out = capsys.readouterr().out
    assert "task minigrid_office on rmdsl/MiniGrid-Office-v0" in out
    assert "start x=3 y=3 labels {}, state u0" in out
    assert "+plant" in out and "+coffee" in out


# ----------------------------------------------------------- learning

#: The office on a 3x3 room: coffee and mail in the top corners, the office below the start; no plant, so
#: that exploring episodes last (stepping into lava is the scripted walks' business).
SMALL_ROOM = ('env "rmdsl/MiniGrid-Office-v0" { size = 5, coffee = [1, 1], mail = [3, 1], office = [2, 3], '
              'plants = [], start = [2, 2] }')


def _small_task(tmp_path):
    text = OFFICE_TASK.read_text()
    text = text.replace('env "rmdsl/MiniGrid-Office-v0"', SMALL_ROOM).replace("max_steps 100", "max_steps 50")
    text = text.replace("x == 5 & y == 1", "x == 3 & y == 1").replace("x == 3 & y == 5", "x == 2 & y == 3")
    path = tmp_path / "small.rm"
    path.write_text(text)
    return path


DQN = ["--set", "net_arch=[64, 64]", "--set", "learning_starts=200", "--set", "exploration_fraction=0.3",
       "--set", "gamma=0.9", "--set", "buffer_size=20000", "--set", "train_freq=4", "--set", "learning_rate=1e-3",
       "--set", "target_update_interval=250"]


@pytest.mark.parametrize("algo,method", [("dqn", "crm"), ("ppo", "crm")])
def test_the_office_trains_briefly_from_the_cli(algo, method, tmp_path):
    out = tmp_path / "run"
    extra = ["--set", "n_steps=64", "--set", "batch_size=32"] if algo == "ppo" else ["--set", "learning_starts=100"]
    code = main(["train", "rmdsl/MiniGrid-Office-Task1-v0", "--algo", algo, "--method", method, "--steps", "300",
                 "--out", str(out), "--no-progress", "--set", "net_arch=[32, 32]",
                 "--set", "eval_every=0", "--set", "checkpoint_every=300", *extra])
    assert code == 0
    run = RunDir(out)
    assert (out / "final_model.zip").exists() and run.latest_checkpoint() is not None
    assert run.read_rows("episodes.csv")
    assert main(["eval", str(out), "--episodes", "1"]) == 0


def test_hrm_with_dqn_options_trains_evaluates_and_resumes_from_the_cli(tmp_path, capsys):
    out = tmp_path / "run"
    small = ["--no-progress", "--set", "net_arch=[32, 32]", "--set", "learning_starts=50", "--set", "batch_size=64",
             "--set", "buffer_size=1000", "--set", "eval_every=0", "--set", "checkpoint_every=100"]
    code = main(["train", "rmdsl/MiniGrid-Office-Task1-v0", "--method", "hrm", "--algo", "dqn", "--steps", "200",
                 "--out", str(out), *small])
    assert code == 0
    run = RunDir(out)
    assert (out / "final_model.zip").exists() and run.latest_checkpoint().name == "step-000000200"
    assert main(["eval", str(out), "--episodes", "1"]) == 0
    assert main(["train", "--resume", str(out), "--steps", "260", "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "resuming from checkpoint step-000000200" in err and "done at step 260" in err
    assert run.latest_checkpoint().name == "step-000000260"
    # The continuous option learners are refused on MiniGrid's discrete actions, naming the one that fits.
    assert main(["train", "rmdsl/MiniGrid-Office-Task1-v0", "--method", "hrm", "--algo", "ddpg", "--steps", "10",
                 "--out", str(tmp_path / "ddpg"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "ddpg needs a continuous (Box) action space" in err and "(use --algo dqn)" in err


@pytest.mark.parametrize("method, label", [("hrm", "dqn-hrm"), ("crm", "dqn-crm")])
def test_with_no_algo_named_discrete_actions_get_dqn(tmp_path, capsys, monkeypatch, method, label):
    # The derived defaults (sac; ddpg for hrm) need continuous actions: a run that names no algorithm gets DQN.
    from rmdsl.runs.config import make_config

    monkeypatch.chdir(tmp_path)  # the default run folder, runs/..., with the algorithm in its name
    # DQN's own settings are not refused as settings the derived default would ignore.
    code = main(["train", "rmdsl/MiniGrid-Office-Task1-v0", "--method", method, "--steps", "60", "--no-progress",
                 "--set", "learning_starts=1000", "--set", "eval_every=0", "--set", "checkpoint_every=0",
                 "--set", "exploration_fraction=0.3"])
    err = capsys.readouterr().err
    assert code == 0, err
    assert f"has discrete actions (Discrete(3)): dqn instead of {'ddpg' if method == 'hrm' else 'sac'}" in err
    out = tmp_path / "runs" / f"minigrid_office-{label}-0"
    assert make_config(RunDir(out).read_config()).algo == "dqn"


@pytest.mark.slow
def test_dqn_crm_learns_the_office_on_a_small_room(tmp_path):
    out = tmp_path / "run"
    code = main(["train", str(_small_task(tmp_path)), "--algo", "dqn", "--method", "crm", "--steps", "20000",
                 "--out", str(out), "--no-progress", *DQN, "--set", "eval_every=0"])
    assert code == 0
    env = make_env(_small_task(tmp_path))
    from stable_baselines3 import DQN as Dqn

    model = Dqn.load(out / "final_model.zip", device="cpu")
    obs, _ = env.reset(seed=0)
    total, steps = 0.0, 0
    while True:
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, _ = env.step(int(action))
        total, steps = total + reward, steps + 1
        if terminated or truncated:
            break
    assert total == 1.0 and steps <= 20  # the shortest delivery takes 14 steps


def test_hrms_option_reward_follows_the_office_tasks_scale():
    """The office pays 1 on delivery: HRM's options get 1 for reaching their targets, not the MuJoCo tasks' 1000."""
    from rmdsl.compiler.task import load_task
    from rmdsl.learners.hrm import HRM

    env = make_env(OFFICE_TASK)
    model = HRM(env, load_task(OFFICE_TASK), option_algo="dqn", controller_learning_starts=10)
    assert model.option_machine.r_max == 1.0


@pytest.mark.slow
def test_hrm_with_dqn_options_learns_the_office_on_a_small_room(tmp_path):
    """With the option reward at the task's scale (1), HRM delivered in every evaluation from 14k steps (seed 0)."""
    out = tmp_path / "run"
    code = main(["train", str(_small_task(tmp_path)), "--algo", "dqn", "--method", "hrm", "--steps", "20000",
                 "--out", str(out), "--no-progress", *DQN, "--set", "eval_every=4000", "--set", "eval_episodes=5"])
    assert code == 0
    import csv

    with open(out / "eval.csv") as f:
        evals = list(csv.DictReader(f))
    assert evals[-1]["successes"] == "5" and float(evals[-1]["mean_return"]) == 1.0


def test_no_dqn_is_put_where_another_setting_rules_it_out(tmp_path, capsys):
    # init_from_skills seeds continuous actors only: the switch to DQN would blame an --algo never given.
    code = main(["train", "rmdsl/MiniGrid-Office-Task1-v0", "--init-from-skills", str(tmp_path / "skills"),
                 "--steps", "10", "--out", str(tmp_path / "run"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and "not --algo dqn" not in err and "Traceback" not in err, err
    assert not (tmp_path / "run").exists()


def test_a_backend_with_no_learner_for_discrete_actions_says_which_backend_has_one(tmp_path, capsys):
    code = main(["train", "rmdsl/MiniGrid-Office-Task1-v0", "--backend", "sbx", "--steps", "10",
                 "--out", str(tmp_path / "run"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and "backend sbx has no learner for it; with backend sb3: --algo ppo or dqn" in err, err
    assert not (tmp_path / "run").exists()
