"""Tests for the point-mass toy domain."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from rmdsl.envs.point_mass import PointMassEnv


@pytest.mark.parametrize("dim", [1, 2])
@pytest.mark.parametrize("exclude", [False, True])
def test_gymnasium_env_checker(dim, exclude):
    env = PointMassEnv(
        dim=dim,
        reset_noise_scale=0.5,
        render_mode="rgb_array",
        exclude_current_positions_from_observation=exclude,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # Only reachable through gymnasium.make; direct instances have no spec.
        warnings.filterwarnings("ignore", message=".*not having a spec")
        gym_check_env(env)


@pytest.mark.parametrize("dim", [1, 2])
def test_sb3_env_checker(dim):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(PointMassEnv(dim=dim, reset_noise_scale=0.5), warn=True)


def test_spaces():
    env = PointMassEnv(dim=2, max_speed=2.0, bounds=5.0)
    assert env.action_space.shape == (2,)
    assert env.action_space.dtype == np.float32
    np.testing.assert_array_equal(env.action_space.low, [-1, -1])
    np.testing.assert_array_equal(env.observation_space.high, [5, 5, 2, 2])
    assert env.observation_space.dtype == np.float32
    vel_only = PointMassEnv(dim=2, max_speed=2.0, exclude_current_positions_from_observation=True)
    np.testing.assert_array_equal(vel_only.observation_space.high, [2, 2])


def test_scripted_trajectory_1d():
    env = PointMassEnv(dim=1, max_speed=2.0, dt=0.05, ctrl_cost_weight=0.1)
    obs, info = env.reset(seed=0)
    assert set(info) == {"x_position"}
    assert info["x_position"] == 0.0
    np.testing.assert_array_equal(obs, [0.0, 0.0])
    for k in range(1, 11):
        obs, reward, terminated, truncated, info = env.step(np.array([1.0], dtype=np.float32))
        assert not terminated and not truncated
        assert set(info) == {"x_position", "x_velocity", "reward_forward", "reward_ctrl"}
        assert all(type(v) is float for v in info.values())
        assert info["x_position"] == pytest.approx(k * 2.0 * 0.05)
        assert info["x_velocity"] == 2.0
        assert info["reward_forward"] == 2.0
        assert info["reward_ctrl"] == pytest.approx(-0.1)
        assert reward == pytest.approx(2.0 - 0.1)
        assert obs.dtype == np.float32
        np.testing.assert_allclose(obs, [k * 0.1, 2.0], rtol=1e-6)


def test_out_of_range_action_is_clipped():
    env = PointMassEnv(dim=2, max_speed=1.5, dt=0.1)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.array([7.0, -3.0], dtype=np.float32))
    assert info["x_position"] == pytest.approx(0.15)
    assert info["y_position"] == pytest.approx(-0.15)
    assert info["x_velocity"] == 1.5
    assert info["y_velocity"] == -1.5
    # Control cost uses the clipped action, not the raw one.
    assert info["reward_ctrl"] == pytest.approx(-0.1 * 2.0)
    assert reward == pytest.approx(1.5 - 0.2)


@pytest.mark.parametrize("bad", [np.zeros(2), np.zeros((1, 1)), np.float32(0.5), []])
def test_wrong_action_shape_raises(bad):
    env = PointMassEnv(dim=1)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(bad)


def test_non_finite_action_raises():
    env = PointMassEnv(dim=1)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan]))


def test_walls_stop_the_mass():
    env = PointMassEnv(dim=1, max_speed=1.0, dt=0.1, bounds=1.0)
    env.reset(seed=0, options={"position": [0.95]})
    obs, reward, _, _, info = env.step(np.ones(1))
    assert info["x_position"] == 1.0
    assert info["x_velocity"] == pytest.approx(0.5)
    assert env.observation_space.contains(obs)
    _, reward, _, _, info = env.step(np.ones(1))
    assert info["x_position"] == 1.0
    assert info["x_velocity"] == 0.0
    assert reward == pytest.approx(-0.1)


@pytest.mark.parametrize("dim", [1, 2])
def test_seeding_reproducible(dim):
    def rollout(seed):
        env = PointMassEnv(dim=dim, reset_noise_scale=1.0)
        env.action_space.seed(seed)
        obs, info = env.reset(seed=seed)
        traj = [(obs, info)]
        for _ in range(20):
            obs, reward, _, _, info = env.step(env.action_space.sample())
            traj.append((obs, reward, info))
        return traj

    a, b = rollout(123), rollout(123)
    assert len(a) == len(b)
    for step_a, step_b in zip(a, b):
        np.testing.assert_array_equal(step_a[0], step_b[0])
        assert step_a[1:] == step_b[1:]
    assert a[0][1]["x_position"] != 0.0
    assert rollout(124)[0][1] != a[0][1]


def test_reset_noise_within_scale():
    env = PointMassEnv(dim=2, reset_noise_scale=0.3)
    env.reset(seed=5)
    for _ in range(50):
        _, info = env.reset()
        assert abs(info["x_position"]) <= 0.3
        assert abs(info["y_position"]) <= 0.3


def test_reset_options_position():
    env = PointMassEnv(dim=2, reset_noise_scale=1.0)
    obs, info = env.reset(seed=0, options={"position": [3.0, -4.0]})
    assert info == {"x_position": 3.0, "y_position": -4.0, "distance_from_origin": 5.0}
    np.testing.assert_array_equal(obs, [3.0, -4.0, 0.0, 0.0])

    with pytest.raises(ValueError, match="length 2"):
        env.reset(options={"position": [1.0]})
    with pytest.raises(ValueError, match="within"):
        env.reset(options={"position": [100.0, 0.0]})
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"pos": [0.0, 0.0]})


def test_set_position():
    env = PointMassEnv(dim=1)
    env.reset(seed=0)
    assert env.set_position([2.5]) is None
    np.testing.assert_array_equal(env.position, [2.5])
    _, _, _, _, info = env.step(np.ones(1))
    assert info["x_position"] == pytest.approx(2.6)
    with pytest.raises(ValueError, match="length 1"):
        env.set_position([1.0, 2.0])


def test_2d_info_and_distance():
    env = PointMassEnv(dim=2, max_speed=1.0, dt=0.5)
    _, info = env.reset(seed=0)
    assert set(info) == {"x_position", "y_position", "distance_from_origin"}
    for _ in range(4):
        obs, _, _, _, info = env.step(np.array([0.75, 1.0], dtype=np.float32))
    assert set(info) == {
        "x_position",
        "y_position",
        "distance_from_origin",
        "x_velocity",
        "y_velocity",
        "reward_forward",
        "reward_ctrl",
    }
    assert all(type(v) is float for v in info.values())
    assert info["x_position"] == pytest.approx(1.5)
    assert info["y_position"] == pytest.approx(2.0)
    assert info["distance_from_origin"] == pytest.approx(2.5)
    assert info["x_velocity"] == 0.75
    assert info["y_velocity"] == 1.0
    assert info["reward_forward"] == 0.75
    assert info["reward_ctrl"] == pytest.approx(-0.1 * (0.75**2 + 1.0))
    np.testing.assert_allclose(obs, [1.5, 2.0, 0.75, 1.0])


def test_exclude_positions_observation():
    env = PointMassEnv(dim=2, exclude_current_positions_from_observation=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (2,)
    obs, _, _, _, info = env.step(np.array([0.5, -0.5]))
    np.testing.assert_allclose(obs, [0.5, -0.5])
    assert "x_position" in info and "y_position" in info


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"dim": 3}, "dim"),
        ({"dim": 0}, "dim"),
        ({"dim": 1.0}, "dim"),
        ({"max_speed": 0.0}, "max_speed"),
        ({"max_speed": -1.0}, "max_speed"),
        ({"dt": 0.0}, "dt"),
        ({"dt": math.inf}, "dt"),
        ({"bounds": -5.0}, "bounds"),
        ({"bounds": "big"}, "bounds"),
        ({"ctrl_cost_weight": -0.1}, "ctrl_cost_weight"),
        ({"reset_noise_scale": -1.0}, "reset_noise_scale"),
        ({"render_mode": "human"}, "render_mode"),
    ],
)
def test_bad_constructor_args(kwargs, name):
    with pytest.raises(ValueError, match=name):
        PointMassEnv(**kwargs)


@pytest.mark.parametrize("dim, shape", [(1, (100, 400, 3)), (2, (200, 200, 3))])
def test_render(dim, shape):
    env = PointMassEnv(dim=dim, render_mode="rgb_array", bounds=2.0)
    env.reset(seed=0)
    img0 = env.render()
    assert img0.shape == shape and img0.dtype == np.uint8
    env.set_position([1.5] * dim)
    img1 = env.render()
    assert not np.array_equal(img0, img1)
    # Drawing near the edge must not index out of the image.
    env.set_position([2.0] * dim)
    env.render()
    with pytest.warns(UserWarning, match="render_mode"):
        assert PointMassEnv(dim=dim).render() is None
