"""Gymnasium-Robotics' mazes (PointMaze, AntMaze) as rmdsl domains: a flat observation, the robot's state exposed.

Gymnasium-Robotics (``gymnasium-robotics`` on PyPI) builds its mazes as
goal-conditioned environments: the observation is a dict (``observation``,
``achieved_goal``, ``desired_goal``), the reward pays reaching a goal the
maze draws itself, and the MuJoCo simulation sits one level down, in the
maze's ``point_env`` or ``ant_env``. :class:`MazeDomain` turns one into an
environment the ordinary declared-quantity mechanism
(:mod:`rmdsl.compiler.quantities`) can read, with nothing else in rmdsl
knowing about mazes:

* The observation is flat: the maze's ``observation`` followed by its
  ``achieved_goal`` (the robot's x, y). The desired goal is dropped: a task
  file says what to do. PointMaze's is ``[x, y, vx, vy, x, y]`` (the position
  first, where geometry shaping reads it), AntMaze's Ant-v5's observation
  without the torso's x, y (105 values, contact forces included), then x, y.
* It is a MuJoCo environment to the quantity readers: ``model``, ``data``,
  ``dt`` and ``set_state`` are the robot's, so ``qpos[i]``, ``qvel[i]``,
  ``body[...]`` and ``site[...]`` sources work and a task's ``start`` places
  the robot (``tasks/domains/point_maze.domain`` declares ``x = qpos[0]``).
* ``info`` holds the maze cell the robot is in, ``maze_row`` and ``maze_col``
  (row ``i`` and column ``j`` of the maze map, as Gymnasium-Robotics'
  ``cell_xy_to_rowcol`` numbers them: rows grow downwards, ``y`` upwards),
  besides what the robot reports (the Ant's reward terms). The maze's
  ``success`` key, about its own goal, is removed.

The maze's own goal is ignored: it never ends an episode (the entry points
fix ``continuing_task = true`` and ``reset_target = false``, under which
Gymnasium-Robotics never terminates; AntMaze also ignores the Ant's
unhealthy end), its reward is ignored like every env's, and its red target
marker is hidden. Its start is kept unless the task has a ``start``: the
maze resets the robot to one of its map's reset cells (``"r"``), with
uniform noise of ``position_noise_range`` times the cell size.

Coordinates: a map of ``H`` rows and ``W`` columns with cells of side ``s``
(1 for PointMaze, 4 for AntMaze) is centred on the origin; cell ``(i, j)``
covers ``x`` in ``[j s - W s / 2, (j + 1) s - W s / 2]`` and ``y`` in
``[H s / 2 - (i + 1) s, H s / 2 - i s]``.
"""

from __future__ import annotations

import contextlib
import io
import os
from collections.abc import Callable

import gymnasium as gym
import numpy as np

from rmdsl.errors import RmdslError
from rmdsl.extras import missing_extra

__all__ = ["INFO_KEYS", "MAPS", "ROOMS", "MazeDomain", "make_ant_maze", "make_point_maze"]

#: The ``info`` keys :class:`MazeDomain` writes (see the module docstring).
INFO_KEYS = ("maze_row", "maze_col")
_R = "r"  # Gymnasium-Robotics' mark of a reset cell (maps.RESET)
#: Four rooms of 2x2 cells around a central pillar, each joined to its two neighbours by a doorway of one
#: cell; the robot starts in the top-left room. With PointMaze's unit cells: top-left x, y in [-2.5, -0.5] x
#: [0.5, 2.5], top-right [0.5, 2.5] x [0.5, 2.5], bottom-left [-2.5, -0.5] x [-2.5, -0.5], bottom-right
#: [0.5, 2.5] x [-2.5, -0.5].
ROOMS = [
    [1, 1, 1, 1, 1, 1, 1],
    [1, _R, _R, 1, 0, 0, 1],
    [1, _R, _R, 0, 0, 0, 1],
    [1, 1, 0, 1, 0, 1, 1],
    [1, 0, 0, 0, 0, 0, 1],
    [1, 0, 0, 1, 0, 0, 1],
    [1, 1, 1, 1, 1, 1, 1],
]
#: Map name -> Gymnasium-Robotics' name of it (``maps.NAME``), or the map itself.
MAPS: dict[str, str | list] = {
    "rooms": ROOMS,
    "umaze": "U_MAZE",
    "open": "OPEN",
    "medium": "MEDIUM_MAZE",
    "large": "LARGE_MAZE",
}
#: Settings the entry points fix: the maze's goal must never end an episode nor move.
FIXED = {"continuing_task": True, "reset_target": False}


def _maze_module(name: str):
    """``gymnasium_robotics.envs.maze.<name>``, imported quietly.

    Importing Gymnasium-Robotics prints a notice about its Adroit hand
    environments to stderr (nothing to do with mazes, nothing a user can act
    on); it is swallowed here.

    Raises:
        RmdslError: ``gymnasium-robotics`` is not installed (naming the extra).
    """
    import importlib

    try:
        with contextlib.redirect_stderr(io.StringIO()):
            return importlib.import_module(f"gymnasium_robotics.envs.maze.{name}")
    except ModuleNotFoundError as exc:
        raise RmdslError(missing_extra(exc) or str(exc)) from None


def maze_map(spec: str | list | None) -> list:
    """The map a setting names: one of :data:`MAPS`, or a list of rows (``1`` wall, ``0`` free, ``"r"`` reset cell).

    Raises:
        RmdslError: An unknown name, or rows that are not a rectangle of ``0``,
            ``1``, ``"r"``, ``"g"`` and ``"c"``.
    """
    if spec is None:
        spec = "rooms"
    if isinstance(spec, str):
        if spec not in MAPS:
            raise RmdslError(f"unknown maze_map {spec!r}; maps: {', '.join(MAPS)} (or a list of rows)")
        found = MAPS[spec]
        return [list(row) for row in (getattr(_maze_module("maps"), found) if isinstance(found, str) else found)]
    rows = spec
    ok = (isinstance(rows, list) and rows and all(isinstance(r, list) and len(r) == len(rows[0]) > 0 for r in rows)
          and all(c in (0, 1, "r", "g", "c") and not isinstance(c, bool) for r in rows for c in r))
    if not ok:
        raise RmdslError("maze_map must be a map name or a rectangle of rows of 0 (free), 1 (wall), "
                         f'"r" (reset), "g" (goal), "c" (both), got {spec!r}')
    if not any(c != 1 for r in rows for c in r):
        raise RmdslError("maze_map has no free cell")
    return [list(r) for r in rows]


class MazeDomain(gym.Env):
    """A Gymnasium-Robotics maze as a flat-observation MuJoCo environment (see the module docstring).

    Not a :class:`gymnasium.Wrapper`: the quantity readers and start
    placement act on ``env.unwrapped``, which must be the object that has the
    robot's ``model``, ``data`` and ``set_state``.

    Args:
        maze: A Gymnasium-Robotics ``MazeEnv`` (a ``PointMazeEnv`` or an
            ``AntMazeEnv``), made with ``continuing_task=True``.
        render_mode: The maze's render mode.

    Raises:
        RmdslError: ``maze`` is not such a maze.
    """

    def __init__(self, maze: gym.Env, render_mode: str | None = None) -> None:
        robot = getattr(maze, "point_env", None) or getattr(maze, "ant_env", None)
        if robot is None or not hasattr(maze, "maze") or not isinstance(maze.observation_space, gym.spaces.Dict):
            raise RmdslError(f"MazeDomain needs a Gymnasium-Robotics PointMaze or AntMaze, got {type(maze).__name__}")
        self.maze, self.robot = maze, robot
        self.metadata = dict(maze.metadata)
        self.render_mode = render_mode
        self.action_space = maze.action_space
        space = maze.observation_space
        size = space["observation"].shape[0] + space["achieved_goal"].shape[0]
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(size,), dtype=np.float64)
        self._cell = maze.maze.cell_xy_to_rowcol
        # The maze's goal is ignored: its marker would only mislead whoever watches a video.
        robot.model.site_rgba[maze.target_site_id, 3] = 0.0

    def walls_near(self, low: tuple[float, float], high: tuple[float, float]) -> list[tuple[int, int, float, float]]:
        """The wall cells a robot centred anywhere in the box ``[low, high]`` of ``(x, y)`` would touch.

        Returns:
            ``(row, col, x, y)`` of each such cell, ``(x, y)`` its centre.

        The robot is its root body's largest geom, as a disc (the ball's
        radius, 0.1; the Ant's torso, 0.25): a cell counts when its square
        comes nearer the box than that (or overlaps it).
        """
        model = self.robot.model
        radius = max((float(model.geom_size[g][0]) for g in range(model.ngeom) if model.geom_bodyid[g] == 1), default=0.0)
        maze = self.maze.maze
        half = maze.maze_size_scaling / 2
        out = []
        for i, row in enumerate(maze.maze_map):
            for j, cell in enumerate(row):
                if cell != 1:
                    continue
                cx, cy = maze.cell_rowcol_to_xy((i, j))
                dx = max(cx - half - high[0], low[0] - (cx + half), 0.0)
                dy = max(cy - half - high[1], low[1] - (cy + half), 0.0)
                if dx * dx + dy * dy < radius * radius or (dx == 0.0 and dy == 0.0):
                    out.append((i, j, float(cx), float(cy)))
        return out

    # -- what the quantity readers use: the robot's simulation -----------------
    @property
    def model(self):
        return self.robot.model

    @property
    def data(self):
        return self.robot.data

    @property
    def dt(self) -> float:
        return self.robot.dt

    def set_state(self, qpos, qvel) -> None:
        self.robot.set_state(qpos, qvel)

    def _get_obs(self) -> np.ndarray:
        """The observation of the simulation's current state (after :meth:`set_state`)."""
        raw = self.robot._get_obs()
        raw = raw[0] if isinstance(raw, tuple) else raw  # PointMaze's robot returns (obs, info)
        return self._flat(self.maze._get_obs(raw))

    def _get_reset_info(self) -> dict:
        """The reset ``info`` of the simulation's current state (after :meth:`set_state`)."""
        return self._facts(dict(self.robot._get_reset_info()))

    # -- observation and facts --------------------------------------------------
    @staticmethod
    def _flat(obs: dict) -> np.ndarray:
        return np.concatenate((obs["observation"], obs["achieved_goal"])).astype(np.float64, copy=False)

    def _facts(self, info: dict) -> dict:
        info.pop("success", None)  # about the maze's own goal, which the task ignores
        qpos = self.robot.data.qpos
        row, col = self._cell((qpos[0], qpos[1]))
        info["maze_row"], info["maze_col"] = float(row), float(col)
        return info

    # -- gym API --------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        # The maze gets a seed of its own, drawn from this env's: a task's start is drawn from this env's
        # np_random, and the same seed in both would feed the maze's noise and the start the same numbers.
        inner = None if seed is None else int(self.np_random.integers(2**31 - 1))
        obs, info = self.maze.reset(seed=inner, options=options)
        return self._flat(obs), self._facts(dict(info))

    def step(self, action):
        obs, reward, terminated, truncated, info = self.maze.step(action)
        return self._flat(obs), float(reward), bool(terminated), bool(truncated), self._facts(dict(info))

    def render(self):
        return self.maze.render()

    def close(self) -> None:
        self.maze.close()


def _make(module: str, cls: str, maze_map_spec, render_mode, kwargs: dict) -> MazeDomain:
    fixed = sorted(set(kwargs) & set(FIXED))
    if fixed:
        raise RmdslError(f"{', '.join(fixed)} cannot be set: rmdsl ignores the maze's goal, so it never ends an "
                         "episode (continuing_task = true, reset_target = false); the task says what to do")
    factory: Callable[..., gym.Env] = getattr(_maze_module(module), cls)
    env = factory(maze_map=maze_map(maze_map_spec), render_mode=render_mode, **FIXED, **kwargs)
    # Gymnasium-Robotics writes each maze's model to a new file in the temporary folder and leaves it there;
    # the model is loaded by now, and a sweep makes thousands of envs.
    with contextlib.suppress(OSError):
        os.remove(env.tmp_xml_file_path)
    return MazeDomain(env, render_mode)


def make_point_maze(maze_map: str | list | None = None, render_mode: str | None = None, **kwargs) -> MazeDomain:
    """Entry point of the ``rmdsl/PointMaze-*`` ids: a PointMaze in a :class:`MazeDomain`.

    Args:
        maze_map: A name of :data:`MAPS` (default ``"rooms"``) or a list of rows.
        render_mode: The maze's render mode.
        **kwargs: PointMaze's other settings (``position_noise_range``, ...);
            not ``continuing_task`` or ``reset_target`` (fixed, see the module
            docstring).

    Raises:
        RmdslError: ``gymnasium-robotics`` is missing (naming the extra), a bad
            map, or a fixed setting given.
    """
    return _make("point_maze", "PointMazeEnv", maze_map, render_mode, kwargs)


def make_ant_maze(maze_map: str | list | None = None, render_mode: str | None = None, **kwargs) -> MazeDomain:
    """Entry point of the ``rmdsl/AntMaze-*`` ids: an AntMaze (v5, cells of side 4) in a :class:`MazeDomain`.

    Args and raises as :func:`make_point_maze`; ``**kwargs`` also reach the Ant
    (``ctrl_cost_weight``, ...).
    """
    return _make("ant_maze_v5", "AntMazeEnv", maze_map, render_mode, kwargs)
