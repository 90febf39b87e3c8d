"""World and stream: the layout comes from a world, TorchRL's seeding moves only the stream, and
the learner refuses two worlds under one registry (issue 27, item 1)."""

from __future__ import annotations

from functools import partial

import gymnasium as gym
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import ParallelEnv, SerialEnv, TransformedEnv

import torchrl_hrl  # noqa: F401  (registers the gymnasium ids)
from torchrl_hrl import OptionDiscovery, OptionRegistry, RegionCompression, keys
from torchrl_hrl.envs.kdt import KeyDoorTreasureEnv
from torchrl_hrl.envs.minigrid.env import layout_cells, make_minigrid_env, make_minigrid_gym
from torchrl_hrl.experiment import KDTEnvConfig, TrainConfig
from torchrl_hrl.experiment.build import make_base_env

LAYOUT = ("wall_col", "door_row", "key_x", "key_y", "goal_x", "goal_y")


def layouts(dynamics) -> torch.Tensor:
    """Long ``[B, 6]``: every grid's wall column, door row, key and goal cells."""
    return torch.stack([getattr(dynamics, name) for name in LAYOUT], dim=-1)


def random_positions(env, steps: int = 30) -> torch.Tensor:
    """The positions of a rollout of uniformly random actions from ``env``'s own stream."""
    generator = torch.Generator().manual_seed(0)
    td, positions = env.reset(), []
    for _ in range(steps):
        td["action"] = torch.randint(4, env.batch_size, generator=generator)
        transition, td = env.step_and_maybe_reset(td)
        positions.append(transition["next", keys.POSITION])
    return torch.stack(positions)


# ------------------------------------------------------------------------- Key-Door-Treasure
def test_the_grids_of_an_env_share_one_world_by_default():
    env = KeyDoorTreasureEnv(size=8, batch_size=(4,), seed=0)
    grids = layouts(env.dynamics)
    assert (grids == grids[0]).all()
    assert env.reset()[keys.WORLD].unique().numel() == 1


def test_set_seed_moves_the_stream_and_keeps_the_world():
    env = KeyDoorTreasureEnv(size=8, batch_size=(8,), world=3, seed=0)
    before, world = layouts(env.dynamics).clone(), env.reset()[keys.WORLD].clone()
    first = random_positions(env)
    env.set_seed(1)
    assert torch.equal(layouts(env.dynamics), before)
    assert torch.equal(env.reset()[keys.WORLD], world)
    assert not torch.equal(random_positions(env), first), "another stream"
    env.set_seed(1)
    again = random_positions(env)
    env.set_seed(1)
    assert torch.equal(random_positions(env), again), "a seed is one stream"


def test_a_serial_env_seeded_torchrls_way_has_one_world_and_two_streams():
    env = SerialEnv(2, partial(KeyDoorTreasureEnv, size=8, batch_size=(4,)))
    env.set_seed(0)  # sub-envs seeded 0 and torchrl's next seed
    env.reset()
    first, second = (sub.dynamics for sub in env._envs)
    assert torch.equal(layouts(first), layouts(second))
    positions = random_positions(env)
    assert not torch.equal(positions[:, 0], positions[:, 1]), "each sub-env has its own stream"
    env.close()


def test_a_parallel_env_seeded_torchrls_way_has_one_world():
    env = ParallelEnv(2, partial(KeyDoorTreasureEnv, size=8, batch_size=(2,)))
    try:
        env.set_seed(0)
        worlds = env.reset()[keys.WORLD]
        assert worlds.shape == (2, 2) and worlds.unique().numel() == 1
    finally:
        env.close()


def test_the_world_observation_tells_worlds_apart():
    def world(**kwargs) -> int:
        ids = KeyDoorTreasureEnv(size=8, batch_size=(2,), **kwargs).reset()[keys.WORLD]
        assert ids.unique().numel() == 1
        return int(ids[0])

    assert world(world=0, seed=0) == world(world=0, seed=5) == world()
    assert len({world(world=w) for w in range(6)}) > 1
    assert world(world=4, task=0) != world(world=4, task=1), "a task is a layout of its own"
    assert world(layout="per_episode", seed=0) == 0, "no world under per_episode"
    own = KeyDoorTreasureEnv(size=8, batch_size=(16,), share_layout=False).reset()[keys.WORLD]
    assert own.unique().numel() > 1, "share_layout=False: every grid its own layout"


def test_a_world_under_per_episode_layouts_is_refused():
    with pytest.raises(ValueError, match="^world=2 names a layout='per_run' world"):
        KeyDoorTreasureEnv(size=8, world=2, layout="per_episode")
    with pytest.raises(ValueError, match="^world=2 names"):
        gym.make("torchrl_hrl/KeyDoorTreasure-8x8-v0", world=2, layout="per_episode")


def test_the_recipes_worker_streams_share_the_runs_world():
    config = TrainConfig(seed=5, env=KDTEnvConfig(size=8, num_envs=4))
    worker_0, worker_1 = (make_base_env(config, num_envs=4, stream=k) for k in (0, 1))
    assert torch.equal(layouts(worker_0.dynamics), layouts(worker_1.dynamics))
    assert not torch.equal(random_positions(worker_0), random_positions(worker_1))


def test_gymnasium_seeds_move_the_stream_of_the_envs_world():
    def layout_after(seed: int, world: int) -> torch.Tensor:
        env = gym.make("torchrl_hrl/KeyDoorTreasure-8x8-v0", world=world)
        env.reset(seed=seed)
        return layouts(env.unwrapped.dynamics)

    assert torch.equal(layout_after(0, world=3), layout_after(1, world=3))
    assert torch.equal(layout_after(0, world=3), layouts(KeyDoorTreasureEnv(world=3).dynamics))
    vector = gym.vector.SyncVectorEnv(
        [lambda: gym.make("torchrl_hrl/KeyDoorTreasure-8x8-v0", world=3)] * 2
    )
    vector.reset(seed=0)  # sub-envs seeded 0 and 1
    first, second = (layouts(sub.unwrapped.dynamics) for sub in vector.envs)
    assert torch.equal(first, second)


# ------------------------------------------------------------------------- one registry
def world_batch(worlds: list[int]) -> TensorDict:
    """A one-step batch of ``len(worlds)`` grids in those worlds, standing still in region 0."""
    n = len(worlds)
    zeros = torch.zeros(n, 1, dtype=torch.long)
    return TensorDict(
        {
            keys.REGION: zeros,
            keys.STAGE: zeros,
            keys.WORLD: torch.tensor(worlds).view(n, 1),
            "next": {keys.REGION: zeros, keys.EVENT: zeros},
        },
        [n, 1],
    )


def test_discovery_refuses_a_second_world_in_one_line():
    discovery = OptionDiscovery(OptionRegistry(num_regions=4, capacity=16))
    discovery(world_batch([7, 7]))
    discovery(world_batch([7]))
    with pytest.raises(ValueError, match=r"^world: this batch holds steps of world\(s\) \[8\]"):
        discovery(world_batch([7, 8]))
    with pytest.raises(ValueError, match=r"world\(s\) \[9\] besides world 7") as error:
        discovery(world_batch([9, 9]))
    assert "\n" not in str(error.value)
    batch = world_batch([3, 4])
    del batch[keys.WORLD]
    OptionDiscovery(OptionRegistry(num_regions=4, capacity=16))(batch)  # no key: not checked


def test_sub_envs_on_two_worlds_under_one_registry_are_refused():
    env = TransformedEnv(
        SerialEnv(
            2, [partial(KeyDoorTreasureEnv, size=8, world=w, batch_size=(2,)) for w in (0, 1)]
        ),
        RegionCompression(size=8, region_size=4),
    )
    rollout = env.rollout(3, break_when_any_done=False)
    env.close()
    discovery = OptionDiscovery(OptionRegistry(num_regions=4, capacity=32))
    with pytest.raises(ValueError, match="build every sub-env and collector worker with the same"):
        discovery(rollout)


# ------------------------------------------------------------------------- MiniGrid
@pytest.mark.parametrize("env_id", ["MiniGrid-DoorKey-8x8-v0", "MiniGrid-FourRooms-v0"])
def test_minigrid_has_one_seed_convention(env_id):
    passable, doors = layout_cells(env_id, seed=3)

    def grid_masks(base) -> tuple[torch.Tensor, torch.Tensor]:
        grid = base.grid
        cells = [grid.get(x, y) for y in range(grid.height) for x in range(grid.width)]
        walls = torch.tensor([c is not None and c.type == "wall" for c in cells])
        door = torch.tensor([c is not None and c.type == "door" for c in cells])
        return ~walls.view(passable.shape), door.view(passable.shape)

    single = make_minigrid_gym(env_id, seed=3)
    single.reset()
    assert all(map(torch.equal, grid_masks(single.unwrapped), (passable, doors)))
    batched = make_minigrid_env(env_id, num_envs=2, seed=3)
    batched.reset()
    batched.set_seed(11)  # torchrl's seeding gives the sub-envs 11 and 12: the world stays
    batched.reset()
    for sub in batched._env.envs:
        assert all(map(torch.equal, grid_masks(sub.unwrapped), (passable, doors)))
