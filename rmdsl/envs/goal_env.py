"""A domain's environment as a goal-reaching task, in the form hindsight relabelling needs.

Observations are GoalEnv-style dicts: ``observation`` (the environment's own
observation, positions included), ``achieved_goal`` (the robot's position,
read from the observation's position columns) and ``desired_goal`` (the
goal). Each episode draws a goal uniformly from the domain's goal box
(:class:`rmdsl.compiler.skill_domains.SkillDomain`; on the point masses,
within their walls); on the point masses the
start is drawn from the same box too (they can be placed anywhere; a MuJoCo
robot starts where its environment puts it, and is carried away from there
by its own episodes).

Reward per step::

    r = reward_ctrl + success_reward · [‖achieved − goal‖ <= tolerance]
        + progress_reward · (‖achieved_before − goal‖ − ‖achieved − goal‖)
        + fall_reward · [the environment ended the episode, the goal not reached]

the environment's control cost (``info["reward_ctrl"]``, every domain here
has one) kept as the step cost, a success reward, and a reward for the
distance closed this step. The progress term is a difference of potentials
(with γ = 1, so not exactly policy-invariant under discounting); it sums to
the start's distance minus the end's, and it is what gives a short run's
critic a gradient towards the goal before successes are common (measured
in README, "New tasks without new training"). ``info`` carries the position
before the step (``previous_achieved_goal``) so that relabelled goals get
the same term. The episode ends
(``terminated``) on reaching the goal, else at the time limit (truncated).
``fall_reward`` (≤ 0) prices an end the environment makes itself (a fall,
with ``end_on_fall``), as a task's ``reward env_end`` does: without it,
every step costs control and only the goal pays, so ending the episode by
falling beats every policy that has not yet learned to reach goals (the
trap of the Ant tasks, issue 16). Off by default: on the Ant skill it did
not make falls rarer in 100k steps (benchmarks/README.md).

**Chained goals** (``chain_goals`` > 1): after an episode that reached its
goal, the next :meth:`GoalReachEnv.reset` keeps the robot where it is,
moving as it was, and draws a fresh goal, up to ``chain_goals`` goals per
physical episode; each goal is still an episode of its own to the learner
(its own time limit, its own relabelled goals). Why: a MuJoCo robot's
episodes all start at rest near its origin, so a skill trained on single
goals never sees the states a composed task hands it, arriving at one goal
at speed and turned to the next (measured on Half-Cheetah task 1, README,
"New tasks without new training"). A reset with a seed, or with a start
``position``, is always fresh, and so is one after an episode that did not
reach its goal or that the environment itself ended.
:meth:`GoalReachEnv.compute_reward` and :meth:`GoalReachEnv.compute_terminated`
compute both for relabelled goals, vectorised, from the stored ``info``
(:meth:`GoalReachEnv.reward_of` from arrays), and ``info["env_terminated"]``
says whether the environment itself ended the episode (a relabelled
transition ends there too).

So that the run layer logs skill episodes as it logs a task's
(:class:`rmdsl.learners.callbacks.TrainingCallback`: ``episodes.csv`` with
returns, completions and visits), each step's ``info`` also carries the
reward-machine keys of a two-state machine: ``u0`` on the way, ``u1`` the
goal reached; valuation 1 is "within tolerance", so a completion is a
success (:data:`REACH_REWARD_CONSTANT`).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from rmdsl.compiler.skill_domains import SkillDomain
from rmdsl.envs.factory import make_base_env

__all__ = ["REACH_REWARD_CONSTANT", "GoalReachEnv", "skill_observation"]

#: The constant rewards of the two-state machine the episodes are logged as: reaching (valuation 1 in ``u0``) pays.
REACH_REWARD_CONSTANT = np.array([[0.0, 1.0], [0.0, 0.0]])


def skill_observation(env_obs: np.ndarray, columns: tuple[int, ...], goal: np.ndarray) -> dict[str, np.ndarray]:
    """The skill's observation of an environment observation and a goal (also how a composed policy asks it)."""
    env_obs = np.asarray(env_obs, dtype=np.float32)
    return {
        "achieved_goal": env_obs[list(columns)].copy(),
        "desired_goal": np.asarray(goal, dtype=np.float32).copy(),
        "observation": env_obs,
    }


def _distance(a, b) -> np.ndarray:
    return np.linalg.norm(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64), axis=-1)


class GoalReachEnv(gym.Env):
    """The goal-reaching task of a domain (see the module docstring).

    Args:
        domain: The domain.
        tolerance: How near counts as reached.
        success_reward: The reward on reaching the goal.
        max_episode_steps: The time limit.
        render_mode: Passed to the environment.
        progress_reward: The reward per unit of distance closed (0: none).
        chain_goals: Goals per physical episode (see the module docstring; 1: every episode starts fresh).
        end_on_fall: Make the environment with the domain's ``fall_kwargs``, so that a fall ends the episode.
        fall_reward: The reward on a step the environment ends itself without the goal reached (≤ 0).

    Raises:
        ValueError: ``chain_goals`` or ``max_episode_steps`` below 1.
    """

    def __init__(self, domain: SkillDomain, tolerance: float, success_reward: float, max_episode_steps: int,
                 render_mode: str | None = None, progress_reward: float = 0.0, chain_goals: int = 1,
                 end_on_fall: bool = False, fall_reward: float = 0.0) -> None:
        super().__init__()
        if int(chain_goals) < 1 or int(max_episode_steps) < 1:
            raise ValueError(f"chain_goals and max_episode_steps must be >= 1, got {chain_goals} and {max_episode_steps}")
        kwargs = dict(domain.env_kwargs)
        if end_on_fall:
            kwargs.update(domain.fall_kwargs)
        if render_mode is not None:
            kwargs["render_mode"] = render_mode
        self.chain_goals = int(chain_goals)
        self.max_episode_steps = int(max_episode_steps)
        # The environment's own limit spans the whole chain; each goal's limit is counted here.
        self.env = make_base_env(domain.env_id, self.max_episode_steps * self.chain_goals, kwargs)
        self.domain = domain
        self.columns = domain.position_columns
        self.tolerance = float(tolerance)
        self.success_reward = float(success_reward)
        self.progress_reward = float(progress_reward)
        self.fall_reward = float(fall_reward)
        self.box = np.asarray(domain.goal_box, dtype=np.float64)
        walls = getattr(self.env.unwrapped, "bounds", None)
        if walls is not None:
            # The point masses stop at walls: a goal beyond one could never be reached.
            self.box = np.clip(self.box, -(walls - self.tolerance), walls - self.tolerance)
        inner = self.env.observation_space
        dim = domain.dim
        goal_space = spaces.Box(low=self.box[:, 0].astype(np.float32), high=self.box[:, 1].astype(np.float32), dtype=np.float32)
        self.observation_space = spaces.Dict({
            "achieved_goal": spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32),
            "desired_goal": goal_space,
            "observation": spaces.Box(-np.inf, np.inf, shape=inner.shape, dtype=np.float32),
        })
        self.action_space = self.env.action_space
        self.render_mode = render_mode
        # Placing the start needs the environment's own reset option; only the point masses have one.
        self._placeable = domain.env_id.startswith("rmdsl/PointMass")
        self.goal = self.box.mean(axis=1)
        self._steps = 0  # steps towards the current goal
        self._chained = 0  # goals before the current one in this physical episode
        self._carry = False  # the next reset continues the physical episode
        self._last_obs: np.ndarray | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        goal = options.pop("goal", None)
        self.goal = self.np_random.uniform(self.box[:, 0], self.box[:, 1]) if goal is None else np.asarray(goal, dtype=np.float64)
        self._steps = 0
        if self._carry and seed is None and not options:
            self._carry = False
            self._chained += 1
            out = skill_observation(self._last_obs, self.columns, self.goal)
            self._position = out["achieved_goal"]
            return out, {"chained_goal": self._chained}
        self._carry, self._chained = False, 0
        inner = {}
        if self._placeable and "position" not in options:
            inner["position"] = self.np_random.uniform(self.box[:, 0], self.box[:, 1])
        inner.update(options)
        obs, info = self.env.reset(seed=int(self.np_random.integers(2**31 - 1)), options=inner or None)
        out = skill_observation(obs, self.columns, self.goal)
        self._position = out["achieved_goal"]
        self._last_obs = obs
        return out, info

    def step(self, action):
        obs, _, env_terminated, env_truncated, info = self.env.step(action)
        self._steps += 1
        self._last_obs = obs
        out = skill_observation(obs, self.columns, self.goal)
        # The position before the step, for the progress term of relabelled goals too (HER passes the stored info).
        info = dict(info, previous_achieved_goal=self._position, env_terminated=bool(env_terminated))
        self._position = out["achieved_goal"]
        reached = bool(self.compute_terminated(out["achieved_goal"], out["desired_goal"], info))
        reward = float(self.compute_reward(out["achieved_goal"], out["desired_goal"], info))
        info = dict(info, is_success=reached, rm_reward=reward, rm_state=0, rm_valuation=int(reached),
                    rm_next_state=int(reached))
        truncated = env_truncated or self._steps >= self.max_episode_steps
        self._carry = (reached and not env_terminated and not env_truncated
                       and self._chained + 1 < self.chain_goals)
        return out, reward, reached or env_terminated, truncated and not reached, info

    def compute_terminated(self, achieved_goal, desired_goal, info=None) -> np.ndarray | bool:
        """Whether each achieved goal lies within the tolerance of its desired goal."""
        return _distance(achieved_goal, desired_goal) <= self.tolerance

    def compute_reward(self, achieved_goal, desired_goal, info) -> np.ndarray | float:
        """The step reward (module docstring) for each row, its control cost and previous position read from ``info``.

        ``info`` is one dict or a sequence of them; a missing key counts as
        no control cost, no distance closed and no end by the environment.
        """
        if isinstance(info, dict):
            ctrl = float(info.get("reward_ctrl", 0.0))
            before = info.get("previous_achieved_goal", achieved_goal)
            ended = bool(info.get("env_terminated", False))
        else:
            ctrl = np.array([float(i.get("reward_ctrl", 0.0)) for i in info])
            before = np.array([i.get("previous_achieved_goal", a) for i, a in zip(info, achieved_goal)])
            ended = np.array([bool(i.get("env_terminated", False)) for i in info])
        return self.reward_of(achieved_goal, desired_goal, ctrl, before, ended)

    def reward_of(self, achieved_goal, desired_goal, ctrl, previous_achieved_goal,
                  env_terminated=False) -> np.ndarray | float:
        """The step reward from plain arrays (the module docstring's formula).

        The one owner of the formula, for real steps (:meth:`compute_reward`)
        and for relabelled ones, whose control cost and previous position a
        replay buffer keeps as arrays (:class:`rmdsl.learners.skills.ReachHerBuffer`).
        """
        reached = self.compute_terminated(achieved_goal, desired_goal)
        reward = ctrl + self.success_reward * reached
        if self.fall_reward:
            reward = reward + self.fall_reward * (np.asarray(env_terminated, dtype=bool) & ~np.asarray(reached, dtype=bool))
        if self.progress_reward:
            closed = _distance(previous_achieved_goal, desired_goal) - _distance(achieved_goal, desired_goal)
            reward = reward + self.progress_reward * closed
        return reward

    def render(self):
        return self.env.render()

    def close(self) -> None:
        self.env.close()
