"""The block tilings of a MiniGrid grid, with the agent's facing in the worker's input.

MiniGrid's actions turn the agent and move it forward, so where to go next from a cell depends
on the direction the agent faces: the worker's local input is (cell in the block, direction),
``cell * 4 + direction``, while the region (the manager's state) is the block alone
(:func:`oriented_tiling`) or one connected part of it (:func:`connected_oriented_tiling`).
"""

from __future__ import annotations

from functools import partial

import torch
from torch import Tensor, nn

from torchrl_hrl import keys
from torchrl_hrl.compression.base import DIRECTIONS, CallableCompression, RegionCompression
from torchrl_hrl.compression.connected import block_parts

DIRECTION = keys.DIRECTION  # the facing MiniGridStateObservation observes (0 east, ... 3 north)


def _oriented_blocks(
    position: Tensor, direction: Tensor, *, tiling: RegionCompression
) -> tuple[Tensor, Tensor]:
    region, cell = tiling.compress(position)
    return region, cell * DIRECTIONS + direction.long()


def oriented_tiling(width: int, height: int, region_size: int) -> CallableCompression:
    """Regions of ``region_size`` blocks of a ``width x height`` grid (ragged at the edges);
    local cells ``cell * 4 + direction``. Picklable, as collector workers need."""
    tiling = RegionCompression(size=(width, height), region_size=region_size)
    return CallableCompression(
        partial(_oriented_blocks, tiling=tiling),
        num_regions=tiling.num_regions,
        cells_per_region=tiling.cells_per_region * DIRECTIONS,
        in_keys=[keys.POSITION, DIRECTION],
    )


class _RegionTable(nn.Module):
    """``(position, direction) -> (region[y, x], cell * 4 + direction)`` from a fixed table."""

    def __init__(self, region: Tensor, tiling: RegionCompression) -> None:
        super().__init__()
        self.register_buffer("region", region)
        self.tiling = tiling

    def forward(self, position: Tensor, direction: Tensor) -> tuple[Tensor, Tensor]:
        _, cell = self.tiling.compress(position)
        region = self.region.to(position.device)[position[..., 1], position[..., 0]]
        return region, cell * DIRECTIONS + direction.long()


def connected_oriented_tiling(
    passable: Tensor, region_size: int, *, doorways: Tensor | None = None
) -> CallableCompression:
    """:func:`oriented_tiling` with every block cut into its connected parts.

    A block that a wall crosses (DoorKey's inner wall, FourRooms' cross) holds cells that cannot
    reach each other inside it; as one region, "reach this region" would not say which side the
    agent gets to, and the manager's state would stop being Markov. Here each connected part of
    a block (4-neighbour moves inside the block through passable cells) is a region of its own,
    and so is every doorway cell: a door joins two rooms only once it is open, so counting it
    open would merge a block's two sides while the door is still locked. Regions are numbered
    consecutively in order of block and then of the part's first cell; walls map to region 0
    (the agent never stands on one).

    Args:
        passable: bool ``[height, width]`` (``[y, x]``), the cells the agent can stand on in
            some stage (:func:`~torchrl_hrl.envs.minigrid.env.layout_cells`). One layout: the
            compression is only valid for runs whose grids all share it.
        region_size: block side.
        doorways: bool ``[height, width]``, passable cells that are regions of their own
            (doors); none by default.

    Examples:
        >>> import torch
        >>> from torchrl_hrl.envs.minigrid.compression import connected_oriented_tiling
        >>> passable = torch.ones(3, 6, dtype=torch.bool)
        >>> passable[:, 1] = False  # a wall through the first block of 3 x 3
        >>> doorways = torch.zeros(3, 6, dtype=torch.bool)
        >>> passable[1, 1] = doorways[1, 1] = True  # with a door in it
        >>> connected_oriented_tiling(passable, 3, doorways=doorways).num_regions
        4
    """
    doorways = torch.zeros_like(passable) if doorways is None else doorways
    for name, mask in (("passable", passable), ("doorways", doorways)):
        if mask.dim() != 2 or mask.dtype != torch.bool:
            raise ValueError(
                f"{name} must be a bool [height, width] tensor, got {mask.dtype} "
                f"{tuple(mask.shape)}"
            )
    if doorways.shape != passable.shape or bool((doorways & ~passable).any()):
        raise ValueError("doorways must be passable cells of a mask shaped like passable")
    height, width = passable.shape
    tiling = RegionCompression(size=(width, height), region_size=region_size)
    # block_parts labels a square grid of whole blocks: pad with walls
    side = -(-max(width, height) // region_size) * region_size
    padded = torch.zeros(side, side, dtype=torch.bool)
    padded[:height, :width] = passable & ~doorways
    part = block_parts(padded.unsqueeze(0), region_size)[0, :height, :width]
    # every doorway a part of its own, numbered after all wall-bounded parts by its cell index
    cell_index = torch.arange(height * width).view(height, width)
    part = torch.where(doorways, part.max() + 1 + cell_index, part)
    ys, xs = torch.meshgrid(torch.arange(height), torch.arange(width), indexing="ij")
    block, _ = tiling.compress(torch.stack((xs, ys), -1))
    key = torch.where(passable, block * (int(part.max()) + 1) + part, -1)
    used = torch.unique(key[passable])
    region = torch.where(passable, torch.searchsorted(used, key.clamp(min=0)), 0)
    return CallableCompression(
        _RegionTable(region, tiling),
        num_regions=len(used),
        cells_per_region=tiling.cells_per_region * DIRECTIONS,
        in_keys=[keys.POSITION, DIRECTION],
    )
