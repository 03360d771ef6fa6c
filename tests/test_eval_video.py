"""``rmc eval --video`` and ``--trace``: captions, visit counts, the task drawn, the camera on the robot.

The point-mass tests run a scripted policy (right in ``u0``, left in ``u1``)
on Half-Cheetah task 1 and check the captions and the visit counts against
the task's definition replayed by hand from the positions the episode
reported: ``u0`` until ``x >= B``, then ``u1`` until ``x <= A``, which pays
1000 and goes back to ``u0``. The MuJoCo tests render a few frames of
Half-Cheetah: the robot's pixels (segmentation) stay near the frame's
centre wherever it is, and the marks' pixels appear where the points
project (OpenGL's perspective from the scene's camera).
"""

from __future__ import annotations

import re
import sys

import numpy as np
import pytest

from rmdsl.cli import main
from rmdsl.errors import RmdslError

TASK = "tasks/half_cheetah/task1.rm"
A, B = -2.0, 2.0

# MuJoCo reads MUJOCO_GL when first imported; choose before any test imports it.
GL_PROBLEM = None
if "mujoco" not in sys.modules:
    from rmdsl.envs.offscreen import choose_gl_backend

    try:
        choose_gl_backend()
    except RmdslError as exc:
        GL_PROBLEM = str(exc)


class Scripted:
    """A stand-in model: right while the machine is in ``u0``, left in ``u1`` (read from the one-hot)."""

    def __init__(self, speed: float = 1.0) -> None:
        self.speed = speed

    def predict(self, obs, episode_start=None, deterministic=True):
        u = int(np.argmax(obs[-2:]))
        return np.array([self.speed if u == 0 else -self.speed], dtype=np.float32), None


def _reference(xs: list[float]) -> tuple[list[int], list[float]]:
    """Machine states after each position and the step rewards' constant part, from the task's definition."""
    u, states, paid = 0, [], []
    for x in xs:
        pay = 0.0
        if u == 0 and x >= B:
            u = 1
        elif u == 1 and x <= A:
            u, pay = 0, 1000.0
        states.append(u)
        paid.append(pay)
    return states, paid


def _point_mass_env(steps: int, render: bool = False):
    from rmdsl.envs import make_env

    return make_env(TASK, env_id="rmdsl/PointMass1D-v0", max_episode_steps=steps,
                    render_mode="rgb_array" if render else None)


def test_trace_counts_match_the_definition_over_all_episodes():
    from rmdsl.learners.training import evaluate
    from rmdsl.learners.visits import VisitCounter

    env = _point_mass_env(150)
    counter = VisitCounter()
    report = evaluate(Scripted(), env, 3, seed=7, visits=counter)
    # Replay the same episodes (same seeds, the policy is deterministic) and count from the definition.
    states, edges, returns = {0: 0, 1: 0}, {}, []
    for k in range(3):
        obs, _ = env.reset(seed=7 + k)
        states[0] += 1
        xs, ctrl, done = [], [], False
        while not done:
            obs, _, term, trunc, info = env.step(Scripted().predict(obs)[0])
            xs.append(info["x_position"])
            ctrl.append(info["reward_ctrl"])
            done = term or trunc
        ref, paid = _reference(xs)
        prev = 0
        for v in ref:
            edges[(prev, v)] = edges.get((prev, v), 0) + 1
            if v != prev:
                states[v] += 1
            prev = v
        returns.append(sum(p if p else c for p, c in zip(paid, ctrl)))  # the cycle's edge pays 1000 alone
    visits = counter.visits()
    assert visits.episodes == 3
    assert visits.states == states
    assert visits.edges == edges
    assert sum(edges.values()) == 3 * 150
    assert edges[(1, 0)] >= 3  # the script completes cycles: the test exercises every arrow
    assert report["mean_return"] == pytest.approx(np.mean(returns))


def test_trace_diagram_shows_counts_and_widths():
    from rmdsl.render.dot import Visits, to_dot
    from rmdsl.compiler.shipped import resolve_task

    machine = resolve_task(TASK).machine
    dot = to_dot(machine, visits=Visits({0: 3, 1: 2}, {(0, 0): 100, (0, 1): 2, (1, 1): 10}, episodes=3))
    assert "visits in 3 episodes" in dot
    assert "\u00d7100" in dot and "\u00d72" in dot and "\u00d70" in dot  # the unvisited arrow u1 -> u0 says so
    lines = {line.split("[")[0].strip(): line for line in dot.splitlines() if "->" in line}
    assert 'penwidth=5.00' in lines["s0 -> s0"]  # the most used arrow
    assert "#bbbbbb" in lines["s1 -> s0"]  # never taken: grey
    assert "#bbbbbb" not in lines["s0 -> s1"]
    plain = to_dot(machine)
    assert "\u00d7" not in plain and "visits" not in plain


def test_captions_follow_the_episode(monkeypatch):
    from rmdsl.learners import video

    seen = []
    real = video.captioned

    def spy(frame, lines):
        out = real(frame, lines)
        seen.append(("".join(t for t, _ in lines[0]), [t for t, _ in lines[1]], "".join(t for t, _ in lines[2]), frame, out))
        return out

    monkeypatch.setattr(video, "captioned", spy)
    env = _point_mass_env(120, render=True)
    xs, ctrl = [], []
    orig_step = env.step

    def step(action):
        result = orig_step(action)
        xs.append(result[4]["x_position"])
        ctrl.append(result[4]["reward_ctrl"])
        return result

    env.step = step
    frames = video.record_frames(env, lambda obs, start: Scripted().predict(obs)[0], seed=3)
    assert len(frames) == 121  # the start and every step
    ref, paid = _reference(xs)
    total = 0.0
    for k, (head, held, money, frame, out) in enumerate(seen):
        u = 0 if k == 0 else ref[k - 1]
        assert head.startswith(f"step {k} ") and head.endswith(f"state u{u}")
        if k == 0:
            assert money == "reward start   return 0.00"
        else:
            x = xs[k - 1]
            truth = [p for p, holds in (("at_b", x >= B), ("at_a", x <= A)) if holds]
            assert held[1:] == (truth or ["none"])  # at most one holds: A < B
            reward = paid[k - 1] if paid[k - 1] else ctrl[k - 1]
            total += reward
            assert money == f"reward {reward:+.2f}   return {total:.2f}"
        # Frames are padded to 16-pixel blocks, the scene is kept above the panel, the panel has ink.
        h, w = frame.shape[:2]
        assert out.shape[0] % 16 == 0 and out.shape[1] % 16 == 0 and out.shape[0] > h
        assert np.array_equal(out[:h, :w], frame)
        assert (out[h:] < 128).any()
    assert sum(paid) >= 1000  # a cycle was completed: every kind of caption was checked


def test_point_mass_draws_the_task():
    from rmdsl.envs.task_view import proposition_colour, task_view

    env = _point_mass_env(10, render=True)
    env.reset(seed=0)
    frame = task_view(env, width=400).render()  # factor 1: the env's own 400x100
    row = frame[10]  # above the axis and the mass
    props = env.machine.propositions
    blue, orange = (np.asarray(proposition_colour(props.index(p))) for p in ("at_b", "at_a"))
    edge_b = np.flatnonzero((row == blue).all(axis=1))
    edge_a = np.flatnonzero((row == orange).all(axis=1))
    centre = np.flatnonzero((row == 180).all(axis=1))  # the grey axis through x = 0
    assert len(edge_b) and len(edge_a) and len(centre) == 1
    # A = -2 and B = 2 lie symmetrically about the origin; x >= B is tinted to the right of B only.
    assert abs((edge_b.mean() - centre[0]) + (edge_a.mean() - centre[0])) <= 1
    right, left, middle = row[-1].astype(int), row[0].astype(int), row[int(centre[0]) + 5].astype(int)
    assert (middle == 255).all()
    assert np.argmax(255 - right) == np.argmax(255 - blue) and np.argmax(255 - left) == np.argmax(255 - orange)


# -- MuJoCo -------------------------------------------------------------------


def _cheetah_view():
    if GL_PROBLEM:
        pytest.skip(GL_PROBLEM)
    from rmdsl.envs import make_env
    from rmdsl.envs.task_view import task_view

    env = make_env(TASK, render_mode="rgb_array")
    env.reset(seed=0)
    return env, task_view(env, width=320, height=192)


def _set_x(env, x: float) -> None:
    base = env.unwrapped
    qpos, qvel = base.data.qpos.copy(), base.data.qvel.copy()
    qpos[0] = x
    base.set_state(qpos, qvel)


def _project(view, point) -> tuple[float, float]:
    """``(column, row)`` of a world point: OpenGL's perspective with the scene's (averaged) camera."""
    import mujoco

    cam = mujoco.mjv_averageCamera(view.renderer.scene.camera[0], view.renderer.scene.camera[1])
    pos, fwd, up = (np.asarray(v, dtype=float) for v in (cam.pos, cam.forward, cam.up))
    v = np.asarray(point, dtype=float) - pos
    z = v @ fwd
    xn, yn = (v @ np.cross(fwd, up)) * cam.frustum_near / z, (v @ up) * cam.frustum_near / z
    h, w = view.renderer.height, view.renderer.width
    half = 0.5 * w / h * (cam.frustum_top - cam.frustum_bottom)
    col = (xn - (cam.frustum_center - half)) / (2 * half) * w
    row = (cam.frustum_top - yn) / (cam.frustum_top - cam.frustum_bottom) * h
    return col, row


def test_camera_follows_the_cheetah():
    import mujoco

    env, view = _cheetah_view()
    assert view.tracking
    base = env.unwrapped
    robot_geoms = np.flatnonzero(base.model.geom_bodyid > 0)
    view.renderer.enable_segmentation_rendering()
    try:
        for x in (-6.0, 0.0, 9.0):
            _set_x(env, x)
            for _ in range(3):  # a few steps: the tracking camera moves with the body
                env.step(np.zeros(6, dtype=np.float32))
            seg = view.render()
            robot = (seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM) & np.isin(seg[..., 0], robot_geoms)
            rows, cols = np.nonzero(robot)
            assert robot.sum() > 200, f"x={x}: the cheetah is not in the frame"
            assert abs(cols.mean() - 160) < 0.15 * 320 and abs(rows.mean() - 96) < 0.3 * 192, (x, cols.mean(), rows.mean())
            assert cols.min() > 0 and cols.max() < 319  # all of it: not cut off at the sides
    finally:
        view.renderer.disable_segmentation_rendering()
        view.close()


@pytest.mark.parametrize("task", ["hopper/task1.rm", "point_maze/task1.rm"])
def test_a_tall_robot_and_a_maze_of_rooms_are_framed_whole(task):
    """The Hopper stands 1.6 m tall (the camera backs off by its root's height); the maze's rooms are boxes, drawn."""
    import mujoco

    if GL_PROBLEM:
        pytest.skip(GL_PROBLEM)
    from rmdsl.envs import make_env
    from rmdsl.envs.task_view import task_view
    from tests.conftest import TASKS

    env = make_env(TASKS / task, render_mode="rgb_array")
    env.reset(seed=0)
    view = task_view(env, width=320, height=192)
    base = env.unwrapped
    view.renderer.enable_segmentation_rendering()
    try:
        seg = view.render()
    finally:
        view.renderer.disable_segmentation_rendering()
        view.close()
    if task.startswith("hopper"):
        robot = (seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM) & np.isin(seg[..., 0], np.flatnonzero(base.model.geom_bodyid > 0))
        rows, cols = np.nonzero(robot)
        assert robot.sum() > 50 and rows.min() > 0 and rows.max() < 191 and cols.min() > 0 and cols.max() < 319
    else:
        # Two rooms: for each a floor tile and four walls, drawn beside the maze's own geoms.
        boxes = [g for g in view._geoms if g[0] == mujoco.mjtGeom.mjGEOM_BOX]
        assert len(boxes) == 2 * 5
    env.close()


def test_marks_appear_where_the_points_project():
    from rmdsl.envs.task_view import MujocoView, TaskMarks

    env, view = _cheetah_view()
    bare = MujocoView(env.unwrapped, TaskMarks((), (), view.marks.dim, view.marks.scale), 320, 192)
    try:
        _set_x(env, 0.0)
        marked, plain = view.render().astype(int), bare.render().astype(int)
        differs = np.abs(marked - plain).sum(axis=2) > 30
        assert differs.any()
        s = env.unwrapped.model.stat.extent / 8
        for name, coords in view.marks.points:
            col, row = _project(view, (coords[0], 0.0, s))  # the ball on top of the point's pole
            assert 0 <= col < 320 and 0 <= row < 192, name
            r0, c0 = int(round(row)), int(round(col))
            window = differs[max(r0 - 2, 0): r0 + 3, max(c0 - 2, 0): c0 + 3]
            assert window.mean() > 0.5, (name, col, row)
        # Far from every mark (the sky above the cheetah) nothing was drawn.
        col, row = _project(view, (0.0, 0.0, 3.0 * s))
        assert not differs[int(row), int(col)]
    finally:
        bare.close()
        view.close()


# -- the command line ---------------------------------------------------------


@pytest.mark.parametrize(
    "target, message",
    [
        ("x.txt", "--trace {tmp}/x.txt: cannot tell the diagram format"),
        ("x", "(no suffix)"),
        ("no/such/x.dot", "no folder"),
        ("d.svg", "is a directory"),
    ],
)
def test_bad_trace_paths_exit_2(tmp_path, capsys, target, message):
    (tmp_path / "d.svg").mkdir()
    path = str(tmp_path / target)
    assert main(["eval", str(tmp_path / "nowhere"), "--trace", path]) == 2
    err = capsys.readouterr().err
    assert message.format(tmp=tmp_path) in err and "Traceback" not in err


def test_eval_writes_a_trace_and_a_video(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "rmdsl/Point1D-Task1-v0", "--steps", "200", "--out", str(out), "--no-progress",
                 "--set", "net_arch=[32, 32]", "--set", "learning_starts=100", "--set", "max_episode_steps=60",
                 "--set", "eval_episodes=1", "--set", "eval_every=0"]) == 0
    trace, video_path = tmp_path / "trace.dot", tmp_path / "ep.mp4"
    assert main(["eval", str(out), "--episodes", "2", "--trace", str(trace), "--video", str(video_path)]) == 0
    text = trace.read_text()
    assert "visits in 2 episodes" in text
    # Two episodes of 60 steps: the arrows' counts add up to 120 steps, the initial state was entered twice.
    edges = [int(n) for n in re.findall("\u00d7(\\d+)\\\\l", text)]
    states = [int(n) for n in re.findall("\u00d7(\\d+)</FONT>", text)]
    assert sum(edges) == 120 and states[0] >= 2, text
    assert b"ftyp" in video_path.read_bytes()[:64]
    assert "61 frames" in capsys.readouterr().err


def test_no_offscreen_backend_is_a_clear_error(monkeypatch):
    from rmdsl.envs import offscreen

    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delitem(sys.modules, "mujoco", raising=False)
    monkeypatch.setattr(offscreen.ctypes.util, "find_library", lambda name: "libEGL.so.1" if name == "EGL" else None)
    monkeypatch.setattr(offscreen, "_works", lambda backend: (False, "eglInitialize failed"))
    with pytest.raises(RmdslError) as info:
        offscreen.choose_gl_backend()
    text = str(info.value)
    assert "egl: eglInitialize failed" in text and "osmesa: libOSMesa not installed" in text
    assert "apt-get install libosmesa6" in text and "MUJOCO_GL" not in __import__("os").environ
