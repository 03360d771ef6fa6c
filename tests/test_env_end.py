"""``reward env_end``: what a step pays when the environment ends the episode by itself.

Semantics (``rmdsl.Task.env_end``): on a step where the environment
terminates by itself (not its time limit) while the machine moves to a
non-terminal state, the step pays the machine's reward plus ``env_end``.
Checked on the scalar wrapper, the batched vector env, the CRM expansion
(in ``test_crm_buffer.py``, against the machine's definition) and shaping.
"""

from __future__ import annotations

import numpy as np
import pytest

import rmdsl
from rmdsl.envs import make_env
from rmdsl.envs.vec import make_vec_env
from rmdsl.errors import SourceError
from rmdsl.learners.shaping import ShapedRewardEnv, potentials
from tests.conftest import TASKS

PENALTY = -250.0


def _terminating_ant(tmp_path, penalty: float | None = PENALTY):
    text = (TASKS / "ant" / "task1.rm").read_text().replace("terminate_when_unhealthy = false", "terminate_when_unhealthy = true")
    if penalty is not None:
        text += f"reward env_end {penalty}\n"
    path = tmp_path / "ant.rm"
    path.write_text(text)
    return path


def _lift(base, z: float = 2.0) -> None:
    """Puts the Ant's torso above its healthy range, at rest (the next step terminates it)."""
    qpos, qvel = base.data.qpos.copy(), np.zeros_like(base.data.qvel)
    qpos[2] = z
    base.set_state(qpos, qvel)


def test_the_statement_compiles_to_a_constant_and_defaults_to_zero(tmp_path):
    assert rmdsl.load_task(_terminating_ant(tmp_path)).env_end == PENALTY
    assert rmdsl.load_task(TASKS / "ant" / "task1.rm").env_end == 0.0
    machine_task = tmp_path / "m.rm"
    machine_task.write_text('task m\nenv "Ant-v5"\nprop p = x >= 1\nmachine {\n initial a\n terminal b\n'
                            ' a -> b : p reward 1\n a -> a : else\n}\nreward env_end -5\n')
    assert rmdsl.load_task(machine_task).env_end == -5.0


@pytest.mark.parametrize("statement, where, message", [
    ("reward env_end -1 + reward_ctrl", (1, 16), "'reward env_end' is a constant"),
    ("reward env_end -1\nreward env_end -2", (2, 1), "duplicate 'reward env_end'"),
    ("reward env_stop -1", (1, 8), "complete, cycle, step, fail or env_end"),
])
def test_bad_statements_are_located(tmp_path, statement, where, message):
    path = _terminating_ant(tmp_path, None)
    before = path.read_text()
    path.write_text(before + statement + "\n")
    where = f":{before.count(chr(10)) + where[0]}:{where[1]}:"
    with pytest.raises(SourceError) as err:
        rmdsl.load_task(path)
    assert where in str(err.value) and message in str(err.value)


def test_scalar_wrapper_pays_it_when_the_env_ends_alone(tmp_path):
    env = make_env(_terminating_ant(tmp_path))
    env.reset(seed=0)
    zero = np.zeros(8)
    _, r, terminated, _, info = env.step(zero)
    assert not terminated and r == pytest.approx(info["reward_ctrl"])  # an ordinary step: no env_end
    _lift(env.unwrapped)
    _, r, terminated, truncated, info = env.step(zero)
    assert terminated and not truncated and info["rm_env_terminated"]
    assert r == pytest.approx(info["reward_ctrl"] + PENALTY) and info["rm_reward"] == r


def test_the_time_limit_pays_no_env_end(tmp_path):
    env = make_env(_terminating_ant(tmp_path), max_episode_steps=2)
    env.reset(seed=0)
    rewards = [env.step(np.zeros(8)) for _ in range(2)]
    assert rewards[-1][3] and not rewards[-1][2]
    assert all(r == pytest.approx(info["reward_ctrl"]) for _, r, _, _, info in rewards)


@pytest.mark.parametrize("batched", [True, False])
def test_vector_env_pays_it_like_the_scalar_wrapper(tmp_path, batched):
    venv = make_vec_env(_terminating_ant(tmp_path), 2, seed=0, batched=batched)
    venv.reset()
    inner = venv.venv if batched else venv
    _lift(inner.envs[1].unwrapped)
    _, rewards, dones, infos = venv.step(np.zeros((2, 8), dtype=np.float32))
    assert dones.tolist() == [False, True] and infos[1]["rm_env_terminated"]
    assert rewards[0] == pytest.approx(infos[0]["reward_ctrl"], abs=1e-5)
    assert rewards[1] == pytest.approx(infos[1]["reward_ctrl"] + PENALTY, abs=1e-4)
    assert infos[1]["rm_reward"] == pytest.approx(rewards[1], abs=1e-4)


def test_shaping_adds_its_term_on_top_with_a_zero_potential_after_an_env_end(tmp_path):
    task = rmdsl.load_task(_terminating_ant(tmp_path))
    phi = potentials(task.machine.tables, 0.9)
    env = ShapedRewardEnv(make_env(task), phi, 0.99)
    env.reset(seed=0)
    _lift(env.unwrapped)
    _, shaped, terminated, _, info = env.step(np.zeros(8))
    assert terminated and info["rm_reward"] == pytest.approx(info["reward_ctrl"] + PENALTY)
    assert shaped == pytest.approx(info["rm_reward"] + 0.99 * 0.0 - phi[info["rm_state"]])


# ------------------------------------------------------------------ the lint


def _codes(path) -> list[str]:
    return [f.code for f in rmdsl.load_task(path).findings]


@pytest.mark.parametrize("rel", sorted(str(p.relative_to(TASKS)) for p in TASKS.glob("*/*.rm")))
def test_shipped_tasks_have_no_early_end_trap(rel):
    assert "early-end-trap" not in _codes(TASKS / rel)


@pytest.mark.parametrize("name", sorted(p.name for p in (TASKS.parent / "examples" / "tasks").glob("*.rm")))
def test_example_tasks_compile_with_no_findings(name):
    # The upright Ant tasks end the episode on a fall and price it: no early-end trap, no other finding.
    assert _codes(TASKS.parent / "examples" / "tasks" / name) == []


@pytest.mark.parametrize("change, trapped", [
    (lambda s: s, True),                                                       # the study's Ant: termination on, costs only
    (lambda s: s + "reward env_end -100\n", False),                            # the end is priced
    (lambda s: s + "reward env_end 5\n", True),                                # ... or even paid for
    (lambda s: s.replace("reward step  reward_ctrl", "reward step  reward_ctrl + reward_survive"), False),  # paid to live
    (lambda s: s.replace("reward step  reward_ctrl", "reward step  -1"), True),
    (lambda s: s.replace("reward step  reward_ctrl", "reward step  reward_forward"), False),  # can be positive
    (lambda s: s.replace("terminate_when_unhealthy = true", "terminate_when_unhealthy = false"), False),
])
def test_the_early_end_trap_is_found_exactly_when_ending_early_is_free(tmp_path, change, trapped):
    path = _terminating_ant(tmp_path, None)
    path.write_text(change(path.read_text()))
    assert ("early-end-trap" in _codes(path)) is trapped


def test_rmc_check_warns_about_the_trap_and_exits_1(tmp_path, capsys):
    from rmdsl.cli import main

    path = _terminating_ant(tmp_path, None)
    assert main(["check", str(path)]) == 1
    out = capsys.readouterr()
    text = out.out + out.err
    assert "ending the episode early beats every policy that completes nothing" in text
    assert "terminate_when_unhealthy = false" in text and "reward env_end" in text
