"""The environment layer: labelling, the reward-machine wrappers, registered tasks.

Imports Gymnasium (and, when a MuJoCo task is made, MuJoCo); the compiler and
automaton layers never do. The vector-env helpers (:func:`make_vec_env`,
:class:`RewardMachineVecEnv`) need Stable-Baselines3 and are imported on first
use.
"""

from rmdsl.envs.factory import make_env
from rmdsl.envs.labelling import Labeller
from rmdsl.envs.registration import TASK_IDS, register_envs, task_for_id
from rmdsl.envs.start import StartStateWrapper
from rmdsl.envs.wrapper import InvalidActionError, RewardMachineEnv

__all__ = [
    "TASK_IDS",
    "InvalidActionError",
    "Labeller",
    "RewardMachineEnv",
    "RewardMachineVecEnv",
    "StartStateWrapper",
    "make_env",
    "make_vec_env",
    "register_envs",
    "task_for_id",
]

_LAZY = {"make_vec_env", "RewardMachineVecEnv"}


def __getattr__(name: str):
    if name in _LAZY:
        from rmdsl.envs import vec

        return getattr(vec, name)
    raise AttributeError(f"module 'rmdsl.envs' has no attribute {name!r}")
