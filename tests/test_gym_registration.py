"""The gymnasium ids without an import, their time limit, in gymnasium's vector envs under
torchrl, and MiniGrid's observation wrapper under gymnasium's env checkers (issue 27, item 6).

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
import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase, GymEnv, GymWrapper, ParallelEnv

from torchrl_hrl.envs.kdt import TaskEvent
from torchrl_hrl.envs.kdt.gym import ENV_IDS

EIGHT = "torchrl_hrl/KeyDoorTreasure-8x8-v0"
OBSERVED = ("position", "has_key", "door_open", "stage")
#: steps of an episode in the vector tests: too few to solve the 8x8 grid, so every row is
#: truncated at the same step and torchrl resets all rows at once
SHORT = 5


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


# ------------------------------------------------------------------- vector envs under torchrl
def fresh_starts() -> dict[tuple[int, int], int]:
    """The start cells of world 0 a fresh env resets to, each with its ``optimal_steps``."""
    env = gym.make(EIGHT)
    starts = {}
    for seed in range(100):
        obs, info = env.reset(seed=seed)
        assert (obs["has_key"], obs["door_open"], obs["stage"]) == (0, 0, 0)
        starts[tuple(obs["position"].tolist())] = info["optimal_steps"]
    return starts


def short_episodes() -> partial:
    """A maker of the 8x8 id in a fresh worker, with ``SHORT``-step episodes."""
    return partial(gym.make, f"torchrl_hrl:{EIGHT}", max_steps=SHORT, max_episode_steps=SHORT)


def gym_env_of_spawned_workers() -> EnvBase:
    """The documented form: gymnasium's ``AsyncVectorEnv`` (spawned workers, auto-reset at the
    next step) under torchrl's ``GymEnv``."""
    return GymEnv(
        f"torchrl_hrl:{EIGHT}",
        num_envs=2,
        categorical_action_encoding=True,
        max_steps=SHORT,
        max_episode_steps=SHORT,
    )


def same_step_vector_in_process() -> EnvBase:
    """torchrl's same reader of final observations and info, without spawning."""
    vector = gym.vector.SyncVectorEnv(
        [short_episodes()] * 2, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP
    )
    return GymWrapper(vector, categorical_action_encoding=True)


def disabled_autoreset_spawned_workers() -> EnvBase:
    """The documented exact form: torchrl resets finished rows itself, so no info is read."""
    vector = gym.vector.AsyncVectorEnv(
        [short_episodes()] * 2, autoreset_mode=gym.vector.AutoresetMode.DISABLED
    )
    return GymWrapper(vector, categorical_action_encoding=True)


def check_short_episodes(rollout: TensorDictBase, *, reads_info: bool, final_is_zero: bool):
    """Two rows of ``SHORT``-step episodes, each starting where a fresh env starts."""
    steps = rollout.shape[1]
    assert rollout.shape == (2, steps)
    for key in OBSERVED:
        assert rollout[key].dtype == rollout["next", key].dtype == torch.int64, key
    assert rollout["position"].shape == (2, steps, 2)
    assert rollout["stage"].shape == rollout["has_key"].shape == (2, steps)
    done = rollout["next", "done"].squeeze(-1)
    ends = [t for t in range(steps) if t % SHORT == SHORT - 1]
    assert done.nonzero()[:, 1].unique().tolist() == ends and done[:, ends].all()
    assert not rollout["next", "terminated"].any()
    starts = fresh_starts()
    for row in range(2):
        for t in range(steps):
            now, nxt = rollout[row, t], rollout[row, t]["next"]
            if t % SHORT == 0:  # an episode's first step, from a reset
                start = tuple(now["position"].tolist())
                assert start in starts and now["stage"] == now["has_key"] == 0
                if reads_info:
                    assert nxt["optimal_steps"] == starts[start]
            else:
                assert all(torch.equal(now[k], rollout[row, t - 1]["next"][k]) for k in OBSERVED)
            if done[row, t] and final_is_zero:  # what torchrl writes there (docs/ARCHITECTURE.md)
                assert all((nxt[k] == 0).all() for k in OBSERVED)
                continue
            moved = (nxt["position"] - now["position"]).abs().sum()
            assert moved <= 1 and nxt["stage"] == nxt["has_key"] + nxt["door_open"]
            if reads_info:
                assert int(nxt["event"]) in set(TaskEvent)
                assert nxt["optimal_steps"] == rollout[row, t - t % SHORT]["next"]["optimal_steps"]


VECTOR_FORMS = [
    pytest.param(same_step_vector_in_process, True, True, id="same-step-in-process"),
    pytest.param(
        gym_env_of_spawned_workers,
        True,
        True,
        id="GymEnv-num_envs",
        marks=pytest.mark.slow,  # spawned workers, ~15 s: same-step-in-process is the short one
    ),
    pytest.param(
        disabled_autoreset_spawned_workers,
        False,
        False,
        id="disabled-autoreset-spawned",
        marks=pytest.mark.slow,
    ),
]


@pytest.mark.parametrize(("make", "reads_info", "final_is_zero"), VECTOR_FORMS)
def test_vector_envs_under_torchrl_step_across_episode_ends(make, reads_info, final_is_zero):
    """torchrl reads every info key at every step of a vector env (``optimal_steps`` too)."""
    env = make()
    try:
        env.set_seed(0)
        rollout = env.rollout(2 * SHORT + 2, break_when_any_done=False)
    finally:
        env.close()
    check_short_episodes(rollout, reads_info=reads_info, final_is_zero=final_is_zero)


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
