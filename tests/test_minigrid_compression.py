"""The MiniGrid tilings: blocks with the agent's facing, and blocks cut along the layout's walls."""

from __future__ import annotations

import networkx as nx
import pytest
import torch
from minigrid.core.world_object import Door, Wall
from tensordict import TensorDict

from torchrl_hrl.envs.minigrid.compression import connected_oriented_tiling, oriented_tiling
from torchrl_hrl.envs.minigrid.env import layout_cells, make_minigrid_env

DOORKEY_8 = "MiniGrid-DoorKey-8x8-v0"
FOUR_ROOMS = "MiniGrid-FourRooms-v0"


def cells(passable: torch.Tensor) -> list[tuple[int, int]]:
    return [(x, y) for y, x in passable.nonzero().tolist()]


def regions_of(compression, passable: torch.Tensor) -> dict[tuple[int, int], int]:
    xy = torch.tensor(cells(passable))
    region, _ = compression.compress(xy, torch.zeros(len(xy), dtype=torch.long))
    return dict(zip(map(tuple, xy.tolist()), region.tolist()))


def test_golden_values_of_a_wall_through_a_block():
    # 6 wide, 3 high, no outer wall; a wall at x = 1 in rows 0-1, so block 0 (x 0-2 with
    # region_size 3) falls into two parts joined only through row 2, which is block 0's too
    passable = torch.ones(3, 6, dtype=torch.bool)
    passable[0:2, 1] = False
    joined = connected_oriented_tiling(passable, 3)
    assert joined.num_regions == 2  # the row joins both sides inside the block
    passable[2, 1] = False  # now the wall cuts block 0 from top to bottom
    split = connected_oriented_tiling(passable, 3)
    assert split.num_regions == 3
    table = regions_of(split, passable)
    assert {table[(0, y)] for y in range(3)} == {0}
    assert {table[(x, y)] for x in (2,) for y in range(3)} == {1}
    assert {table[(x, y)] for x in range(3, 6) for y in range(3)} == {2}
    # the local cell is the cell in the block and the facing, as in oriented_tiling
    position, direction = torch.tensor([[4, 2], [0, 1]]), torch.tensor([3, 1])
    assert torch.equal(
        split.compress(position, direction)[1],
        oriented_tiling(6, 3, 3).compress(position, direction)[1],
    )


@pytest.mark.parametrize(
    ("env_id", "region_size"), [(FOUR_ROOMS, 4), (FOUR_ROOMS, 3), (DOORKEY_8, 4)]
)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_every_region_is_connected_inside_itself(env_id: str, region_size: int, seed: int):
    passable, doors = layout_cells(env_id, seed=seed)
    compression = connected_oriented_tiling(passable, region_size, doorways=doors)
    table = regions_of(compression, passable)
    assert set(table.values()) == set(range(compression.num_regions))  # numbered without gaps
    for region in range(compression.num_regions):
        members = {cell for cell, r in table.items() if r == region}
        graph = nx.Graph()
        graph.add_nodes_from(members)
        graph.add_edges_from(
            ((x, y), (x + dx, y + dy))
            for x, y in members
            for dx, dy in ((1, 0), (0, 1))
            if (x + dx, y + dy) in members
        )
        assert nx.is_connected(graph), (region, sorted(members))


def test_doorkey_rooms_never_share_a_region():
    for seed in range(5):
        env = make_minigrid_env(DOORKEY_8, num_envs=1, seed=seed)
        env.reset()
        grid = env._env.envs[0].unwrapped.grid
        (wall_x,) = [  # the inner wall: walls and the door from top to bottom
            x
            for x in range(1, grid.width - 1)
            if all(isinstance(grid.get(x, y), (Wall, Door)) for y in range(1, grid.height - 1))
        ]
        passable, doors = layout_cells(DOORKEY_8, seed=seed)
        table = regions_of(connected_oriented_tiling(passable, 4, doorways=doors), passable)
        (door,) = [cell for cell, is_door in zip(cells(passable), doors[passable]) if is_door]
        assert door[0] == wall_x and table[door] not in {r for c, r in table.items() if c != door}
        left = {r for (x, _), r in table.items() if x < wall_x}
        right = {r for (x, _), r in table.items() if x > wall_x}
        assert left and right and not left & right


def test_the_table_compresses_a_batch_and_rejects_bad_grids():
    compression = connected_oriented_tiling(torch.ones(4, 4, dtype=torch.bool), 2)
    td = TensorDict({"position": torch.tensor([[3, 1]]), "direction": torch.tensor([2])}, [1])
    assert compression(td)["region"].tolist() == [1]
    with pytest.raises(ValueError, match="bool \\[height, width\\]"):
        connected_oriented_tiling(torch.ones(4, 4), 2)
