"""ConnectedRegionCompression: blocks cut into their connected parts."""

from __future__ import annotations

import pytest
import torch
from kdt_layouts import EAST, SOUTH, hand_built_env, set_layout
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_hrl.compression import ConnectedRegionCompression
from torchrl_hrl.compression.connected import block_parts
from torchrl_hrl.envs.kdt import KeyDoorTreasureEnv


def test_block_parts_labels_each_connected_part_of_a_block():
    passable = torch.ones(1, 4, 4, dtype=torch.bool)
    passable[0, :, 1] = False  # a wall column splits the single 4x4 block into x=0 and x=2..3
    parts = block_parts(passable, region_size=4)[0]
    assert parts[:, 0].tolist() == [0, 0, 0, 0]
    assert parts[:, 2:].unique().tolist() == [1]
    passable[0, 2, 1] = True  # an opening joins them again
    assert block_parts(passable, region_size=4).max() == 0


def test_block_parts_never_connects_through_another_block():
    passable = torch.zeros(1, 6, 6, dtype=torch.bool)
    passable[0, 0:3, 0] = True  # column 0 of the top-left 3x3 block
    passable[0, 0:3, 2] = True  # column 2 of that block; column 1 is a wall
    passable[0, 3, 0:3] = True  # a corridor in the block below joins the two columns
    parts = block_parts(passable, region_size=3)[0]
    assert parts[0:3, 0].tolist() == [0, 0, 0]
    assert parts[0:3, 2].tolist() == [1, 1, 1]
    assert parts[3, 0:3].tolist() == [0, 0, 0]  # the corridor is one part of its own block


def compressed_env(**layout) -> TransformedEnv:
    env = hand_built_env(**layout, share_layout=True, fixed_start=True)
    return TransformedEnv(env, ConnectedRegionCompression(size=8, region_size=4))


def test_a_block_split_by_the_inner_wall_gets_two_regions():
    # inner wall at column 5, door in the top-right block: the bottom-right block holds the
    # left-room strip x=4 and the right-room strip x=6, which meet only through the door above
    env = compressed_env(wall_col=5, door_row=2, key=(2, 3), agent=(4, 5))
    td = env.reset()
    check_env_specs(env)
    assert env.transform.num_regions == 8
    assert int(td["region"]) == 3 * 2 + 0  # block 3, part 0 (x=4 comes first row-major)
    region, local_cell = env.transform.compress(torch.tensor([[6, 5], [4, 5], [6, 1], [4, 1]]))
    assert region.tolist() == [7, 6, 2, 2]  # block 1 stays whole: its parts meet at the door
    assert local_cell.tolist() == [6, 4, 6, 4]  # the cell inside the 4x4 block, as the tiling


def test_regions_follow_the_agent_across_a_step():
    env = compressed_env(wall_col=5, door_row=2, key=(2, 3), agent=(4, 3))
    td = env.reset()
    assert int(td["region"]) == 2  # block 1, left of the wall
    td["action"] = torch.tensor([SOUTH])
    td = env.step(td)
    assert int(td["next", "region"]) == 6
    td = env.step(td.get("next").set("action", torch.tensor([EAST])))
    assert int(td["next", "region"]) == 6  # blocked by the wall


def test_table_follows_new_layouts_at_reset():
    env = compressed_env(wall_col=5, door_row=2, key=(2, 3), agent=(4, 5))
    env.reset()
    assert env.transform.compress(torch.tensor([[6, 5]]))[0].tolist() == [7]
    set_layout(env.base_env.dynamics, wall_col=4, door_row=2, key=(2, 3), agent=(1, 5))
    env.reset()
    # with the wall on column 4 the bottom-right block lies wholly in the right room
    assert env.transform.compress(torch.tensor([[6, 5]]))[0].tolist() == [6]


def test_per_grid_layouts_need_the_grid_index():
    env = TransformedEnv(
        KeyDoorTreasureEnv(size=8, batch_size=(8,), share_layout=False),
        ConnectedRegionCompression(8, 4),
    )
    env.reset()
    assert not env.transform._shared  # world 0 gives these 8 grids tables of their own
    with pytest.raises(ValueError, match="grid index as leading dimension"):
        env.transform.compress(torch.tensor([[1, 1]]))
    assert env.rollout(5)["region"].shape == (8, 5)


def test_it_needs_a_key_door_treasure_env():
    with pytest.raises(RuntimeError, match="KeyDoorTreasureEnv"):
        ConnectedRegionCompression(8, 4).refresh()
    with pytest.raises(ValueError, match="max_parts"):
        ConnectedRegionCompression(8, 4, max_parts=0)
