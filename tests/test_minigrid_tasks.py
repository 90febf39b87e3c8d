"""Tasks of a MiniGrid world: ``task=None`` unchanged, walls and start kept, the goal moved.

The digests in ``ROLLOUT_DIGESTS`` were recorded with :func:`rollout_digest` from commit
96075a1, before MiniGrid tasks existed: ``task=None`` must reproduce them bit for bit. The two
without ``share_layout`` were recorded anew when every seed of the module became a world seed
(each grid's world ``layout_seeds(seed, 4)[i]`` is now generated from ``layout_seed`` of it, as
every other world; shared grids are unchanged).
"""

from __future__ import annotations

import hashlib

import gymnasium as gym
import pytest
import torch
from gymnasium.envs.registration import load_env_creator
from minigrid.core.world_object import Goal, Wall

from torchrl_hrl.envs.kdt.dynamics import task_seed
from torchrl_hrl.envs.minigrid.config import MINIGRID_TASK_IDS
from torchrl_hrl.envs.minigrid.env import (
    TASK_ENVS,
    layout_cells,
    layout_seed,
    layout_seeds,
    make_minigrid_env,
    make_minigrid_gym,
    most_task_reward,
    task_goal,
)
from torchrl_hrl.experiment import (
    GymEnvConfig,
    KDTEnvConfig,
    MiniGridEnvConfig,
    TrainConfig,
    make_env,
)
from torchrl_hrl.experiment.build import most_task_reward as config_most_task_reward

FOUR_ROOMS = "MiniGrid-FourRooms-v0"
DOORKEY_8 = "MiniGrid-DoorKey-8x8-v0"
MULTI_ROOM_4 = "MiniGrid-MultiRoom-N4-S5-v1"
DIGEST_KEYS = (
    "position",
    "direction",
    "stage",
    "progress",
    "door_state",
    "optimal_steps",
    "reward",
    "terminated",
    "truncated",
    "elapsed_steps",
)


def rollout_digest(env_id: str, seed: int, layout: str, share: bool, steps: int = 200) -> str:
    """Hash of a seeded-random-action rollout (auto-reset) of 4 grids of 40-step episodes."""
    env = make_minigrid_env(
        env_id,
        num_envs=4,
        seed=seed,
        layout=layout,
        share_layout=share,
        env_kwargs={"max_steps": 40},
    )
    generator = torch.Generator().manual_seed(seed + 99)
    actions = torch.randint(env.action_spec.space.n, (steps, 4), generator=generator)
    sha = hashlib.sha256()
    td = env.reset()
    for key in ("position", "direction", "optimal_steps"):
        sha.update(td[key].to(torch.int64).numpy().tobytes())
    for action in actions:
        td["action"] = action
        transition, td = env.step_and_maybe_reset(td)
        for key in DIGEST_KEYS:
            sha.update(transition["next", key].to(torch.float64).numpy().tobytes())
        sha.update(td["position"].numpy().tobytes())
    return sha.hexdigest()[:16]


ROLLOUT_DIGESTS = {
    (FOUR_ROOMS, 0, "per_run", True): "2800744b9de08361",
    (FOUR_ROOMS, 0, "per_run", False): "1e9fb26a9a276909",
    (FOUR_ROOMS, 0, "per_episode", True): "ca1d97a1bcfcaae6",
    (FOUR_ROOMS, 3, "per_run", True): "2e87a2ce059715a0",
    (DOORKEY_8, 3, "per_run", False): "4629d03f0107cf44",
    (MULTI_ROOM_4, 0, "per_run", True): "83d8becb692ecc58",
}


@pytest.mark.parametrize(("env_id", "seed", "layout", "share"), list(ROLLOUT_DIGESTS))
def test_task_none_rollouts_are_bit_identical_to_before_tasks(env_id, seed, layout, share):
    digest = rollout_digest(env_id, seed, layout, share)
    assert digest == ROLLOUT_DIGESTS[env_id, seed, layout, share]


# ------------------------------------------------------------------------------- the draws
def grid_objects(env: gym.Env) -> list:
    grid = env.unwrapped.grid
    return [grid.get(x, y) for y in range(grid.height) for x in range(grid.width)]


def walls(env: gym.Env) -> list[bool]:
    return [isinstance(obj, Wall) for obj in grid_objects(env)]


def goals(env: gym.Env) -> list[tuple[int, int]]:
    width = env.unwrapped.grid.width
    cells = [i for i, obj in enumerate(grid_objects(env)) if isinstance(obj, Goal)]
    return [(i % width, i // width) for i in cells]


def start(env: gym.Env) -> tuple[tuple[int, int], int]:
    base = env.unwrapped
    return tuple(int(v) for v in base.agent_pos), int(base.agent_dir)


@pytest.mark.parametrize("seed", range(5))
def test_tasks_keep_the_walls_and_the_start_and_move_only_the_goal(seed):
    world = make_minigrid_gym(FOUR_ROOMS, seed=seed)
    world.reset()
    passable, _ = layout_cells(FOUR_ROOMS, seed=seed)
    for task in range(4):
        env = make_minigrid_gym(FOUR_ROOMS, seed=seed, task=task)
        obs, _ = env.reset()
        assert walls(env) == walls(world)
        assert torch.equal(~torch.tensor(walls(env)).view(passable.shape), passable)
        assert start(env) == start(world)
        goal = task_goal(FOUR_ROOMS, seed=seed, task=task)
        assert goals(env) == [goal] and goal != start(env)[0]
        # the world's free cells hold nothing but the goal: nothing else moved
        others = [obj for obj in grid_objects(env) if obj is not None and not isinstance(obj, Wall)]
        assert len(others) == 1
        # every reset regenerates the task, and its optimum counts to the moved goal
        again, _ = env.reset()
        assert goals(env) == [goal] and again["optimal_steps"] == obs["optimal_steps"] > 0


def test_the_goal_is_the_documented_draw_and_pinned():
    world = make_minigrid_gym(FOUR_ROOMS, seed=7)
    world.reset()
    grid, here = world.unwrapped.grid, start(world)[0]
    free = [
        (x, y)
        for y in range(grid.height)
        for x in range(grid.width)
        if not isinstance(grid.get(x, y), Wall) and (x, y) != here
    ]
    ranking = sorted(range(len(free)), key=lambda i: task_seed(layout_seed(7), i))
    drawn = [task_goal(FOUR_ROOMS, seed=7, task=k) for k in range(3)]
    assert drawn == [free[ranking[k]] for k in range(3)]
    # the ranking wraps around after the last free cell
    assert task_goal(FOUR_ROOMS, seed=7, task=len(free) + 1) == drawn[1]
    # pinned: the same on every machine and run
    assert drawn == [(6, 7), (15, 13), (11, 4)]


def test_distinct_tasks_have_distinct_goals_and_worlds_differ():
    for seed in range(10):
        assert len({task_goal(FOUR_ROOMS, seed=seed, task=k) for k in range(8)}) == 8
    firsts = {task_goal(FOUR_ROOMS, seed=seed, task=0) for seed in range(10)}
    assert len(firsts) >= 8, f"task 0 of 10 worlds has only {len(firsts)} goals"


def test_the_batched_env_gives_each_grid_the_task_of_its_world():
    shared = make_minigrid_env(FOUR_ROOMS, num_envs=3, seed=2, task=1)
    own = make_minigrid_env(FOUR_ROOMS, num_envs=3, seed=2, task=1, share_layout=False)
    shared.reset(), own.reset()
    assert [goals(sub) for sub in shared._env.envs] == [[task_goal(FOUR_ROOMS, seed=2, task=1)]] * 3
    assert [goals(sub) for sub in own._env.envs] == [
        [task_goal(FOUR_ROOMS, seed=s, task=1)] for s in layout_seeds(2, 3)
    ]


def test_a_config_task_reaches_the_env_through_make_env():
    config = TrainConfig(seed=4, env=MiniGridEnvConfig(id=FOUR_ROOMS, num_envs=2, task=3))
    env = make_env(config)
    env.reset()
    goal = task_goal(FOUR_ROOMS, seed=4, task=3)
    assert [goals(sub) for sub in env.base_env._env.envs] == [[goal], [goal]]


# ------------------------------------------------------------------------------- refusals
def test_envs_without_tasks_and_per_episode_layouts_are_refused():
    with pytest.raises(ValueError, match=f"^task=0: {DOORKEY_8} has no tasks"):
        make_minigrid_gym(DOORKEY_8, seed=1, task=0)
    with pytest.raises(ValueError, match=r"^task=2 needs layout='per_run'"):
        make_minigrid_gym(FOUR_ROOMS, seed=1, task=2, layout="per_episode")
    with pytest.raises(ValueError, match=f"^env.task is not supported by env.id={DOORKEY_8}: "):
        MiniGridEnvConfig(id=DOORKEY_8, task=0)
    with pytest.raises(TypeError, match="task"):  # a gymnasium env has no env.task
        GymEnvConfig(id="two_rooms:TwoRooms-v0", compression="m:f", task=0)
    MiniGridEnvConfig(id=FOUR_ROOMS, task=0)  # accepted


def test_the_config_ids_with_tasks_are_the_registered_task_envs():
    minigrid_ids = [env_id for env_id in gym.registry if env_id.startswith("MiniGrid-")]
    with_tasks = [
        env_id
        for env_id in minigrid_ids
        if isinstance(load_env_creator(gym.spec(env_id).entry_point), type)
        and issubclass(load_env_creator(gym.spec(env_id).entry_point), TASK_ENVS)
    ]
    assert len(minigrid_ids) > 50 and sorted(with_tasks) == sorted(MINIGRID_TASK_IDS)


# ------------------------------------------------------------------------------- most reward
@pytest.mark.parametrize(("env_id", "most"), [(FOUR_ROOMS, 1), (DOORKEY_8, 3), (MULTI_ROOM_4, 4)])
def test_the_most_task_reward_counts_doors_keys_and_the_goal(env_id, most):
    assert most_task_reward(env_id, seed=0) == most
    config = TrainConfig(env=MiniGridEnvConfig(id=env_id))
    assert config_most_task_reward(config) == most


def test_the_most_task_reward_of_key_door_treasure_is_key_door_goal():
    assert config_most_task_reward(TrainConfig(env=KDTEnvConfig(size=16, task=2))) == 3
