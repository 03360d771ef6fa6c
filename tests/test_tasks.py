"""The eight benchmark tasks compile to the machines TASKS.md describes."""

from __future__ import annotations

import pytest

import rmdsl
from rmdsl.automaton.guards import Guard
from tests.conftest import TASKS

# Non-terminal states after minimisation (TASKS.md).
EXPECTED_SIZES = {
    "half_cheetah/task1.rm": 2,
    "half_cheetah/task2.rm": 5,
    "half_cheetah/task3.rm": 6,
    "half_cheetah/task4.rm": 3,
    "half_cheetah/task5.rm": 5,
    "ant/task1.rm": 2,
    "ant/task2.rm": 5,
    "ant/task3.rm": 7,
}
LOOPING = {"half_cheetah/task1.rm", "half_cheetah/task2.rm", "ant/task1.rm", "ant/task2.rm"}


@pytest.mark.parametrize("rel", sorted(EXPECTED_SIZES))
def test_sizes_match_the_table(rel):
    task = rmdsl.load_task(TASKS / rel)
    assert task.machine.non_terminal_count == EXPECTED_SIZES[rel]


@pytest.mark.parametrize("rel", sorted(EXPECTED_SIZES))
def test_common_rules(rel):
    task = rmdsl.load_task(TASKS / rel)
    m = task.machine
    assert task.max_episode_steps == 1000
    assert task.env_kwargs["exclude_current_positions_from_observation"] is False
    assert task.env_id == ("HalfCheetah-v5" if rel.startswith("half") else "Ant-v5")
    if rel.startswith("ant"):
        # TASKS.md: the shipped Ant tasks keep a fallen ant in the episode (no falling trap).
        assert task.env_kwargs["terminate_when_unhealthy"] is False
    constants = {e.reward.constant for e in m.edges}
    assert constants <= {0.0, 1000.0}
    for e in m.edges:
        # 1000 exactly on completing transitions, the control penalty elsewhere.
        if e.reward.constant == 1000.0:
            assert e.reward.terms == ()
        else:
            assert e.reward == rmdsl.Reward.of(0.0, {"reward_ctrl": 1.0})
    if rel in LOOPING:
        assert not m.terminal
    else:
        assert any(e.reward.constant == 1000.0 and e.target in m.terminal for e in m.edges)
        assert all(e.target in m.terminal for e in m.edges if e.reward.constant == 1000.0)


def test_start_distributions():
    hc = rmdsl.load_task(TASKS / "half_cheetah/task1.rm")
    assert [(s.quantity, s.low, s.high) for s in hc.start] == [("x", -2.0, 2.0)]
    ant = rmdsl.load_task(TASKS / "ant/task3.rm")
    assert [(s.quantity, s.low, s.high) for s in ant.start] == [("x", -0.5, 0.5), ("y", -0.5, 0.5)]


def test_hc_task1_behaviour():
    task = rmdsl.load_task(TASKS / "half_cheetah/task1.rm")
    m = task.machine
    info = {"reward_ctrl": -0.1}
    u = m.initial
    total = 0.0
    # x: start at 0, pass B, come back past A (pay), pass B, back to A (pay).
    for x in [0.0, 2.5, 0.0, -2.5, 0.0, 2.0, -2.0]:
        u, r = m.step(u, task.labels({"x": x}), info)
        total += r
    assert total == pytest.approx(2000 - 0.1 * 5)


def test_hc_task3_strict_sequence():
    task = rmdsl.load_task(TASKS / "half_cheetah/task3.rm")
    m = task.machine
    xs = [-2.0, 2.0, 4.0, 2.0, 4.0, 6.0]
    u, rewards = m.initial, []
    for x in xs:
        u, r = m.step(u, task.labels({"x": x}), {"reward_ctrl": 0.0})
        rewards.append(r)
    assert rewards == [0, 0, 0, 0, 0, 1000]
    assert u in m.terminal


def test_ant_task3_commits_to_first_point():
    task = rmdsl.load_task(TASKS / "ant/task3.rm")
    m = task.machine
    A, B, C, D = (2, 0), (0, 2), (-2, 0), (0, -2)

    def run(points):
        u, total = m.initial, 0.0
        for x, y in points:
            u, r = m.step(u, task.labels({"x": x, "y": y}), {"reward_ctrl": 0.0})
            total += r
        return u, total

    assert run([A, C, D, A]) == (m.terminal and run([A, C, D, A])[0], 1000.0)
    u, total = run([A, C, D, B])  # returned to the wrong point
    assert total == 0.0 and u not in m.terminal
    u, total = run([B, C, D, B])
    assert total == 1000.0 and u in m.terminal


def test_ant_regions_are_exclusive():
    for rel in ("ant/task1.rm", "ant/task3.rm"):
        task = rmdsl.load_task(TASKS / rel)
        assert task.machine.domain.implies(~(Guard.var("at_a") & Guard.var("at_b")))
    task = rmdsl.load_task(TASKS / "ant/task1.rm")
    assert any(c.origin == "derived" for c in task.constraints)


@pytest.mark.parametrize(
    "rel,legacy,rename",
    [
        ("half_cheetah/task1.rm", "half_cheetah_t1.txt", {"c": "at_b", "d": "at_a"}),
        (
            "half_cheetah/task5.rm",
            "half_cheetah_t2.txt",
            {"c": "at_b", "e": "at_c", "f": "at_d", "g": "at_e", "a": "at_f"},
        ),
    ],
)
def test_equivalent_to_reference(rel, legacy, rename, legacy_dir):
    from rmdsl.compiler.legacy import load_legacy

    task = rmdsl.load_task(TASKS / rel)
    ref = load_legacy(legacy_dir / legacy)
    assert rmdsl.equivalent(task.machine, ref, rename=rename)
    # And a wrong renaming is caught, with a shortest counterexample.
    swapped = dict(rename)
    keys = list(swapped)
    swapped[keys[0]], swapped[keys[1]] = swapped[keys[1]], swapped[keys[0]]
    diff = rmdsl.find_difference(task.machine, ref, rename=swapped)
    assert diff is not None and len(diff.trace) >= 1


def test_task_files_are_clean():
    for rel in EXPECTED_SIZES:
        task = rmdsl.load_task(TASKS / rel, strict=False)
        assert task.findings == ()


def test_machines_survive_pickling_into_a_fresh_process(tmp_path):
    """Guards are BDD nodes of this process; pickles must carry the functions themselves."""
    import pickle
    import subprocess
    import sys

    task = rmdsl.load_task(TASKS / "ant/task3.rm")
    path = tmp_path / "m.pkl"
    path.write_bytes(pickle.dumps(task.machine))
    code = (
        "import pickle, rmdsl, sys\n"
        "m2 = pickle.loads(open(sys.argv[1], 'rb').read())\n"
        "m = rmdsl.load_task(sys.argv[2]).machine\n"
        "assert rmdsl.equivalent(m, m2), 'not equivalent'\n"
        "assert m.to_dict() == m2.to_dict()\n"
        "print('ok')\n"
    )
    # Compile something else first so the fresh process's BDD node ids differ.
    code = "import rmdsl; rmdsl.compile_formula('G(x -> F y) & F z')\n" + code
    out = subprocess.run([sys.executable, "-c", code, str(path), str(TASKS / "ant/task3.rm")], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
