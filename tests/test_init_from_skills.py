"""Seeding a CRM run from skills (issue 21 item 3): ``rmc train TASK --init-from-skills RUN``.

The seeding is checked with a scripted skill ("straight to the goal", as in
``tests/test_skills.py``): the replay buffer against the demonstration
replayed independently and expanded by hand from the machine's definition;
the seeded run's evaluation at its first step against an unseeded one's;
``--resume`` against a second seeding; bad inputs through the CLI, with a
real (tiny) skill run for the CLI's own path; the cloning kept up while a
run fine-tunes (``init_bc_keep_steps``) against plain fine-tuning, by the
actor's error on the demonstrations, and its schedule against its
definition. A slow test fine-tunes a seeded run and checks the task stays
solved.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from stable_baselines3.common.save_util import load_from_pkl

from rmdsl.cli import main
from rmdsl.compiler.skill_domains import SKILL_DOMAINS
from rmdsl.learners import make_config, train
from rmdsl.learners.composed import ComposedPolicy
from rmdsl.learners.demo_cloning import BC_LEARNING_RATE, DEMONSTRATIONS, KeepCloning, read_demonstrations, \
    write_demonstrations
from rmdsl.learners.factory import build, build_env
from rmdsl.learners.resolved_run import ResolvedRun
from rmdsl.learners.skill_init import DEMO_SEED_OFFSET, SEEDED
from rmdsl.learners.training import evaluate
from rmdsl.report.runs import read_run
from rmdsl.runs.run_dir import RunDir
from rmdsl.runs.solved import is_solved

TASK = "rmdsl/Point1D-Task3-v0"  # a terminating task: A, then B, then C (solved: 4 of 5 successes)
STEP = 0.25  # the toy point mass's full-speed step (registration.POINT_MASS_KWARGS)
#: Small and quick; the seeding's own defaults otherwise.
FAST = {"task": TASK, "net_arch": [64, 64], "max_episode_steps": 200, "eval_every": 1, "eval_episodes": 5,
        "checkpoint_every": 0, "progress": False}
#: The seeding's settings for FAST runs (the skill run named is a placeholder: the tests hand train() the Oracle).
SEED = {"init_from_skills": "oracle", "init_episodes": 3, "init_bc_steps": 1000, "init_critic_steps": 20}


class Oracle:
    """A perfect point1d skill: the velocity command straight at the goal (with the domain a seed skill carries)."""

    domain = SKILL_DOMAINS["point1d"]
    tolerance = domain.tolerance

    def predict(self, obs, deterministic=True):
        return np.clip((obs["desired_goal"] - obs["achieved_goal"]) / STEP, -1, 1).astype(np.float32)


def _seeded(tmp_path, name="seeded", **settings):
    out = tmp_path / name
    config = make_config(FAST, SEED, {"total_steps": 1}, settings)
    result = train(config, out, skill=Oracle())
    return out, result


def _solved(row: dict, episodes: int = 5) -> bool:
    return is_solved(float(row["min_completions"]), float(row["successes"]), False, episodes)


def _demonstration(config):
    """The demonstration episodes replayed in a fresh environment: per step (obs, action, next obs, info)."""
    run = ResolvedRun.resolve(config)
    env = run.make_env()
    policy = ComposedPolicy(Oracle(), run.task, Oracle.domain)
    steps = []
    for k in range(config.init_episodes):
        obs, _ = env.reset(seed=config.seed + DEMO_SEED_OFFSET + k)
        done, start = False, True
        while not done:
            action, _ = policy.predict(obs, episode_start=np.array([start]))
            start = False
            nxt, _, terminated, truncated, info = env.step(action)
            steps.append((obs, action, nxt, info))
            obs, done = nxt, terminated or truncated
    env.close()
    return run.task, env.action_space, steps


def test_the_buffer_holds_the_demonstration_expanded_over_every_machine_state(tmp_path):
    out, result = _seeded(tmp_path)
    config = make_config(RunDir(out).read_config())
    task, space, steps = _demonstration(config)
    m = task.machine
    # The demonstration steps are the run's first steps, counted everywhere.
    record = json.loads((out / SEEDED).read_text())
    assert result.steps == record["steps"] == len(steps) and result.episodes == config.init_episodes
    assert record["successes"] == config.init_episodes  # the scripted skill completes the task each time
    rows = RunDir(out).read_rows("episodes.csv")
    assert [int(r["episode"]) for r in rows] == [1, 2, 3]
    assert sum(int(r["length"]) for r in rows) == len(steps) == int(rows[-1]["step"])
    ckpt = out / "checkpoints" / f"step-{len(steps):09d}"
    buf = load_from_pkl(ckpt / "replay_buffer.pkl")
    assert buf.pos == len(steps) and not buf.full
    d = buf.env_dim
    live = [u for u in m.states if u not in m.terminal]
    for t, (obs, action, nxt, info) in enumerate(steps):
        terms = dict(zip(m.reward_terms, info["rm_terms"]))
        scaled = 2.0 * (action - space.low) / (space.high - space.low) - 1.0
        for u in live:
            s = buf._expand(np.array([t]), np.array([0]), np.array([u]))
            # Straight from the machine's definition (its guards read on the step's labels), not its tables.
            u2, r = m.step(u, info["rm_labels"], terms)
            done = u2 in m.terminal or info["rm_env_terminated"]
            o, no = s.observations.numpy()[0], s.next_observations.numpy()[0]
            np.testing.assert_allclose(o[:d], obs[:d], rtol=1e-6)
            np.testing.assert_allclose(no[:d], nxt[:d], rtol=1e-6)
            assert np.argmax(o[d:]) == u and o[d:].sum() == 1
            assert np.argmax(no[d:]) == u2 and no[d:].sum() == 1
            np.testing.assert_allclose(s.actions.numpy()[0], scaled, rtol=1e-5, atol=1e-6)
            assert s.rewards.item() == pytest.approx(r, rel=1e-5, abs=1e-4)
            assert bool(s.dones.item()) == done


@pytest.mark.parametrize("algo", ["sac", "td3", "ddpg", "tqc"])
def test_the_seeded_policy_solves_the_task_at_its_first_step_and_an_unseeded_one_does_not(tmp_path, algo):
    out, _ = _seeded(tmp_path, algo=algo)
    rows = RunDir(out).read_rows("eval.csv")
    record = json.loads((out / SEEDED).read_text())
    assert len(rows) == 1 and int(rows[0]["step"]) == record["steps"]
    assert _solved(rows[0]), rows[0]
    assert record["evaluation"]["successes"] == int(rows[0]["successes"])
    # The same run unseeded, built and evaluated at step 0 as a run's evaluation is.
    plain = ResolvedRun.resolve(make_config(FAST, {"total_steps": 1, "algo": algo}))
    setup = build(plain)
    env = build_env(plain, shaped=False)
    report = evaluate(setup.model, env, 5, seed=plain.config.seed + 10_000)
    assert not _solved(report), report


def test_with_stop_when_solved_a_run_the_seeding_solved_ends_after_the_seeding(tmp_path):
    out, result = _seeded(tmp_path, total_steps=5000, stop_when_solved=True)
    record = json.loads((out / SEEDED).read_text())
    (row,) = RunDir(out).read_rows("eval.csv")
    assert _solved(row) and result.solved_at == result.steps == record["steps"] < 5000
    assert (out / "final_model.zip").is_file() and RunDir(out).latest_checkpoint().name == f"step-{result.steps:09d}"


def test_resume_does_not_seed_again(tmp_path, capsys):
    out, _ = _seeded(tmp_path)
    capsys.readouterr()
    before = (out / SEEDED).read_text()
    rows = RunDir(out).read_rows("episodes.csv")
    # The skill run it names ("oracle") does not exist: a resume must not need it.
    assert main(["train", "--resume", str(out), "--steps", str(int(rows[-1]["step"]) + 60), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "seeded from skills" not in err and "resuming from checkpoint" in err
    assert (out / SEEDED).read_text() == before
    after = RunDir(out).read_rows("episodes.csv")
    assert after[: len(rows)] == rows and all(int(r["step"]) > int(rows[-1]["step"]) for r in after[len(rows):])
    assert main(["train", "--resume", str(out), "--init-from-skills", "oracle"]) == 2
    assert "--init-from-skills cannot change them" in capsys.readouterr().err


def test_a_run_whose_seeding_did_not_finish_is_not_resumed(tmp_path, capsys):
    out, _ = _seeded(tmp_path)
    (out / SEEDED).unlink()  # as a kill during seeding leaves it (its checkpoint may or may not exist)
    assert main(["train", "--resume", str(out), "--steps", "5000", "--no-progress"]) == 2
    assert "its seeding did not finish" in capsys.readouterr().err


@pytest.fixture(scope="module")
def tiny_skill(tmp_path_factory):
    """A real skill run, trained too briefly to be any good: for the CLI's path (loading, checks)."""
    out = tmp_path_factory.mktemp("skill") / "skill1d"
    assert main(["skills", "point1d", "--steps", "64", "--out", str(out), "--no-progress",
                 "--set", "eval_every=0", "--set", "checkpoint_every=0"]) == 0  # no update before 1000 steps
    return out


def test_rmc_train_seeds_from_a_skill_run(tiny_skill, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", TASK, "--init-from-skills", str(tiny_skill), "--steps", "1", "--out", str(out),
                 "--no-progress", "--set", "init_episodes=1", "--set", "init_bc_steps=10",
                 "--set", "max_episode_steps=40", "--set", "net_arch=[16]", "--set", "init_critic_steps=5"]) == 0
    err = capsys.readouterr().err
    assert f"seeded from skills {tiny_skill}: 1 episodes (40 steps" in err
    assert "the demonstrations took 40 steps, the run's whole budget (1): it ends after them" in err
    assert make_config(RunDir(out).read_config()).init_from_skills == str(tiny_skill)
    # A report tells it apart from the same learner trained from scratch.
    assert read_run(out).method == "sac-crm-seeded"
    assert json.loads((out / SEEDED).read_text())["steps"] == 40


@pytest.mark.parametrize("args, needle", [
    (["--init-from-skills", "{missing}"], "init_from_skills: {missing} is not a run directory"),
    (["--init-from-skills", "{task_run}"], "is a task's run, not a skill run"),
    (["--init-from-skills", "{skill}", "--env-id", "rmdsl/PointMass2D-v0"],
     "runs on rmdsl/PointMass2D-v0; the skill was trained on rmdsl/PointMass1D-v0"),
    (["--init-from-skills", "{skill}", "--method", "hrm"],
     "init_from_skills seeds method crm with sac, td3, ddpg, tqc on backend sb3, not --method hrm"),
    (["--init-from-skills", "{skill}", "--algo", "ppo"], "not --algo ppo"),
    (["--init-from-skills", "{skill}", "--algo", "crossq"], "not --algo crossq"),
    (["--init-from-skills", "{skill}", "--backend", "sbx"], "not backend sbx"),
    (["--set", "init_episodes=3"], "init_episodes applies only with init_from_skills"),
    (["--set", "init_bc_keep_steps=3"], "init_bc_keep_steps applies only with init_from_skills"),
])
def test_bad_inputs_exit_2_with_a_message_and_leave_no_run(tiny_skill, tmp_path, capsys, args, needle):
    task_run = tmp_path / "task-run"
    task_run.mkdir()
    (task_run / "config.yaml").write_text(make_config({"task": TASK}).to_yaml())
    names = {"missing": str(tmp_path / "missing"), "task_run": str(task_run), "skill": str(tiny_skill)}
    out = tmp_path / "out"
    code = main(["train", TASK, "--steps", "100", "--out", str(out), "--no-progress",
                 *[a.format(**names) for a in args]])
    err = capsys.readouterr().err
    assert code == 2 and needle.format(**names) in err and "Traceback" not in err, err
    assert not out.exists()


def test_a_task_of_another_domain_is_refused(tiny_skill, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["train", "rmdsl/Point2D-Task1-v0", "--init-from-skills", str(tiny_skill), "--out", str(out)]) == 2
    assert "the skill was trained on rmdsl/PointMass1D-v0" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.slow
def test_a_seeded_run_keeps_the_task_solved_while_it_fine_tunes(tmp_path):
    """The toy settings of tests/test_learning.py on task 1 (repeating): solved at every evaluation.

    The seeding's defaults (10 episodes, 2000 cloning and 2000 critic steps),
    1500 steps of SAC-CRM after the 2000 demonstration steps; measured with a
    learned skill in benchmarks/init_from_skills.py (README).
    """
    out = tmp_path / "run"
    config = make_config({"task": "rmdsl/Point1D-Task1-v0", "algo": "sac", "net_arch": [64, 64], "learning_rate": 1e-3,
                          "tau": 0.02, "learning_starts": 500, "max_episode_steps": 200, "checkpoint_every": 0,
                          "eval_every": 500, "eval_episodes": 3, "progress": False, "total_steps": 3500,
                          "init_from_skills": "oracle"})
    result = train(config, out, skill=Oracle())
    assert result.steps == 3500
    rows = RunDir(out).read_rows("eval.csv")
    assert [int(r["step"]) for r in rows] == [2000, 2500, 3000, 3500]
    for row in rows:
        assert int(row["min_completions"]) >= 3, rows  # the solved criterion of a repeating task


def _actor_error(out) -> float:
    """The mean squared error of a run's final actor (deterministic) on the demonstrations it keeps."""
    import torch as th
    from stable_baselines3 import SAC

    observations, actions = read_demonstrations(out)
    model = SAC.load(out / "final_model.zip")
    with th.no_grad():
        got = model.actor(th.as_tensor(observations), deterministic=True).numpy()
    return float(((got - actions) ** 2).mean())


def test_kept_cloning_holds_the_actor_on_the_demonstrations_where_plain_fine_tuning_unlearns_them(tmp_path):
    # ~1000 SAC updates after a seeding of 177 steps, at a large step size, with no critic pre-training:
    # the updates of an actor against untrained critics pull it off the clone (measured: MSE 1.1).
    fine_tune = {"total_steps": 1200, "learning_starts": 0, "learning_rate": 1e-3, "eval_every": 0,
                 "init_critic_steps": 0}
    kept, _ = _seeded(tmp_path, "kept", **fine_tune, init_bc_keep_steps=100_000)
    plain, _ = _seeded(tmp_path, "plain", **fine_tune)
    assert not (plain / DEMONSTRATIONS).exists()  # kept only when they are cloned on later
    # The plain run's actor, judged on the demonstrations of the kept run (the same episodes: same seeds).
    (plain / DEMONSTRATIONS).write_bytes((kept / DEMONSTRATIONS).read_bytes())
    assert _actor_error(kept) < 1e-3 < 0.1 < _actor_error(plain)


class _Counting:
    """A cloner stand-in: counts the steps asked of it and the step sizes."""

    obs = np.zeros((7, 1))

    def __init__(self):
        self.sizes = []

    def step(self, draws, lr):
        self.sizes.append(lr)
        return 0.0


class _Learner:
    num_timesteps = 0
    learning_starts = 10


def test_kept_cloning_takes_a_step_per_gradient_step_with_a_step_size_fading_to_zero_over_its_window():
    cloner = _Counting()
    keep = KeepCloning(cloner, start=100, window=50, gradient_steps=2)
    keep.model = _Learner()
    assert keep.step_size(100) == BC_LEARNING_RATE and keep.step_size(125) == BC_LEARNING_RATE / 2
    assert keep.step_size(150) == keep.step_size(10**6) == 0.0
    for step in range(100, 160):
        keep.model.num_timesteps = step
        keep._on_rollout_end()
    assert len(cloner.sizes) == 2 * 50 == keep.steps_taken  # steps 100..149
    assert cloner.sizes[::2] == [BC_LEARNING_RATE * (1 - k / 50) for k in range(50)]
    # Before learning starts, no update follows, so no cloning step either.
    early = KeepCloning(_Counting(), start=0, window=50, gradient_steps=1)
    early.model = _Learner()
    early.model.num_timesteps = 10
    early._on_rollout_end()
    assert early.cloner.sizes == []


def test_a_resumed_run_keeps_cloning_from_the_demonstrations_it_kept(tmp_path, capsys):
    out, _ = _seeded(tmp_path, init_bc_keep_steps=100_000, learning_starts=0)
    steps = json.loads((out / SEEDED).read_text())["steps"]
    assert main(["train", "--resume", str(out), "--steps", str(steps + 50), "--no-progress"]) == 0
    capsys.readouterr()
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    kept = (out / DEMONSTRATIONS).read_bytes()
    for damage, needle in [(lambda p: p.unlink(), "cannot read the run's demonstrations"),
                           (lambda p: p.write_bytes(b"PK\x03\x04garbage"), "cannot read the run's demonstrations"),
                           (lambda p: write_demonstrations(out, np.zeros((4, 3)), np.zeros((4, 1))),
                            "demonstrations of 3-wide observations")]:
        damage(out / DEMONSTRATIONS)
        assert main(["train", "--resume", str(out), "--steps", str(steps + 100), "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert f"{out / DEMONSTRATIONS}: {needle}" in err and "Traceback" not in err, err
        # Refused before anything changed: the finished run is still finished, at its old budget.
        now = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file() and p.name != DEMONSTRATIONS}
        assert now == {k: v for k, v in before.items() if k != DEMONSTRATIONS}
    (out / DEMONSTRATIONS).write_bytes(kept)
    assert main(["train", "--resume", str(out), "--steps", str(steps + 100), "--no-progress"]) == 0


def test_a_run_resumed_after_its_cloning_window_does_not_need_the_demonstrations(tmp_path):
    out, _ = _seeded(tmp_path, init_bc_keep_steps=10, learning_starts=0)
    steps = json.loads((out / SEEDED).read_text())["steps"]
    assert main(["train", "--resume", str(out), "--steps", str(steps + 20), "--no-progress"]) == 0
    (out / DEMONSTRATIONS).unlink()
    assert main(["train", "--resume", str(out), "--steps", str(steps + 40), "--no-progress"]) == 0
