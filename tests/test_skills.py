"""Goal-conditioned skills composed by the compiled machine (issue 21): ``rmc skills``, ``rmc solve``.

The composition is checked with a scripted skill ("go straight to the goal",
an independent reference for what a perfect skill does), the planner against
brute force over region sequences, the geometry against a grid search; the
learned skill with a short run per point-mass domain (the run layer's files,
resume, ``rmc solve`` on it), and a slow test that it solves every toy task.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from rmdsl.cli import main
from rmdsl.compiler.regions import Ball, Interval, contains, nearest_point, proposition_regions
from rmdsl.compiler.shipped import SHIPPED_TASKS, load_shipped
from rmdsl.compiler.skill_domains import SKILL_DOMAINS
from rmdsl.compiler.task import parse_and_compile
from rmdsl.errors import RmdslError
from rmdsl.learners.composed import MARGIN_FACTOR, solve
from rmdsl.learners.shaping import value_iteration
from rmdsl.learners.skill_plan import SkillPlanner
from rmdsl.runs.skill_config import make_skill_config
from rmdsl.runs.solved import is_solved

TOY = [t for t in SHIPPED_TASKS if t.startswith(("rmdsl/Point1D", "rmdsl/Point2D"))]
STEP = 0.25  # the toy point mass's full-speed step (registration.POINT_MASS_KWARGS)

NEW_TASK = """
task zigzag "Touch 5, then -4, then 7, then back below 1: a route no shipped task takes."
env "rmdsl/PointMass1D-v0" {
    exclude_current_positions_from_observation = false
}
max_steps 500
prop far_right = x >= 5
prop far_left  = x <= -4
prop farther   = x >= 7
prop home      = x <= 1
spec far_right then far_left then farther then home
reward complete 1000
reward step reward_ctrl
"""

HEADER = """env "rmdsl/PointMass1D-v0" {
    exclude_current_positions_from_observation = false
}
max_steps 300
reward complete 1000
reward step reward_ctrl
"""


class Oracle:
    """A perfect skill for the point mass: the velocity command straight at the goal."""

    def __init__(self, tolerance: float) -> None:
        self.tolerance = tolerance

    def predict(self, obs, deterministic=True):
        return np.clip((obs["desired_goal"] - obs["achieved_goal"]) / STEP, -1, 1).astype(np.float32)


def _domain(task_id: str):
    return SKILL_DOMAINS["point1d" if "Point1D" in task_id else "point2d"]


def _solved(report: dict, episodes: int) -> bool:
    return is_solved(report["min_completions"], report["successes"], report["repeating"], episodes)


# -- geometry --------------------------------------------------------------------------------------------------------


def test_nearest_point_matches_a_grid_search():
    rng = np.random.default_rng(0)
    grid = np.stack(np.meshgrid(np.linspace(-4, 4, 401), np.linspace(-4, 4, 401)), -1).reshape(-1, 2)
    cases = [
        ((Ball((0.0, 2.0), 0.8),), (Ball((2.0, 0.0), 0.8),)),
        ((Ball((0.0, 2.0), 1.0), Interval(0, 0.5, math.inf)), ()),
        ((Interval(0, -math.inf, 1.0), Interval(1, 0.5, math.inf)), (Interval(0, -math.inf, -1.0),)),
    ]
    for inside, outside in cases:
        ok = np.array([all(contains(r, g, 0.1) for r in inside) and not any(contains(r, g, -0.1) for r in outside)
                       for g in grid])
        for _ in range(5):
            p = rng.uniform(-3, 3, size=2)
            got = nearest_point(inside, outside, p, 0.1)
            want = grid[ok][np.argmin(np.linalg.norm(grid[ok] - p, axis=1))]
            assert got is not None
            assert np.linalg.norm(got - p) <= np.linalg.norm(want - p) + 1e-9  # nothing on the grid is nearer
            assert np.linalg.norm(got - p) >= np.linalg.norm(want - p) - 0.03  # and it is as near (grid step 0.02)
            assert all(contains(r, got, 0.1 - 1e-6) for r in inside)
    assert nearest_point((Interval(0, 4, math.inf),), (Interval(0, 4, math.inf),), np.zeros(1), 0.2) is None


# -- the planner against brute force ---------------------------------------------------------------------------------


def _brute_force(task, regions, margin, u, p):
    """The cheapest cost to the next payment over every region sequence, from the definitions (not the planner)."""
    tables = task.machine.tables
    values = value_iteration(tables, 0.9)
    k = len(task.machine.propositions)
    vids = np.flatnonzero(tables.possible)

    def progress(state):
        stay = max([tables.reward_constant[state, v] for v in vids if tables.next_state[state, v] == state], default=0.0)
        stay += 0.9 * values[state]
        for v in vids:
            t = int(tables.next_state[state, v])
            if t != state and tables.reward_constant[state, v] + 0.9 * values[t] > stay + 1e-9:
                yield int(v), t, bool(tables.reward_constant[state, v] > 0 or tables.terminal[t])

    # Every sequence of progress valuations up to a payment, as explicit lists.
    sequences, stack = [], [(u, [])]
    while stack:
        state, seq = stack.pop()
        for v, t, pays in progress(state):
            (sequences if pays else stack).append((t, seq + [v]) if not pays else seq + [v])
    best = math.inf
    for seq in sequences:
        pos, cost = np.asarray(p, float), 0.0
        for v in seq:
            inside = tuple(regions[i] for i in range(k) if regions[i] is not None and (v >> i) & 1)
            outside = tuple(regions[i] for i in range(k) if regions[i] is not None and not (v >> i) & 1)
            g = nearest_point(inside, outside, pos, margin)
            if g is None:
                cost = math.inf
                break
            cost, pos = cost + float(np.linalg.norm(g - pos)), g
        best = min(best, cost)
    return best


@pytest.mark.parametrize("task_id", TOY)
def test_planner_matches_brute_force(task_id):
    task = load_shipped(task_id)
    domain = _domain(task_id)
    regions = proposition_regions(task.label_plan, domain.quantities.position)
    margin = 0.3
    planner = SkillPlanner(task.machine, regions, margin)
    rng = np.random.default_rng(1)
    for u in range(task.machine.num_states):
        if task.machine.tables.terminal[u] or not planner.options[u]:
            continue
        for _ in range(4):
            p = rng.uniform(-5, 5, size=domain.dim)
            choice = planner.choose(u, p)
            assert choice is not None
            assert choice.cost == pytest.approx(_brute_force(task, regions, margin, u, p), abs=1e-6)


def test_either_branch_takes_the_cheaper_way_to_the_payment():
    """Half-Cheetah task 4 from x = -1.5: A is nearer, but B is on the way to C and D (7.5 + m against 8.5 + 3m)."""
    task = load_shipped("rmdsl/Point1D-Task4-v0")
    m = 0.3
    planner = SkillPlanner(task.machine, proposition_regions(task.label_plan, ("x",)), m)
    choice = planner.choose(task.machine.initial, np.array([-1.5]))
    assert choice.goal == pytest.approx([2 + m]) and choice.cost == pytest.approx(7.5 + m)
    # When the rest of the way lies beyond A, A wins although B is nearer: from 0.5, A then -3 costs
    # (2.5 + m) + 1 against (1.5 + m) + (5 + 2m) through B.
    props = "prop at_a = x <= -2\nprop at_b = x >= 2\nprop at_m = x <= -3\n"
    task = parse_and_compile(f'task t "t"\n{HEADER}{props}spec either(at_a, at_b) then at_m\n', "t.rm")
    planner = SkillPlanner(task.machine, proposition_regions(task.label_plan, ("x",)), m)
    choice = planner.choose(task.machine.initial, np.array([0.5]))
    assert choice.goal == pytest.approx([-2 - m]) and choice.cost == pytest.approx(3.5 + m)


# -- zero-shot with a perfect skill ----------------------------------------------------------------------------------


@pytest.mark.parametrize("task_id", TOY)
def test_every_toy_task_is_solved_zero_shot_by_the_composed_oracle(task_id):
    domain = _domain(task_id)
    report = solve(task_id, Oracle(domain.tolerance), domain, 5, 0)
    assert _solved(report, 5), report


def test_solve_counts_where_the_episodes_spend_their_steps(tmp_path, capsys):
    """Visits as rmc eval counts them: every step once, in the state it was taken from; --trace draws them."""
    from rmdsl.cli.solve_cmd import steps_by_state
    from rmdsl.render.dot import Visits

    report = solve("rmdsl/Point1D-Task1-v0", Oracle(0.15), SKILL_DOMAINS["point1d"], 2, 0, trace=str(tmp_path / "t.dot"))
    visits = report["visits"]
    steps = visits.steps_in()
    task = load_shipped("rmdsl/Point1D-Task1-v0")
    assert sum(steps.values()) == 2 * task.max_episode_steps  # a repeating task runs to its time limit
    # Entering u1 (reaching B) and leaving it (reaching A, paid) alternate: the payments are u1's exits.
    assert visits.states[0] == 2 + report["mean_completions"] * 2 and visits.episodes == 2
    assert "visits in 2 episodes" in (tmp_path / "t.dot").read_text()
    hand = Visits({0: 1, 1: 1}, {(0, 0): 3, (0, 1): 1, (1, 1): 6}, 1)
    assert hand.steps_in() == {0: 4, 1: 6}
    assert steps_by_state(hand) == "u0 40% (entered 1\u00d7), u1 60% (entered 1\u00d7)"
    assert steps_by_state(hand, {0: "start", 1: "at_b"}).startswith("start 40% (entered 1\u00d7), at_b 60%")
    assert report["state_labels"] == {0: "u0", 1: "u1"}


def test_a_task_written_only_here_is_solved_zero_shot(tmp_path):
    path = tmp_path / "zigzag.rm"
    path.write_text(NEW_TASK)
    report = solve(str(path), Oracle(0.15), SKILL_DOMAINS["point1d"], 3, 0)
    assert report["successes"] == 3


@pytest.mark.parametrize("props, spec, needle", [
    ("prop at_a = x <= -2\nprop at_b = x >= 2\nprop fast = x_velocity > 1\n", "(at_b & fast) then at_a",
     "edge u0 -> u1 [at_b & fast]: it depends on fast"),
    ("prop at_b = x >= 2\nprop at_c = x <= -3\n", "!at_c U at_b", "[at_c]: it leads somewhere worse than staying"),
])
def test_guards_the_geometry_cannot_express_are_refused(tmp_path, capsys, props, spec, needle):
    task = parse_and_compile(f'task t "t"\n{HEADER}{props}spec {spec}\n', "t.rm")
    with pytest.raises(RmdslError, match=r"cannot compose the task from skills"):
        SkillPlanner(task.machine, proposition_regions(task.label_plan, ("x",)), 0.3)
    path = tmp_path / "t.rm"
    path.write_text(f'task t "t"\n{HEADER}{props}spec {spec}\n')
    assert main(["solve", str(path), "--skills", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert "not a run directory" in err and "Traceback" not in err


def test_goal_box_covers_every_shipped_region():
    for domain in SKILL_DOMAINS.values():
        box = np.asarray(domain.goal_box)
        for t in domain.task_ids:
            for r in proposition_regions(load_shipped(t).label_plan, domain.quantities.position):
                if isinstance(r, Interval):
                    for b in (r.low, r.high):
                        if math.isfinite(b):
                            assert box[r.axis, 0] < b < box[r.axis, 1]
                elif isinstance(r, Ball):
                    assert np.all(box[:, 0] < np.asarray(r.centre) - r.radius)
                    assert np.all(np.asarray(r.centre) + r.radius < box[:, 1])


def test_relabelled_transitions_end_where_they_reach_their_goal():
    from stable_baselines3.common.monitor import Monitor

    from rmdsl.learners.skills import _build, make_goal_env  # noqa: PLC2701 - the module's own builder
    from rmdsl.runs.skill_config import make_skill_config

    config = make_skill_config({"skill": "point1d", "learning_starts": 10_000, "net_arch": [8], "her_goals": 8})
    env = Monitor(make_goal_env(config))
    model = _build(config, env)
    model.learn(600)
    buffer = model.replay_buffer
    batch = np.random.default_rng(0).integers(0, buffer.pos, size=256)
    samples = buffer._get_virtual_samples(batch, np.zeros_like(batch))  # noqa: SLF001 - the method under test
    reached = np.linalg.norm(samples.next_observations["achieved_goal"].numpy()
                             - samples.next_observations["desired_goal"].numpy(), axis=1) <= 0.15
    assert reached.any() and not reached.all()
    assert np.array_equal(samples.dones.numpy().ravel() > 0.5, reached)
    # Scaled by 0.01: a success pays 10; a step closes at most 0.25 (progress 100 · 0.25 · 0.01) and costs
    # at most 0.001 of control, so every reward lies in one of two disjoint bands.
    rewards = samples.rewards.numpy().ravel()
    step = STEP * config.progress_reward * config.reward_scale + 1e-3
    assert np.all(np.abs(rewards[reached] - 1000 * config.reward_scale) <= step + 1e-6)
    assert np.all(np.abs(rewards[~reached]) <= step + 1e-6)


def test_relabelled_rewards_are_the_step_reward_from_its_definition():
    """Control cost, success and distance closed for the new goal; a buffer pickled before keeps success only."""
    from stable_baselines3.common.monitor import Monitor

    from rmdsl.learners.skills import _build, make_goal_env  # noqa: PLC2701 - the module's own builder
    from rmdsl.runs.skill_config import make_skill_config

    config = make_skill_config({"skill": "point1d", "learning_starts": 10_000, "net_arch": [8], "her_goals": 8})
    model = _build(config, Monitor(make_goal_env(config)))
    model.learn(600)
    buffer = model.replay_buffer
    # The buffer's arrays give back every real reward the env paid (which read the position before each step from
    # its info): so the stored observation is that position.
    n = buffer.pos
    env = model.env.envs[0].unwrapped
    real = env.reward_of(buffer.next_observations["achieved_goal"][:n, 0], buffer.observations["desired_goal"][:n, 0],
                         buffer.step_ctrl[:n, 0], buffer.observations["achieved_goal"][:n, 0])
    assert buffer.rewards[:n, 0] == pytest.approx(0.01 * real, abs=1e-5)
    batch = np.random.default_rng(1).integers(0, buffer.pos, size=256)
    samples = buffer._get_virtual_samples(batch, np.zeros_like(batch))  # noqa: SLF001 - the method under test
    x = samples.observations["achieved_goal"].numpy().ravel()
    x_next = samples.next_observations["achieved_goal"].numpy().ravel()
    goal = samples.observations["desired_goal"].numpy().ravel()
    action = samples.actions.numpy().ravel()
    reached = np.abs(x_next - goal) <= 0.15
    # The point mass's control cost is 0.1 a^2 (test_the_goal_reward_from_its_definition).
    want = 0.01 * (-0.1 * action**2 + 1000.0 * reached + 100.0 * (np.abs(x - goal) - np.abs(x_next - goal)))
    assert np.abs(action).max() > 0.1 and (np.abs(x - goal) != np.abs(x_next - goal)).any()
    assert samples.rewards.numpy().ravel() == pytest.approx(want, abs=1e-5)
    assert np.array_equal(samples.dones.numpy().ravel() > 0.5, reached)
    # A buffer pickled before the control costs were kept: relabelled as its run was trained.
    # A step the environment itself ended (a fall) ends every relabelled copy of it, reached or not.
    # And, with a fall_reward, pays it where the relabelled goal is not reached.
    buffer.env_terminated[batch[:8], 0] = True
    env.fall_reward = -700.0
    fell = buffer._get_virtual_samples(batch, np.zeros_like(batch))  # noqa: SLF001 - goals drawn anew
    fell_x_next = fell.next_observations["achieved_goal"].numpy().ravel()
    fell_goal = fell.observations["desired_goal"].numpy().ravel()
    fell_x = fell.observations["achieved_goal"].numpy().ravel()
    fell_reached = np.abs(fell_x_next - fell_goal) <= 0.15
    ended = np.isin(batch, batch[:8])
    assert np.array_equal(fell.dones.numpy().ravel() > 0.5, fell_reached | ended)
    want = 0.01 * (-0.1 * fell.actions.numpy().ravel()**2 + 1000.0 * fell_reached
                   + 100.0 * (np.abs(fell_x - fell_goal) - np.abs(fell_x_next - fell_goal)) - 700.0 * (ended & ~fell_reached))
    assert (ended & ~fell_reached).any() and fell.rewards.numpy().ravel() == pytest.approx(want, abs=1e-5)
    env.fall_reward = 0.0
    buffer.step_ctrl = None
    old = buffer._get_virtual_samples(batch, np.zeros_like(batch))  # noqa: SLF001 - goals drawn anew
    old_reached = np.abs(old.next_observations["achieved_goal"].numpy().ravel()
                         - old.observations["desired_goal"].numpy().ravel()) <= 0.15
    assert old_reached.any() and old.rewards.numpy().ravel() == pytest.approx(0.01 * 1000.0 * old_reached, abs=1e-6)


def test_the_goal_reward_from_its_definition():
    """Control cost, success and distance closed, step by step, against the formula in rmdsl.envs.goal_env."""
    from rmdsl.envs.goal_env import GoalReachEnv

    env = GoalReachEnv(SKILL_DOMAINS["point1d"], 0.15, 1000.0, 50, progress_reward=100.0)
    obs, _ = env.reset(seed=0, options={"goal": np.array([1.6]), "position": np.array([1.0])})
    position = 1.0
    for action, want_done in ((0.4, False), (-1.0, False), (1.0, False), (1.0, False), (1.0, True)):
        obs, reward, terminated, truncated, info = env.step(np.array([action], dtype=np.float32))
        moved = position + STEP * action
        reached = abs(moved - 1.6) <= 0.15
        want = -0.1 * action**2 + 1000.0 * reached + 100.0 * (abs(position - 1.6) - abs(moved - 1.6))
        assert reward == pytest.approx(want, abs=1e-4) and terminated == want_done == reached
        # HER recomputes it from the stored info, for the goal the episode had and for another
        assert env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == pytest.approx(reward, abs=1e-4)
        other = np.array([-3.0])
        assert env.compute_reward(obs["achieved_goal"][None], other[None], [info])[0] == pytest.approx(
            -0.1 * action**2 + 100.0 * (abs(position + 3.0) - abs(moved + 3.0)), abs=1e-4)
        position = moved


def test_chained_goals_carry_the_robot_over_to_the_next_goal():
    """After a reached goal the next reset keeps the position and draws a new goal; failures, seeds, positions start fresh."""
    from rmdsl.envs.goal_env import GoalReachEnv

    env = GoalReachEnv(SKILL_DOMAINS["point1d"], 0.15, 1000.0, 8, progress_reward=100.0, chain_goals=3)
    obs, _ = env.reset(seed=0, options={"goal": np.array([1.25]), "position": np.array([1.0])})
    right = np.array([1.0], dtype=np.float32)

    def run(obs):
        for _ in range(8):
            obs, _, terminated, truncated, info = env.step(right)
            if terminated or truncated:
                return obs, terminated, truncated, info
        raise AssertionError("an episode outlived its time limit of 8 steps")

    where = []
    for k in range(3):  # three goals, one physical episode
        obs, terminated, truncated, info = run(obs)
        assert terminated and info["is_success"] and not truncated
        where.append(float(obs["achieved_goal"][0]))
        obs, reset_info = env.reset(options={"goal": obs["achieved_goal"] + 0.25})
        if k < 2:
            assert reset_info == {"chained_goal": k + 1}
            assert obs["achieved_goal"][0] == pytest.approx(where[-1])  # carried over, not placed anew
    assert "chained_goal" not in reset_info  # the fourth goal starts fresh (chain_goals = 3)
    # A goal not reached within its own limit (8 steps, though the chain's limit is 24) ends the chain.
    obs, _ = env.reset(seed=1, options={"goal": np.array([-1.5]), "position": np.array([1.0])})
    obs, terminated, truncated, _ = run(obs)
    assert truncated and not terminated
    assert "chained_goal" not in env.reset(options={"goal": np.array([0.0])})[1]
    # A seeded reset is fresh even after a reached goal.
    obs, _ = env.reset(seed=2, options={"goal": np.array([1.25]), "position": np.array([1.0])})
    run(obs)
    obs, reset_info = env.reset(seed=3, options={"position": np.array([0.0])})
    assert "chained_goal" not in reset_info and obs["achieved_goal"][0] == pytest.approx(0.0)
    with pytest.raises(ValueError):
        GoalReachEnv(SKILL_DOMAINS["point1d"], 0.15, 1000.0, 8, chain_goals=0)


def test_an_ant_skill_ends_its_episodes_on_a_fall_and_composes_tasks_either_way():
    from rmdsl.learners.composed import check_domain
    from rmdsl.learners.skills import make_goal_env

    config = make_skill_config({"skill": "ant", "fall_reward": -1000.0})
    assert config.end_on_fall  # the Ant domain's default
    env = make_goal_env(config)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for t in range(500):  # random actions turn the ant over within ~100 steps (examples/tasks/ant_task1_upright.rm)
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, size=8).astype(np.float32))
        if terminated or truncated:
            break
    assert terminated and info["env_terminated"] and not info["is_success"], (t, info)
    # The fall is priced (fall_reward): the step's reward without the price, less 1000.
    assert reward == pytest.approx(env.reward_of(obs["achieved_goal"], obs["desired_goal"], info["reward_ctrl"],
                                                 info["previous_achieved_goal"]) - 1000.0)
    env.close()
    standing = make_goal_env(make_skill_config({"skill": "ant", "end_on_fall": False}))
    assert standing.env.spec.kwargs["terminate_when_unhealthy"] is False
    standing.close()
    # Tasks with the fall on (the upright examples) or off (the shipped ones) compose from the same skill.
    domain = SKILL_DOMAINS["ant"]
    for path in ("examples/tasks/ant_task1_upright.rm", "tasks/ant/task1.rm"):
        check_domain(parse_and_compile(open(path).read(), path), None, domain, path)
    with pytest.raises(RmdslError, match="cannot fall"):
        make_skill_config({"skill": "half_cheetah", "end_on_fall": True})
    with pytest.raises(RmdslError, match="only end_on_fall"):
        make_skill_config({"skill": "ant", "end_on_fall": False, "fall_reward": -10.0})  # never paid
    with pytest.raises(RmdslError, match="fall_reward"):
        make_skill_config({"skill": "ant", "fall_reward": 5.0})  # a price, not a prize


def test_a_fall_is_priced_on_real_and_relabelled_steps_unless_the_goal_is_reached():
    from rmdsl.envs.goal_env import GoalReachEnv

    env = GoalReachEnv(SKILL_DOMAINS["point2d"], 0.2, 1000.0, 50, progress_reward=100.0, fall_reward=-700.0)
    achieved = np.array([[0.0, 0.0], [1.0, 1.0], [0.0, 0.0], [1.0, 1.0]])
    goal = np.array([[1.0, 1.0], [1.0, 1.0], [1.0, 1.0], [1.0, 1.0]])
    before = np.array([[0.0, 0.5], [1.0, 0.5], [0.0, 0.5], [1.0, 0.5]])
    ctrl = np.array([-0.5, -0.5, -0.5, -0.5])
    ended = np.array([True, True, False, False])
    def by_hand(i):  # the module docstring's formula, term by term
        closed = np.linalg.norm(before[i] - goal[i]) - np.linalg.norm(achieved[i] - goal[i])
        reached = np.linalg.norm(achieved[i] - goal[i]) <= 0.2
        return ctrl[i] + 1000.0 * reached + 100.0 * closed - 700.0 * (ended[i] and not reached)
    assert env.reward_of(achieved, goal, ctrl, before, ended) == pytest.approx([by_hand(i) for i in range(4)])
    infos = [{"reward_ctrl": c, "previous_achieved_goal": b, "env_terminated": e} for c, b, e in zip(ctrl, before, ended)]
    assert env.compute_reward(achieved, goal, infos) == pytest.approx([by_hand(i) for i in range(4)])
    assert env.compute_reward(achieved[0], goal[0], infos[0]) == pytest.approx(by_hand(0))


def test_chained_goals_through_sb3_s_auto_reset():
    """In DummyVecEnv + Monitor, as training steps it: two goals carried on from where the last was reached, then fresh."""
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from rmdsl.envs.goal_env import GoalReachEnv

    venv = DummyVecEnv([lambda: Monitor(GoalReachEnv(SKILL_DOMAINS["point1d"], 0.15, 1000.0, 60, chain_goals=3))])
    venv.seed(0)
    obs = venv.reset()
    oracle = Oracle(0.15)
    carried = []
    while len(carried) < 9:
        obs, _, done, infos = venv.step(oracle.predict({k: v[0] for k, v in obs.items()})[None])
        if done[0]:
            assert infos[0]["is_success"]  # the oracle reaches every goal well within 60 steps
            carried.append(bool(np.allclose(obs["achieved_goal"][0], infos[0]["terminal_observation"]["achieved_goal"])))
    assert carried == [True, True, False] * 3
    assert len(venv.envs[0].get_episode_rewards()) == 9  # Monitor counts each goal as an episode
    venv.close()


def test_the_networks_see_the_goal_offset():
    import torch as th

    from rmdsl.learners.skills import GoalOffsetExtractor, make_goal_env
    from rmdsl.runs.skill_config import make_skill_config

    env = make_goal_env(make_skill_config({"skill": "point2d"}))
    extractor = GoalOffsetExtractor(env.observation_space)
    obs = {"observation": th.tensor([[1.0, 2.0, 0.5, 0.0]]), "achieved_goal": th.tensor([[1.0, 2.0]]),
           "desired_goal": th.tensor([[-1.0, 4.0]])}
    assert extractor(obs).tolist() == [[1.0, 2.0, 0.5, 0.0, -1.0, 4.0, -2.0, 2.0]]
    assert extractor.features_dim == 8


def test_a_run_stored_before_a_setting_existed_keeps_its_learner():
    from rmdsl.runs.skill_config import LEGACY, SkillConfig, make_skill_config

    old = {k: v for k, v in yaml_config(make_skill_config({"skill": "point1d"})).items() if k not in LEGACY}
    config = make_skill_config(LEGACY, old)
    assert (config.reward_scale, config.progress_reward, config.goal_offset, config.chain_goals, config.end_on_fall) == (
        1.0, 0.0, False, 1, False)
    assert make_skill_config(LEGACY, yaml_config(SkillConfig(skill="point1d"))) == SkillConfig(skill="point1d")


def test_a_domain_s_learner_defaults_lie_under_every_layer():
    from rmdsl.runs.skill_config import LEGACY, make_skill_config

    cheetah = make_skill_config({"skill": "half_cheetah"})
    assert (cheetah.net_arch, cheetah.batch_size, cheetah.gradient_steps, cheetah.chain_goals) == ([256, 256], 256, 1, 5)
    ant = make_skill_config({"skill": "ant"})
    assert (ant.net_arch, ant.batch_size, ant.gradient_steps, ant.chain_goals, ant.end_on_fall) == ([256, 256], 256, 1, 5, True)
    assert make_skill_config({"skill": "point1d"}).net_arch == [64, 64]  # the general defaults
    assert make_skill_config({"skill": "half_cheetah"}, {"batch_size": 64}).batch_size == 64  # --set wins
    # A run stored with the general defaults keeps them when it is resumed or loaded.
    stored = yaml_config(make_skill_config({"skill": "half_cheetah", "net_arch": [64, 64], "batch_size": 128,
                                            "gradient_steps": 2, "learning_rate": 1e-3, "learning_starts": 1000}))
    again = make_skill_config(LEGACY, stored, domain_defaults=False)
    assert (again.net_arch, again.batch_size, again.gradient_steps, again.learning_starts) == ([64, 64], 128, 2, 1000)
    # Even a stored config that lacked a key the domain sets keeps the general default when read as stored.
    stored.pop("net_arch")
    assert make_skill_config(LEGACY, stored, domain_defaults=False).net_arch == [64, 64]


def yaml_config(config) -> dict:
    import yaml

    return yaml.safe_load(config.to_yaml())


# -- learned skills: one short run per point-mass domain -------------------------------------------------------------


#: A budget that checks the mechanics only (files, resume, rmc solve): it learns nothing worth measuring.
TINY = {"learning_starts": 200, "gradient_steps": 1, "eval_every": 400, "eval_episodes": 2, "checkpoint_every": 400}


def _skill_run(tmp_path_factory, domain: str, steps: int, settings: dict = TINY):
    out = tmp_path_factory.mktemp(f"skills-{domain}") / "run"
    args = ["skills", domain, "--steps", str(steps), "--out", str(out), "--no-progress"]
    for key, value in settings.items():
        args += ["--set", f"{key}={value}"]
    assert main(args) == 0
    return out


@pytest.fixture(scope="module")
def skill1d(tmp_path_factory):
    return _skill_run(tmp_path_factory, "point1d", 500)


@pytest.fixture(scope="module")
def skill2d(tmp_path_factory):
    return _skill_run(tmp_path_factory, "point2d", 500)


@pytest.mark.parametrize("which", ["skill1d", "skill2d"])
def test_a_skill_run_is_an_ordinary_run_directory(request, which):
    from rmdsl.runs.run_dir import RunDir, read_progress

    run = request.getfixturevalue(which)
    for name in ("config.yaml", "episodes.csv", "eval.csv", "final_model.zip", "versions.yaml"):
        assert (run / name).is_file(), name
    assert read_progress(RunDir(run)).steps == 500
    rows = RunDir(run).read_rows("eval.csv")
    assert [int(r["step"]) for r in rows] == [400]


def test_a_skill_learner_updates_with_fused_adam_and_keeps_it_when_loaded(skill1d):
    from rmdsl.learners.skills import load_skill

    model = load_skill(skill1d).model
    for optimizer in (model.actor.optimizer, model.critic.optimizer):
        assert optimizer.defaults["fused"] is True
        assert optimizer.state  # the loaded optimizer state is the trained one


def test_a_skill_run_resumes_longer(skill1d, tmp_path, capsys):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(skill1d, copy)
    assert main(["skills", "--resume", str(copy), "--steps", "800", "--no-progress"]) == 0
    assert "resuming from checkpoint step-000000500" in capsys.readouterr().err
    from rmdsl.runs.run_dir import RunDir

    assert [int(r["step"]) for r in RunDir(copy).read_rows("eval.csv")] == [400, 800]
    assert main(["skills", "--resume", str(copy), "--seed", "3"]) == 2


def test_a_resumed_skill_run_loads_its_model_onto_the_configured_device(skill1d, tmp_path, monkeypatch):
    # SB3's load defaults to device "auto" (a GPU where there is one), so a
    # run configured for the CPU must say so when its checkpoint is loaded.
    import shutil

    from stable_baselines3 import SAC

    copy = tmp_path / "copy"
    shutil.copytree(skill1d, copy)
    devices = []
    load = SAC.load.__func__

    def spying_load(cls, path, *args, **kwargs):
        devices.append(kwargs.get("device"))
        return load(cls, path, *args, **kwargs)

    monkeypatch.setattr(SAC, "load", classmethod(spying_load))
    assert main(["skills", "--resume", str(copy), "--steps", "600", "--no-progress"]) == 0
    assert devices == ["cpu"]


def test_rmc_eval_and_train_on_a_skill_run_point_to_rmc_solve(skill1d, capsys):
    assert main(["eval", str(skill1d), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "is a skill run (rmc skills point1d)" in err and f"rmc solve TASK --skills {skill1d}" in err
    assert "unknown config key" not in err and "Traceback" not in err
    assert main(["train", "--resume", str(skill1d)]) == 2
    assert "rmc solve TASK --skills" in capsys.readouterr().err


@pytest.mark.parametrize("which, task", [("skill1d", "rmdsl/Point1D-Task4-v0"), ("skill2d", "rmdsl/Point2D-Task1-v0")])
def test_rmc_solve_runs_a_task_with_a_learned_skill(request, capsys, which, task):
    run = request.getfixturevalue(which)
    assert main(["solve", task, "--skills", str(run), "--episodes", "2"]) == 0
    out = capsys.readouterr().out
    assert f"task {task}: zero-shot with the" in out and "solved:" in out
    # The other domain's task is refused, naming both environments.
    other = "rmdsl/Point2D-Task1-v0" if which == "skill1d" else "rmdsl/Point1D-Task1-v0"
    assert main(["solve", other, "--skills", str(run)]) == 2
    assert "the skill was trained on" in capsys.readouterr().err


NEW_TASK_2D = """
task square "The corners of a square no shipped task visits, in turn."
env "rmdsl/PointMass2D-v0" {
    exclude_current_positions_from_observation = false,
    terminate_when_unhealthy = false
}
max_steps 500
point NE = (3, 3)
point NW = (-3, 3)
point SW = (-3, -3)
point SE = (3, -3)
prop at_ne = near(NE, 0.6)
prop at_nw = near(NW, 0.6)
prop at_sw = near(SW, 0.6)
prop at_se = near(SE, 0.6)
spec at_ne then at_nw then at_sw then at_se
reward complete 1000
reward step reward_ctrl
"""


@pytest.mark.slow
@pytest.mark.parametrize("domain, steps, new_task", [
    ("point1d", 2500, NEW_TASK),
    ("point2d", 6000, NEW_TASK_2D),
])
def test_a_learned_skill_solves_every_toy_task_zero_shot(tmp_path_factory, domain, steps, new_task):
    """The default settings at the budgets README reports (minutes on a loaded core: hence slow)."""
    from rmdsl.learners.skills import load_skill

    run = _skill_run(tmp_path_factory, domain, steps, {"eval_every": 0})
    skill = load_skill(run)
    tasks = [t for t in TOY if _domain(t).name == domain]
    if new_task is not None:
        written = tmp_path_factory.mktemp("new") / "new.rm"
        written.write_text(new_task)
        tasks.append(str(written))
    for task in tasks:
        report = solve(task, skill, skill.domain, 5, 0)
        assert _solved(report, 5), (task, report)
    assert MARGIN_FACTOR * skill.tolerance > skill.tolerance


def test_learning_before_a_finished_episode_is_refused(tmp_path, capsys):
    """SB3's HER buffer cannot sample before an episode ends: a clean error, not its RuntimeError."""
    with pytest.raises(RmdslError, match="learning_starts = 32 is shorter than one skill episode"):
        make_skill_config({"skill": "point1d", "learning_starts": 32})
    assert make_skill_config({"skill": "point1d", "learning_starts": 32, "max_episode_steps": 32}).learning_starts == 32
    assert main(["skills", "point1d", "--steps", "64", "--set", "learning_starts=32", "--out", str(tmp_path / "s")]) == 2
    assert "max_episode_steps = 200" in capsys.readouterr().err and not (tmp_path / "s").exists()


def test_rmc_solve_picks_the_offscreen_renderer_before_any_episode(tmp_path, monkeypatch, capsys):
    """As rmc eval does: a video of a MuJoCo task needs MUJOCO_GL chosen before MuJoCo is imported."""
    from rmdsl.envs import offscreen

    calls = []

    def no_renderer():
        calls.append("chosen")
        raise RmdslError("cannot start offscreen rendering (stand-in)")

    monkeypatch.setattr(offscreen, "choose_gl_backend", no_renderer)
    code = main(["solve", "tasks/half_cheetah/task5.rm", "--skills", str(tmp_path / "no-such-run"),
                 "--video", str(tmp_path / "ep.mp4")])
    err = capsys.readouterr().err
    # The renderer was chosen first: the missing skill run was never looked at.
    assert code == 2 and calls == ["chosen"] and "offscreen rendering (stand-in)" in err and "no-such-run" not in err
