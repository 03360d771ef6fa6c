"""Shaping from the task's geometry against brute force on the point mass.

The regions of edges are checked against a dense grid of positions labelled
by the task's own compiled predicates (no label plan, no regions): the
distance from a position to an edge's region is the distance to the
nearest grid point whose valuation takes the edge.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import rmdsl
from rmdsl.compiler.regions import Ball, Interval, proposition_regions
from rmdsl.learners.crm_buffer import CounterfactualMachine
from rmdsl.learners.geometry_shaping import GeometryPotential
from tests.conftest import TASKS

GRID = 0.02


def _grid(dim: int) -> np.ndarray:
    axis = np.arange(-12.0, 12.0 + GRID / 2, GRID) if dim == 1 else np.arange(-4.0, 4.0 + GRID / 2, GRID)
    return axis[:, None] if dim == 1 else np.array(list(itertools.product(axis, axis)))


def _valuations(task, points: np.ndarray) -> np.ndarray:
    """Each grid point's valuation id, from the compiled predicates."""
    axes = task.env_info.position
    tables = task.machine.tables
    out = np.empty(len(points), dtype=np.int64)
    for i, p in enumerate(points):
        values = dict(zip(axes, p.tolist()))
        out[i] = tables.valuation_id(task.labels(values))
    return out


def _brute_distance(points, vids, tables, u, targets, positions) -> np.ndarray:
    inside = np.isin(tables.next_state[u, vids], list(targets))
    region = points[inside]
    d = np.sqrt(((positions[:, None, :] - region[None, :, :]) ** 2).sum(axis=2))
    return d.min(axis=1)


@pytest.mark.parametrize("rel", ["half_cheetah/task1.rm", "half_cheetah/task3.rm", "half_cheetah/task4.rm",
                                 "ant/task1.rm", "ant/task3.rm"])
def test_distances_to_the_next_goal_match_brute_force(rel):
    task = rmdsl.load_task(TASKS / rel)
    env_id = "rmdsl/PointMass1D-v0" if rel.startswith("half") else "rmdsl/PointMass2D-v0"
    geo = GeometryPotential.for_task(task, env_id, 1.0, 0.9)
    dim = len(task.env_info.position)
    points = _grid(dim)
    vids = _valuations(task, points)
    rng = np.random.default_rng(0)
    positions = rng.uniform(-3.5, 3.5, size=(40, dim)) if dim == 2 else rng.uniform(-11, 11, size=(40, 1))
    obs = np.concatenate([positions, np.zeros_like(positions)], axis=1)  # the point mass observes [position, velocity]
    tables = task.machine.tables
    for u in range(tables.num_states):
        if tables.terminal[u] or not geo.targets[u]:
            continue
        want = _brute_distance(points, vids, tables, u, geo.targets[u], positions)
        got = geo.distances(np.full(len(positions), u), obs)
        np.testing.assert_allclose(got, want, atol=2 * GRID)


def test_the_next_goals_follow_the_machine():
    ant3 = rmdsl.load_task(TASKS / "ant/task3.rm")
    geo = GeometryPotential.for_task(ant3, None, 1.0, 0.9)
    first = geo.targets[ant3.machine.initial]
    assert len(first) == 2  # A or B: both best, the nearest one counts
    assert geo.transitions[ant3.machine.initial] == 3  # then C, D and the return
    hc1 = rmdsl.load_task(TASKS / "half_cheetah/task1.rm")
    geo = GeometryPotential.for_task(hc1, None, 1.0, 0.9)
    assert sorted(geo.transitions.tolist()) == [0, 1] and geo.scale == 4.0


def test_the_potential_rises_towards_the_goal_and_through_it():
    task = rmdsl.load_task(TASKS / "half_cheetah/task3.rm")
    geo = GeometryPotential.for_task(task, "rmdsl/PointMass1D-v0", 1.0, 0.9)
    env = rmdsl.make_env(task, env_id="rmdsl/PointMass1D-v0", max_episode_steps=2000)
    obs, _ = env.reset(seed=0)
    phis = [float(geo(np.array([task.machine.initial]), obs[None, :2])[0])]
    # Task 3 followed by a scripted run (A, B, C, back to B, C, D), each leg until the machine moves on:
    # Φ never falls on the way.
    for direction in (-1.0, 1.0, 1.0, -1.0, 1.0, 1.0):
        state = env.state
        for _ in range(400):
            obs, _, term, _, info = env.step(np.array([direction], dtype=np.float32))
            phis.append(float(geo(np.array([info["rm_next_state"]]), obs[None, :2])[0]))
            if info["rm_next_state"] != state:
                break
    assert term and info["rm_next_state"] in task.machine.terminal
    steps = np.diff(np.array(phis))
    assert (steps >= -1e-9).all(), steps.min()
    assert (steps > 0).mean() > 0.9  # and rises on almost every step


def test_crm_expansion_with_geometry_matches_its_definition():
    task = rmdsl.load_task(TASKS / "ant/task3.rm")
    geo = GeometryPotential.for_task(task, "rmdsl/PointMass2D-v0", 10.0, 0.9)
    cm = CounterfactualMachine(task.machine.tables, gamma=0.99, geometry=geo)
    rng = np.random.default_rng(1)
    tables = task.machine.tables
    n = 200
    u = rng.choice(np.flatnonzero(~tables.terminal), n)
    vid = rng.choice(np.flatnonzero(tables.possible), n)
    terms = rng.normal(-0.3, 0.1, size=(n, 1))
    env_term = rng.random(n) < 0.2
    obs, nxt = rng.uniform(-3, 3, size=(n, 4)), rng.uniform(-3, 3, size=(n, 4))
    u2, r, done = cm.step(u, vid, terms, env_term, obs, nxt)
    for i in range(n):
        labels = tables.labels_of(int(vid[i]))
        v2, base = task.machine.step(int(u[i]), labels, {"reward_ctrl": float(terms[i, 0])})
        one = lambda s, o: float(geo(np.array([s]), o[None])[0])
        after = 0.0 if env_term[i] or v2 in task.machine.terminal else one(v2, nxt[i])
        assert u2[i] == v2 and done[i] == (env_term[i] or v2 in task.machine.terminal)
        assert r[i] == pytest.approx(base + 0.99 * after - one(int(u[i]), obs[i]))


def test_regions_of_propositions():
    task = rmdsl.load_task(TASKS / "ant/task3.rm")
    regions = proposition_regions(task.label_plan, ("x", "y"))
    assert regions == (Ball((2.0, 0.0), 0.8), Ball((0.0, 2.0), 0.8), Ball((-2.0, 0.0), 0.8), Ball((0.0, -2.0), 0.8))
    hc = rmdsl.load_task(TASKS / "half_cheetah/task1.rm")
    assert set(proposition_regions(hc.label_plan, ("x",))) == {Interval(0, 2.0, np.inf), Interval(0, -np.inf, -2.0)}


def test_geometry_shaping_needs_positions_in_the_observation(tmp_path):
    from rmdsl.errors import RmdslError

    text = (TASKS / "half_cheetah/task1.rm").read_text().replace(
        "exclude_current_positions_from_observation = false", "exclude_current_positions_from_observation = true")
    path = tmp_path / "t.rm"
    path.write_text(text)
    with pytest.raises(RmdslError, match="exclude_current_positions_from_observation = false"):
        GeometryPotential.for_task(rmdsl.load_task(path), None, 1.0, 0.9)


def test_rmc_train_with_geometry_shaping(tmp_path, capsys):
    from rmdsl.cli import main
    from rmdsl.runs.run_dir import RunDir

    out = tmp_path / "run"
    code = main(["train", "rmdsl/Point2D-Task1-v0", "--shaping", "geometry", "--steps", "300", "--out", str(out),
                 "--no-progress", "--set", "net_arch=[32, 32]", "--set", "learning_starts=100",
                 "--set", "max_episode_steps=100", "--set", "eval_every=0"])
    assert code == 0
    config = RunDir(out).read_config()
    assert config["shaping"] is True and config["shaping_potential"] == "geometry"
    assert "geometry shaping" in capsys.readouterr().err
    assert main(["train", "rmdsl/Point2D-Task1-v0", "--shaping", "geometry", "--method", "hrm", "--steps", "10",
                 "--out", str(tmp_path / "hrm")]) == 2
    assert "geometry shaping applies to crm" in capsys.readouterr().err


def test_labels_name_geometry_shaping():
    from rmdsl.runs.names import parse_method

    spec = parse_method("sbx-crossq-crm-geoshaping")
    assert spec.settings()["shaping_potential"] == "geometry" and spec.shaping and spec.label == "sbx-crossq-crm-geoshaping"
    assert parse_method("sac-crm-shaping").settings()["shaping_potential"] == "machine"
