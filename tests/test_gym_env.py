"""The gymnasium front end: registration, gymnasium's checker, rendering, torchrl's GymEnv."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from torchrl.envs import GymEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

import torchrl_hrl  # noqa: F401  (registers the ids)
from torchrl_hrl.compression import RegionCompression
from torchrl_hrl.envs.kdt import Action, KeyDoorTreasureGymEnv, TaskEvent

REGISTERED = [
    ("torchrl_hrl/KeyDoorTreasure-8x8-v0", {}, 8),
    ("torchrl_hrl/KeyDoorTreasure-16x16-v0", {}, 16),
    ("torchrl_hrl/KeyDoorTreasure-v0", {"size": 11}, 11),
    ("torchrl_hrl/KeyDoorTreasure-v0", {"size": 7, "interaction": "explicit"}, 7),
]


@pytest.mark.parametrize(("env_id", "kwargs", "size"), REGISTERED)
def test_gymnasium_check_env_passes_without_warnings(env_id, kwargs, size):
    env = gym.make(env_id, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert env.unwrapped.config.size == size
    assert info["optimal_steps"] == int(env.unwrapped.dynamics.optimal_steps()[0]) > 0


def test_reset_seed_is_deterministic_and_unseeded_reset_keeps_the_layout():
    env = KeyDoorTreasureGymEnv(size=8)
    first, _ = env.reset(seed=3)
    layout = (int(env.dynamics.wall_col[0]), int(env.dynamics.door_row[0]))
    again, _ = env.reset(seed=3)
    assert all(np.array_equal(first[k], again[k]) for k in first)
    for _ in range(5):
        env.reset()
        assert (int(env.dynamics.wall_col[0]), int(env.dynamics.door_row[0])) == layout


def test_step_returns_gymnasium_types():
    env = KeyDoorTreasureGymEnv(size=8)
    env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(Action.EAST)
    assert env.observation_space.contains(obs)
    assert isinstance(reward, float) and isinstance(terminated, bool)
    assert isinstance(truncated, bool) and info["event"] in set(TaskEvent)


def test_render_modes():
    ascii_env = KeyDoorTreasureGymEnv(render_mode="ansi", size=8)
    ascii_env.reset(seed=0)
    picture = ascii_env.render()
    assert isinstance(picture, str) and len(picture.splitlines()) == 8
    assert picture.count("A") == 1 and picture.count("G") == 1 and picture.count("K") == 1
    rgb_env = KeyDoorTreasureGymEnv(render_mode="rgb_array", size=8)
    rgb_env.reset(seed=0)
    image = rgb_env.render()
    assert image.dtype == np.uint8 and image.shape == (8 * 16, 8 * 16, 3)
    silent = KeyDoorTreasureGymEnv(size=8)
    silent.reset(seed=0)
    assert silent.render() is None


def test_bad_arguments():
    with pytest.raises(ValueError, match="^render_mode must be one of"):
        KeyDoorTreasureGymEnv(render_mode="human")
    with pytest.raises(ValueError, match="^size must"):
        gym.make("torchrl_hrl/KeyDoorTreasure-v0", size=3)
    with pytest.raises(ValueError, match="^slip must"):
        gym.make("torchrl_hrl/KeyDoorTreasure-8x8-v0", slip=2.0)
    env = KeyDoorTreasureGymEnv(size=8)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="^action must be in"):
        env.step(Action.PICKUP)  # pickup does not exist in the contact mode


@pytest.mark.parametrize("compressed", [False, True])
def test_torchrl_gym_env_wrapper(compressed):
    env = GymEnv("torchrl_hrl/KeyDoorTreasure-8x8-v0", categorical_action_encoding=True)
    if compressed:
        env = TransformedEnv(env, RegionCompression(size=8, region_size=4))
    check_env_specs(env, seed=0)
    rollout = env.rollout(20)
    assert rollout["next", "position"].shape[-1] == 2
    if compressed:
        assert rollout["next", "region"].max() < 4
