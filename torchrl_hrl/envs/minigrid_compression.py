"""The block tiling of a MiniGrid grid, with the agent's facing in the worker's input.

MiniGrid's actions turn the agent and move it forward, so where to go next from a cell depends
on the direction the agent faces: the worker's local input is (cell in the block, direction),
``cell * 4 + direction``, while the region (the manager's state) is the block alone.
"""

from __future__ import annotations

from functools import partial

import torch

from torchrl_hrl import keys
from torchrl_hrl.envs.compression import CallableCompression, RegionCompression

DIRECTIONS = 4  # MiniGrid's agent_dir: 0 east, 1 south, 2 west, 3 north
DIRECTION = "direction"  # the key of torchrl_hrl.envs.minigrid_env.MiniGridStateObservation


def _oriented_blocks(
    position: torch.Tensor, direction: torch.Tensor, *, tiling: RegionCompression
) -> tuple[torch.Tensor, torch.Tensor]:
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
