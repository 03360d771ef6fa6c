"""The MuJoCo suite as shipped domains (issue 19 item 2): Hopper, Walker2d, Swimmer, Humanoid, Reacher, Pusher.

Each domain's example task passes ``rmc check``, is drawn, pays exactly what
the task says on a scripted trajectory (the state is set, the env steps, the
machine's reward is compared with the one the task file states, computed
here from the step's ``info``), and trains briefly from the command line.
Gymnasium's ``check_env`` on every registered id is
``tests/test_registered_specs.py``'s (these ids are among them).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rmdsl.cli import main
from rmdsl.compiler.quantities import COMPUTED_PREFIX
from rmdsl.compiler.shipped import SHIPPED_TASKS
from rmdsl.envs import make_env
from rmdsl.runs.run_dir import RunDir
from tests.conftest import TASKS

DOMAINS = {"Hopper": "hopper", "Walker2d": "walker2d", "Swimmer": "swimmer", "Humanoid": "humanoid",
           "Reacher": "reacher", "Pusher": "pusher"}
IDS = [f"rmdsl/{name}-Task1-v0" for name in DOMAINS]


def test_every_new_domain_has_a_registered_example_task():
    for name, folder in DOMAINS.items():
        entry = SHIPPED_TASKS[f"rmdsl/{name}-Task1-v0"]
        assert entry.task_file == f"{folder}/task1.rm" and entry.env_id is None
        assert (TASKS / entry.task_file).is_file()


@pytest.mark.parametrize("folder", sorted(DOMAINS.values()))
def test_example_tasks_pass_rmc_check_and_are_drawn(folder, tmp_path, capsys):
    path = TASKS / folder / "task1.rm"
    assert main(["check", str(path)]) == 0
    assert capsys.readouterr().out.strip() == f"{path}: ok"
    svg = tmp_path / f"{folder}.svg"
    assert main(["render", str(path), "-o", str(svg)]) == 0
    text = svg.read_text()
    assert "<svg" in text and "done" in text  # every example task ends in its success state


def test_a_hopper_that_may_fall_for_free_is_flagged(tmp_path, capsys):
    """Hopper's own end is priced in the shipped task; without the price, rmc check warns of the falling trap."""
    text = (TASKS / "hopper" / "task1.rm").read_text().replace("reward env_end  -100", "")
    path = tmp_path / "hopper.rm"
    path.write_text(text)
    assert main(["check", str(path)]) == 1
    assert "early-end-trap" in capsys.readouterr().out


# ----------------------------------------------------- scripted trajectories


def _set(env, qpos: dict[int, float]) -> None:
    """Sets some of MuJoCo's qpos (by index), at rest."""
    base = env.unwrapped
    values = base.data.qpos.copy()
    for i, v in qpos.items():
        values[i] = v
    base.set_state(values, np.zeros_like(base.data.qvel))


def _reacher_angles(x: float, y: float) -> dict[int, float]:
    """The Reacher's joint angles that put its fingertip at (x, y) (links of 0.1 and 0.11, elbow down)."""
    l1, l2 = 0.1, 0.11
    q1 = math.acos((x * x + y * y - l1 * l1 - l2 * l2) / (2 * l1 * l2))
    q0 = math.atan2(y, x) - math.atan2(l2 * math.sin(q1), l1 + l2 * math.cos(q1))
    return {0: q0, 1: q1}


def _step_reward(folder: str, info: dict) -> float:
    """The task file's `reward step`, from the step's info."""
    if folder == "pusher":
        return 1.0 * info["reward_ctrl"] + 0.5 * info["reward_near"]
    return info["reward_ctrl"]


# Per domain: (qpos to set before the step, what the step must do); "stay" pays the step reward and keeps the
# machine's state, "advance" pays it and moves on, "complete" pays 1000 and ends the episode, "env_end" is
# the env's own end (Hopper: the step reward plus `reward env_end -100`), "no_end" a fall that does not end it.
SCRIPTS = {
    "hopper": [({0: 1.5}, "advance"), ({}, "stay"), ({0: -0.5}, "advance"), ({0: 1.5}, "complete"),
               ({1: -0.8}, "env_end")],
    "walker2d": [({0: 1.5}, "advance"), ({0: 2.5}, "advance"), ({1: -1.0}, "no_end"), ({0: 3.5}, "complete")],
    "swimmer": [({0: 0.2}, "stay"), ({0: 0.7}, "advance"), ({0: 1.2}, "complete")],
    "humanoid": [({0: 1.5}, "advance"), ({2: 0.3}, "no_end"), ({0: 2.5, 2: 1.4}, "complete")],
    "reacher": [(_reacher_angles(0.1, 0.1), "advance"), (_reacher_angles(0.0, 0.15), "stay"),
                (_reacher_angles(-0.1, 0.1), "advance"), (_reacher_angles(0.0, -0.15), "complete")],
    # The object sits at 0.45 + qpos[8] (obj_slidex), -0.05 + qpos[7] (obj_slidey).
    "pusher": [({8: 0.0, 7: 0.0}, "advance"), ({8: -0.15, 7: 0.15}, "complete")],
}


@pytest.mark.parametrize("folder", sorted(SCRIPTS))
def test_scripted_trajectories_pay_exactly_what_the_task_says(folder):
    env = make_env(TASKS / folder / "task1.rm")
    env.reset(seed=7)
    rng = np.random.default_rng(7)
    for qpos, what in SCRIPTS[folder]:
        if what == "env_end":
            env.reset(seed=8)
        _set(env, qpos)
        action = rng.uniform(-1, 1, env.action_space.shape) * 0.1  # a small action: a non-zero control cost
        _, reward, terminated, truncated, info = env.step(action)
        u, u2 = info["rm_state"], info["rm_next_state"]
        assert not truncated
        if what == "complete":
            assert reward == 1000.0 and terminated and u2 in env.machine.terminal, (what, info["rm_labels"])
            env.reset(seed=9)
            continue
        expected = _step_reward(folder, info)
        if what == "env_end":
            assert terminated and info["rm_env_terminated"] and u2 not in env.machine.terminal
            assert reward == expected + -100.0
            continue
        assert reward == expected and reward < 0, (what, reward, expected)
        assert not terminated and not info["rm_env_terminated"]
        assert (u2 != u) == (what == "advance"), (what, u, u2, info["rm_labels"])


def test_the_reacher_and_pusher_positions_are_their_bodies():
    env = make_env("rmdsl/Reacher-Task1-v0")
    env.reset(seed=0)
    _set(env, _reacher_angles(0.1, 0.1))
    info = env.step(np.zeros(2))[4]
    tip = env.unwrapped.data.body("fingertip").xpos
    assert (info[COMPUTED_PREFIX + "tip_x"], info[COMPUTED_PREFIX + "tip_y"]) == (tip[0], tip[1])
    assert math.dist((tip[0], tip[1]), (0.1, 0.1)) < 0.01


# ------------------------------------------------------------ brief training


@pytest.mark.parametrize("env_id", IDS)
def test_each_domain_trains_briefly_from_the_cli(env_id, tmp_path):
    out = tmp_path / "run"
    code = main(["train", env_id, "--algo", "sac", "--method", "crm", "--steps", "300", "--out", str(out),
                 "--no-progress", "--set", "net_arch=[32, 32]", "--set", "learning_starts=100",
                 "--set", "max_episode_steps=100", "--set", "buffer_size=1000", "--set", "eval_every=0",
                 "--set", "checkpoint_every=300"])
    assert code == 0
    run = RunDir(out)
    assert (out / "final_model.zip").exists() and run.latest_checkpoint() is not None
    rows = run.read_rows("episodes.csv")
    assert rows and all(math.isfinite(float(r["return"])) for r in rows)
