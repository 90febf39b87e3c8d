"""The gymnasium ids without an import, their time limit, and MiniGrid's observation wrapper
under gymnasium's env checkers (issue 27, item 6).

gymnasium 1.x reads no plugin entry points, so an id exists once its module is imported; an id
of the form ``torchrl_hrl:<id>`` makes ``gym.make`` import the package itself, in a fresh
process or a spawned worker.
"""

from __future__ import annotations

import subprocess
import sys
import warnings
from functools import partial

import gymnasium as gym
import pytest
from torchrl.envs import GymEnv, ParallelEnv

from torchrl_hrl.envs.kdt.gym import ENV_IDS

EIGHT = "torchrl_hrl/KeyDoorTreasure-8x8-v0"


def test_a_fresh_process_makes_an_id_without_importing_the_package():
    code = (
        "import sys, gymnasium as gym\n"
        f"env = gym.make('torchrl_hrl:{EIGHT}')\n"
        "assert 'torchrl_hrl' in sys.modules\n"
        "env.reset(seed=0)\n"
        "print(env.spec.max_episode_steps)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split()[-1] == "300"


@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_every_id_has_its_time_limit(env_id):
    env = gym.make(env_id)
    assert env.spec.max_episode_steps == env.unwrapped.config.max_steps == 300


@pytest.mark.slow  # two spawned workers: ~10-25 s; the fresh process above is the short check
def test_spawned_workers_make_the_module_form_of_an_id():
    """ParallelEnv's workers are spawned, fresh processes that never imported torchrl_hrl."""
    env = ParallelEnv(2, partial(GymEnv, f"torchrl_hrl:{EIGHT}"))
    try:
        rollout = env.rollout(3)
    finally:
        env.close()
    assert rollout.shape == (2, 3)


# ----------------------------------------------------------------------------- MiniGrid
minigrid = pytest.importorskip("minigrid")


def test_the_minigrid_state_observation_passes_gymnasiums_env_checker():
    from gymnasium.utils.env_checker import check_env

    from torchrl_hrl.envs.minigrid.env import MiniGridStateObservation

    env = MiniGridStateObservation(gym.make("MiniGrid-DoorKey-8x8-v0"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    complaints = [
        str(w.message) for w in caught if "different from the unwrapped" not in str(w.message)
    ]
    assert complaints == []


def test_the_minigrid_state_observation_passes_the_passive_checker_of_gym_make():
    from torchrl_hrl.envs.minigrid.env import MiniGridStateObservation

    env = MiniGridStateObservation(gym.make("MiniGrid-DoorKey-8x8-v0"))  # passive checker on
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        obs, _ = env.reset(seed=0)
        env.step(env.action_space.sample())
    assert env.observation_space.contains(obs)
    assert "image" not in env.unwrapped.observation_space.spaces
