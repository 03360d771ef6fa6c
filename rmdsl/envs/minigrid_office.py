"""An office world on MiniGrid: a room with a coffee machine, a mail room, an office and plants (lava).

The reward-machine literature's office world (Icarte et al.) on a small
MiniGrid room, for ``tasks/minigrid/office.rm``: the cells of the coffee
machine, the mail and the office are floor tiles of their own colours (the
agent walks over them; the task names their cells, MiniGrid marks them only
for the eye), and the decorations are lava, which ends MiniGrid's episode
when stepped on. The layout is fixed, as is the start (the centre, facing
up), so the grid is the same in every episode; the actions are MiniGrid's
first three (turn left, turn right, forward), the only ones that do
anything here.

The default 7x7 room (5x5 inside the walls; column ``x``, row ``y``, rows
growing downwards)::

    y=1   C . . . M        C coffee (yellow), M mail (blue)
    y=2   . L . L .        L lava (a plant)
    y=3   . . A . .        A the agent's start
    y=4   . L . L .
    y=5   . . O . .        O office (purple)
         x=1       5
"""

from __future__ import annotations

import gymnasium as gym
from minigrid.core.grid import Grid
from minigrid.core.mission import MissionSpace
from minigrid.core.world_object import Floor, Lava
from minigrid.minigrid_env import MiniGridEnv

__all__ = ["OFFICE", "OfficeEnv"]

#: The default layout: what stands on which cell, and the agent's start cell and direction (3: up).
OFFICE = {
    "size": 7,
    "coffee": (1, 1),
    "mail": (5, 1),
    "office": (3, 5),
    "plants": ((2, 2), (4, 2), (2, 4), (4, 4)),
    "start": (3, 3),
    "start_dir": 3,
}
#: The floor colour of each marked place.
COLOURS = {"coffee": "yellow", "mail": "blue", "office": "purple"}


class OfficeEnv(MiniGridEnv):
    """The office room (see the module docstring); the places' cells can be moved by keyword.

    Args:
        size: The room's side, walls included.
        coffee, mail, office: The cells of the places.
        plants: The cells of the decorations (lava).
        start, start_dir: The agent's start cell and direction.
        **kwargs: Passed to ``MiniGridEnv`` (``max_steps``, ``render_mode``, ...).
    """

    def __init__(self, size: int = OFFICE["size"], coffee=OFFICE["coffee"], mail=OFFICE["mail"],
                 office=OFFICE["office"], plants=OFFICE["plants"], start=OFFICE["start"],
                 start_dir: int = OFFICE["start_dir"], **kwargs) -> None:
        self.places = {"coffee": tuple(coffee), "mail": tuple(mail), "office": tuple(office)}
        self.plants = tuple(tuple(p) for p in plants)
        self.start, self.start_dir = tuple(start), int(start_dir)
        super().__init__(MissionSpace(mission_func=lambda: "deliver coffee and mail to the office"),
                         grid_size=size, see_through_walls=True, **kwargs)
        # Pickup, drop, toggle and done do nothing in this room: leaving them out shortens exploration.
        self.action_space = gym.spaces.Discrete(3)

    def _gen_grid(self, width: int, height: int) -> None:
        self.grid = Grid(width, height)
        self.grid.wall_rect(0, 0, width, height)
        for place, cell in self.places.items():
            self.grid.set(*cell, Floor(COLOURS[place]))
        for cell in self.plants:
            self.grid.set(*cell, Lava())
        self.agent_pos, self.agent_dir = self.start, self.start_dir
        self.mission = "deliver coffee and mail to the office"


def make_office(observation: str = "full", **kwargs) -> gym.Env:
    """Entry point of ``rmdsl/MiniGrid-Office-v0``: the office room in a :class:`~rmdsl.envs.minigrid.MiniGridDomain`."""
    from rmdsl.envs.minigrid import make_minigrid

    return make_minigrid(observation=observation, factory=OfficeEnv, **kwargs)
