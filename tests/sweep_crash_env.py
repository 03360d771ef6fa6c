"""A point mass that raises after a number of steps: a run that crashes, for the sweep's retry tests.

Registered as ``tests.sweep_crash_env:SweepCrash1D-v0`` (Gymnasium imports
this module when an ``env`` block names that id), so worker processes that
make a run on it crash in the middle of training, like a run hitting a bug.
"""

from __future__ import annotations

import gymnasium as gym

from rmdsl.envs.point_mass import PointMassEnv


class CrashingPointMass(PointMassEnv):
    """The 1-D point mass of ``rmdsl/PointMass1D-v0`` whose ``crash_after``-th step raises."""

    def __init__(self, crash_after: int = 50, crash_errno: int = 0, **kwargs) -> None:
        super().__init__(dim=1, max_speed=2.5, dt=0.1, bounds=12.0, **kwargs)
        self.crash_after = crash_after
        self.crash_errno = crash_errno
        self.steps = 0

    def step(self, action):
        self.steps += 1
        if self.steps >= self.crash_after:
            if self.crash_errno:  # as a write to a full disk fails
                import os

                raise OSError(self.crash_errno, os.strerror(self.crash_errno), "/planted/replay_buffer.pkl")
            raise RuntimeError(f"planted crash at step {self.steps}")
        return super().step(action)


if "SweepCrash1D-v0" not in gym.envs.registry:
    gym.register("SweepCrash1D-v0", entry_point="tests.sweep_crash_env:CrashingPointMass")


def task_text(crash_after: int, crash_errno: int = 0) -> str:
    """Half-Cheetah task 1 on the crashing point mass (a task file's text)."""
    return f'''task crash_task "Task 1 on a point mass that crashes"
env "tests.sweep_crash_env:SweepCrash1D-v0" {{
    crash_after = {crash_after}, crash_errno = {crash_errno}
}}
max_steps 100
point A = -2
point B = 2
start x ~ uniform(A, B)
prop at_b = x >= B
prop at_a = x <= A
spec forever(at_b then at_a)
reward cycle 1000
reward step reward_ctrl
'''
