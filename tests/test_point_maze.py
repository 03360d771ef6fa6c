"""Gymnasium-Robotics' mazes as shipped domains (issue 19 item 4): PointMaze's rooms task, AntMaze's registration.

The rooms task passes ``rmc check``; the mazes pass Gymnasium's checker (the
task id's check and spec round trip are ``tests/test_registered_specs.py``'s);
the flat observation and the cell facts are compared with the simulation's
state and a cell computed from the map's geometry; scripted trajectories (the
ball set at chosen points, then stepped) pay what the task's definition says,
replayed here from the ball's positions; the maze's goal neither ends an
episode nor pays; starts land where the task says; names the maze lacks are
clean errors; SAC-CRM trains briefly from the command line.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

pytest.importorskip("gymnasium_robotics")

import gymnasium as gym  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

from rmdsl.cli import main  # noqa: E402
from rmdsl.compiler.quantities import COMPUTED_PREFIX, env_quantities  # noqa: E402
from rmdsl.envs import make_env  # noqa: E402
from rmdsl.envs.maze import INFO_KEYS, ROOMS, MazeDomain, maze_map  # noqa: E402
from rmdsl.envs.registration import MAZE_IDS  # noqa: E402
from rmdsl.errors import RmdslError, SourceError  # noqa: E402
from rmdsl.runs.run_dir import RunDir  # noqa: E402
from tests.conftest import TASKS  # noqa: E402

TASK = TASKS / "point_maze" / "task1.rm"
TASK_ID = "rmdsl/PointMaze-Rooms-Task1-v0"
#: The task's rooms, as its file defines them: (x low, x high, y low, y high), bounds included.
BOTTOM_LEFT = (-2.5, -0.5, -2.5, -0.5)
TOP_RIGHT = (0.5, 2.5, 0.5, 2.5)


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # check_env's advice on unbounded Boxes and wrapped envs
        yield


def test_the_rooms_task_passes_rmc_check_and_is_drawn(tmp_path, capsys):
    assert main(["check", str(TASK)]) == 0
    assert capsys.readouterr().out.strip() == f"{TASK}: ok"
    svg = tmp_path / "task1.svg"
    assert main(["render", TASK_ID, "-o", str(svg)]) == 0
    assert "<svg" in svg.read_text()


def test_every_registered_maze_has_a_shipped_domain():
    for env_id in MAZE_IDS:
        domain = env_quantities(env_id)
        assert domain is not None and domain.position == ("x", "y")
        assert {"x", "y", "row", "col"} <= set(domain.quantities) and not domain.terminates


@pytest.mark.parametrize("env_id", ["rmdsl/PointMaze-Rooms-v0", "rmdsl/PointMaze-UMaze-v0", "rmdsl/AntMaze-UMaze-v0"])
def test_the_mazes_pass_gymnasiums_checker(env_id):
    env = gym.make(env_id)
    try:
        check_env(env, skip_render_check=True)
        obs, info = env.reset(seed=0)
        assert env.observation_space.contains(obs) and set(INFO_KEYS) <= set(info) and "success" not in info
    finally:
        env.close()


# ----------------------------------------------------------- observation and facts


def _cell_by_geometry(layout: list, scale: float, x: float, y: float) -> tuple[int, int]:
    """The (row, column) whose square holds (x, y), from the map centred on the origin, by scanning every cell."""
    rows, cols = len(layout), len(layout[0])
    for i in range(rows):
        for j in range(cols):
            x0, y1 = j * scale - cols * scale / 2, rows * scale / 2 - i * scale
            if x0 <= x < x0 + scale and y1 - scale < y <= y1:
                return i, j
    raise AssertionError(f"({x}, {y}) is outside the map")


def test_the_flat_observation_and_cells_follow_the_ball():
    env = gym.make("rmdsl/PointMaze-Rooms-v0")
    base = env.unwrapped
    assert isinstance(base, MazeDomain)
    rng = np.random.default_rng(0)
    cells = set()
    for seed in range(3):
        obs, info = env.reset(seed=seed)
        for _ in range(200):
            qpos, qvel = base.data.qpos.copy(), base.data.qvel.copy()
            np.testing.assert_array_equal(obs, np.concatenate([qpos, qvel, qpos[:2]]))
            cell = _cell_by_geometry(ROOMS, 1.0, qpos[0], qpos[1])
            assert (info["maze_row"], info["maze_col"]) == cell and ROOMS[cell[0]][cell[1]] != 1
            cells.add(cell)
            obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, size=2))
            assert not terminated
    assert len(cells) >= 3  # the walk crossed cells


def test_the_maze_goal_neither_ends_the_episode_nor_pays():
    env = make_env(TASK)
    env.reset(seed=0)
    maze = env.unwrapped.maze
    assert env.unwrapped.model.site_rgba[maze.target_site_id, 3] == 0.0  # its marker is hidden
    goal = maze.goal.copy()
    for _ in range(5):
        env.unwrapped.set_state(goal, np.zeros(2))
        _, reward, terminated, truncated, info = env.step(np.zeros(2))
        assert info["env_reward"] == 1.0  # the maze's sparse reward: its goal is reached...
        assert reward == 0.0 and not terminated and not info["rm_env_terminated"]  # ...and ignored


# ----------------------------------------------------------- scripted trajectories


def _inside(box, x: float, y: float) -> bool:
    return box[0] <= x <= box[1] and box[2] <= y <= box[3]


def _reference(positions: list[tuple[float, float]]) -> list[tuple[float, bool]]:
    """(reward, ended) per step of ``bottom_left then top_right then bottom_left``, by its definition.

    Each goal counts from the step after the previous one was reached; the third
    pays 1000 and ends the episode; every other step pays 0 (the task has no
    step reward).
    """
    goals = (BOTTOM_LEFT, TOP_RIGHT, BOTTOM_LEFT)
    stage, out = 0, []
    for x, y in positions:
        if _inside(goals[stage], x, y):
            stage += 1
        if stage == len(goals):
            out.append((1000.0, True))
            break
        out.append((0.0, False))
    return out


#: Points the ball is set at: room centres and corners, doorways, and the rooms' boundaries in the doorways
#: (x = -0.5 in the bottom doorway, x = 0.5 in the top one, y = -0.5 in the left one).
POINTS = [(-1.5, -1.5), (-2.3, -2.3), (-0.7, -0.7), (1.5, 1.5), (2.3, 0.7), (-1.5, 1.5), (1.5, -1.5),
          (-1.0, 0.0), (1.0, 0.0), (0.0, 1.0), (0.0, -1.0), (-0.5, -1.0), (-0.5000001, -1.0), (0.5, 1.0),
          (0.4999999, 1.0), (-1.0, -0.5), (-1.0, -0.4999999)]


def _walk(env, points):
    """Sets the ball at each point and steps with zero force; (reward, terminated) and the ball's position per step."""
    env.reset(seed=0)
    base = env.unwrapped
    got, positions = [], []
    for x, y in points:
        base.set_state(np.array([x, y]), np.zeros(2))
        _, reward, terminated, truncated, info = env.step(np.zeros(2))
        qpos = base.data.qpos
        positions.append((float(qpos[0]), float(qpos[1])))
        assert (info[COMPUTED_PREFIX + "x"], info[COMPUTED_PREFIX + "y"]) == positions[-1]
        assert not info["rm_env_terminated"] and not truncated
        got.append((reward, terminated))
        if terminated:
            break
    return got, positions


@pytest.mark.parametrize("seed", range(6))
def test_scripted_trajectories_pay_exactly_what_the_task_says(seed):
    rng = np.random.default_rng(seed)
    points = [POINTS[k] for k in rng.integers(len(POINTS), size=40)]
    env = make_env(TASK)
    got, positions = _walk(env, points)
    assert positions == [(float(x), float(y)) for x, y in points[: len(positions)]]  # zero force: the ball stays
    assert got == _reference(positions)


def test_the_boundary_of_a_room_counts_and_the_round_trip_completes():
    env = make_env(TASK)
    got, _ = _walk(env, [(-0.4999999, -1.0), (-0.5, -1.0), (1.5, 1.5), (0.4999999, 1.0), (-0.5, -1.0)])
    assert got == [(0.0, False), (0.0, False), (0.0, False), (0.0, False), (1000.0, True)]


def _cells_task(tmp_path):
    """The task with its rooms in the map's cells: rows 4-5, columns 1-2 and rows 1-2, columns 4-5 (any scale)."""
    text = TASK.read_text()
    text = text.replace("x >= -2.5 & x <= -0.5 & y >= -2.5 & y <= -0.5", "row >= 4 & row <= 5 & col >= 1 & col <= 2")
    text = text.replace("x >= 0.5 & x <= 2.5 & y >= 0.5 & y <= 2.5", "row >= 1 & row <= 2 & col >= 4 & col <= 5")
    cells = tmp_path / "cells.rm"
    cells.write_text(text)
    return cells


def test_cells_and_boxes_give_the_same_labels(tmp_path):
    cells = _cells_task(tmp_path)
    by_box, by_cell = make_env(TASK), make_env(cells)
    rng = np.random.default_rng(1)
    # Away from the rooms' edges (a cell's edge belongs to one side, a box's to both).
    inner = [p for p in POINTS if all(abs(c - round(c + 0.5) + 0.5) > 1e-3 for c in p)]
    for env in (by_box, by_cell):
        env.reset(seed=0)
    for k in rng.integers(len(inner), size=60):
        labels = []
        for env in (by_box, by_cell):
            env.unwrapped.set_state(np.array(inner[k]), np.zeros(2))
            labels.append(env.step(np.zeros(2))[4]["rm_labels"])
        assert labels[0] == labels[1]


# ----------------------------------------------------------- starts


def test_starts_land_in_the_top_left_room_and_follow_the_seed():
    env = make_env(TASK)
    starts = []
    for seed in range(40):
        obs, info = env.reset(seed=seed)
        x, y = env.unwrapped.data.qpos[:2]
        assert -2.3 <= x <= -0.7 and 0.7 <= y <= 2.3 and obs[0] == x and obs[1] == y
        assert (info["maze_row"], info["maze_col"]) in {(1, 1), (1, 2), (2, 1), (2, 2)}
        starts.append((float(x), float(y)))
    assert len(set(starts)) == 40
    assert (float(env.reset(seed=7)[0][0]), float(env.unwrapped.data.qpos[1])) == starts[7]


def test_without_a_start_the_maze_starts_the_ball_in_its_reset_cells(tmp_path):
    text = "\n".join(line for line in TASK.read_text().splitlines() if not line.startswith("start"))
    path = tmp_path / "nostart.rm"
    path.write_text(text)
    env = make_env(path)
    for seed in range(10):
        _, info = env.reset(seed=seed)
        assert ROOMS[int(info["maze_row"])][int(info["maze_col"])] == "r"


# ----------------------------------------------------------- errors


def _task_with(tmp_path, *lines: str, env_block: str | None = None):
    text = TASK.read_text()
    if env_block is not None:
        text = text.replace('env "rmdsl/PointMaze-Rooms-v0"', env_block)
    path = tmp_path / "bad.rm"
    path.write_text(text + "\n" + "\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("source,message,hint", [
    ('body["ball"].x', "has no body 'ball'", "particle"),
    ("obs[6]", "obs[6] is outside the observation", "6 elements"),
    ('site["tip"].z', "has no site 'tip'", "particle_site"),
])
def test_a_declared_quantity_the_maze_lacks_is_a_located_error(tmp_path, capsys, source, message, hint):
    path = _task_with(tmp_path, f"quantity extra = {source}", "prop far = extra > 100", "assume !far")
    with pytest.raises(SourceError) as err:
        make_env(path)
    said = f"{err.value} {err.value.hint or ''}"
    assert str(err.value).startswith(f"{path}:32:18: error: ") and message in said and hint in said
    assert main(["env", str(path), "--steps", "5"]) == 2
    out = capsys.readouterr().err
    assert f"{path}:" in out and message in out and "Traceback" not in out


def test_a_name_the_domain_lacks_is_a_compile_error(tmp_path, capsys):
    path = _task_with(tmp_path, "prop high = z > 1", "assume !high")
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert "'z'" in err and "x_velocity" in err and "Traceback" not in err


@pytest.mark.parametrize("block,message", [
    ('env "rmdsl/PointMaze-Rooms-v0" { maze_map = "spiral" }', "unknown maze_map 'spiral'"),
    ('env "rmdsl/PointMaze-Rooms-v0" { maze_map = [[1, 2], [1, 1]] }', "maze_map must be"),
    ('env "rmdsl/PointMaze-Rooms-v0" { continuing_task = false }', "continuing_task cannot be set"),
])
def test_bad_maze_settings_are_clean_errors(tmp_path, capsys, block, message):
    path = _task_with(tmp_path, env_block=block)
    with pytest.raises(RmdslError, match=message):
        make_env(path)
    assert main(["env", str(path), "--steps", "5"]) == 2
    assert message in capsys.readouterr().err


def test_maps_by_name_and_by_rows():
    assert maze_map(None) == ROOMS and maze_map("umaze")[2] == [1, 1, 1, 0, 1]
    assert maze_map([[1, 1, 1], [1, 0, 1], [1, 1, 1]]) == [[1, 1, 1], [1, 0, 1], [1, 1, 1]]
    with pytest.raises(RmdslError, match="no free cell"):
        maze_map([[1, 1], [1, 1]])


def test_a_missing_gymnasium_robotics_names_the_extra(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "gymnasium_robotics.envs.maze.point_maze", None)
    with pytest.raises(RmdslError, match=r"rmdsl\[rl\]"):
        gym.make("rmdsl/PointMaze-UMaze-v0")


# ----------------------------------------------------------- AntMaze


def test_ant_maze_runs_the_rooms_task_in_cells(tmp_path):
    env = make_env(_cells_task(tmp_path), env_id="rmdsl/AntMaze-Rooms-v0", apply_start=False)
    env.reset(seed=0)
    base = env.unwrapped
    got = []
    # Room centres at AntMaze's scale (cells of side 4): top-left (-6, 6), bottom-left (-6, -6), top-right (6, 6).
    for x, y in ((-6.0, 6.0), (-6.0, -6.0), (6.0, 6.0), (-6.0, 6.0), (-6.0, -6.0)):
        qpos = base.data.qpos.copy()
        qpos[:2] = (x, y)
        base.set_state(qpos, np.zeros_like(base.data.qvel))
        obs, reward, terminated, _, info = env.step(np.zeros(8))
        tx, ty = base.data.qpos[:2]
        assert (obs[105], obs[106]) == (tx, ty) and math.dist((info["x_position"], info["y_position"]), (tx, ty)) < 1e-3
        assert (info["maze_row"], info["maze_col"]) == _cell_by_geometry(ROOMS, 4.0, tx, ty)
        assert math.dist((tx, ty), (x, y)) < 0.1 and math.isfinite(info["reward_ctrl"])
        got.append((reward, terminated))
    assert got == [(0.0, False)] * 4 + [(1000.0, True)]


# ----------------------------------------------------------- training


def test_sac_crm_trains_briefly_from_the_cli(tmp_path):
    out = tmp_path / "run"
    code = main(["train", TASK_ID, "--algo", "sac", "--method", "crm", "--steps", "300", "--out", str(out),
                 "--no-progress", "--set", "net_arch=[32, 32]", "--set", "learning_starts=100",
                 "--set", "max_episode_steps=100", "--set", "buffer_size=1000", "--set", "eval_every=0",
                 "--set", "checkpoint_every=300"])
    assert code == 0
    run = RunDir(out)
    assert (out / "final_model.zip").exists() and run.latest_checkpoint() is not None
    rows = run.read_rows("episodes.csv")
    assert len(rows) == 3 and all(math.isfinite(float(r["return"])) for r in rows)
    assert main(["eval", str(out), "--episodes", "1"]) == 0


def _brute_walls_near(domain: MazeDomain, low, high, radius: float, grid: float = 0.01) -> set:
    """Wall cells within ``radius`` of some centre of a dense grid over the box (plus the box's corners)."""
    maze = domain.maze.maze
    half = maze.maze_size_scaling / 2
    xs = np.append(np.arange(low[0], high[0], grid), high[0])
    ys = np.append(np.arange(low[1], high[1], grid), high[1])
    centres = np.array([(x, y) for x in xs for y in ys])
    out = set()
    for i, row in enumerate(maze.maze_map):
        for j, cell in enumerate(row):
            if cell != 1:
                continue
            cx, cy = maze.cell_rowcol_to_xy((i, j))
            dx = np.maximum(np.abs(centres[:, 0] - cx) - half, 0.0)
            dy = np.maximum(np.abs(centres[:, 1] - cy) - half, 0.0)
            if (np.hypot(dx, dy) < radius - grid).any():
                out.add((i, j))
    return out


def test_walls_near_a_start_match_brute_force():
    domain = make_env(TASK).unwrapped
    rng = np.random.default_rng(0)
    for _ in range(40):
        lo = rng.uniform(-3.4, 3.0, size=2)
        hi = lo + rng.uniform(0.0, 1.2, size=2)
        got = {(i, j) for i, j, _, _ in domain.walls_near(tuple(lo), tuple(hi))}
        want = _brute_walls_near(domain, lo, hi, 0.1)
        wider = _brute_walls_near(domain, lo, hi, 0.1 + 0.03)
        assert want <= got <= wider, (lo, hi)  # equal up to the grid's resolution at the robot's radius
    # The shipped start keeps the ball 0.2 from the walls around the top-left room.
    assert domain.walls_near((-2.3, 0.7), (-0.7, 2.3)) == []


def test_a_start_reaching_into_a_wall_is_a_clean_error(tmp_path, capsys):
    path = _task_with(tmp_path)
    path.write_text(path.read_text().replace("start x ~ uniform(-2.3, -0.7)", "start x ~ uniform(-2.3, 0.0)"))
    with pytest.raises(RmdslError, match=r"puts the robot into walls .*row 1 col 3 \(centre 0, 2\)"):
        make_env(path)
    assert main(["env", str(path), "--steps", "5"]) == 2
    assert "Traceback" not in capsys.readouterr().err
