"""The environment layer: labelling, the reward-machine wrapper, registered tasks.

Imports Gymnasium (and, when a MuJoCo task is made, MuJoCo); the compiler and
automaton layers never do.
"""

from rmdsl.envs.factory import make_env
from rmdsl.envs.labelling import Labeller
from rmdsl.envs.registration import TASK_IDS, register_envs, task_for_id
from rmdsl.envs.wrapper import RewardMachineEnv

__all__ = ["Labeller", "RewardMachineEnv", "TASK_IDS", "make_env", "register_envs", "task_for_id"]
