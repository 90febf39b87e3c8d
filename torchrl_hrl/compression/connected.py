"""The block tiling with every block cut into its connected parts (a layout-aware compression)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from tensordict import TensorDictBase

from torchrl_hrl.compression.base import RegionCompression


def block_parts(passable: torch.Tensor, region_size: int) -> torch.Tensor:
    """Index of each cell's connected part inside its block, per grid.

    Args:
        passable: bool ``[n, H, W]`` (``[grid, y, x]``); ``region_size`` divides ``H`` and ``W``.
        region_size: block side.

    Returns:
        long ``[n, H, W]``: 0 for the part holding the block's first passable cell in
        row-major order, 1 for the next part, ...; 0 at impassable cells. Connectivity is
        4-neighbour moves that stay inside the block; all grids are labelled together by
        propagating the smallest cell index through each part.
    """
    n, height, width = passable.shape
    device = passable.device
    unlabelled = height * width
    index = torch.arange(unlabelled, device=device).view(1, height, width).expand(n, -1, -1)
    label = torch.where(passable, index, unlabelled)

    def same_block(side: int) -> torch.Tensor:
        """Whether neighbours i and i + 1 along a side are in one block."""
        block = torch.arange(side, device=device) // region_size
        return block[1:] == block[:-1]

    same_y, same_x = same_block(height).view(1, -1, 1), same_block(width).view(1, 1, -1)
    for _ in range(unlabelled):
        new = label.clone()
        # the smallest label of the neighbours below, above, right and left, inside the block
        new[:, :-1] = torch.minimum(new[:, :-1], torch.where(same_y, label[:, 1:], unlabelled))
        new[:, 1:] = torch.minimum(new[:, 1:], torch.where(same_y, label[:, :-1], unlabelled))
        new[:, :, :-1] = torch.minimum(
            new[:, :, :-1], torch.where(same_x, label[:, :, 1:], unlabelled)
        )
        new[:, :, 1:] = torch.minimum(
            new[:, :, 1:], torch.where(same_x, label[:, :, :-1], unlabelled)
        )
        new = torch.where(passable, new, unlabelled)
        if torch.equal(new, label):
            break
        label = new
    # group cells by block: [n, blocks, cells of a block]
    per_row, per_column, cells = width // region_size, height // region_size, region_size**2
    blocks = (
        label.view(n, per_column, region_size, per_row, region_size)
        .permute(0, 1, 3, 2, 4)
        .reshape(n, per_column * per_row, cells)
    )
    cell_index = (
        index[:1]
        .view(1, per_column, region_size, per_row, region_size)
        .permute(0, 1, 3, 2, 4)
        .reshape(1, per_column * per_row, cells)
    )
    is_root = blocks == cell_index  # the smallest cell of each part carries its own index
    roots = torch.where(is_root, cell_index, unlabelled)
    part = (roots.unsqueeze(-2) < blocks.unsqueeze(-1)).sum(-1)  # roots before the cell's own
    part = part.masked_fill(blocks == unlabelled, 0)
    return (
        part.view(n, per_column, per_row, region_size, region_size)
        .permute(0, 1, 3, 2, 4)
        .reshape(n, height, width)
    )


class ConnectedRegionCompression(RegionCompression):
    """``RegionCompression`` whose blocks are split into their connected parts.

    The thesis's tiling can put cells that cannot reach each other inside one block into one
    region: e.g. on 8x8 with the inner wall at column 5, the bottom-right block holds a strip of
    the left room and a strip of the right room, and "reach the bottom-right region" no longer
    says where the agent is. The manager's state (stage, region) then stops being Markov and
    navigation options into such a block mean two different things. Here a block's parts (cells
    connected by moves inside the block, the door counted open) are regions of their own:
    ``region = block * max_parts + part``, with parts numbered in row-major order of their first
    cell. ``local_cell`` is unchanged (the cell inside its block).

    It reads the walls from ``passable`` or, by default, from the base env it is appended to,
    which must have a ``passable_cells()`` method (:class:`~torchrl_hrl.envs.kdt.KeyDoorTreasureEnv`
    has), recomputing its table at every reset where a layout changed. Called directly on
    tensordicts (e.g. replay samples) it needs the grids of the env to share one layout, or
    positions whose leading dimension is the env's grid index.

    Args:
        size: grid side, walls included, or ``(width, height)`` for a rectangular grid.
        region_size: block side; must divide the side (both sides of a rectangle).
        max_parts: parts a block may fall into (2 for one inner wall; a layout needing more
            raises ``ValueError``).
        passable: a function of no arguments returning the passable cells, bool
            ``[grids, height, width]`` indexed ``[grid, y, x]`` (doors passable); ``None``: the
            base env's ``passable_cells()``.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_hrl import ConnectedRegionCompression, KeyDoorTreasureEnv
        >>> env = TransformedEnv(KeyDoorTreasureEnv(size=8, batch_size=(2,), seed=1),
        ...                      ConnectedRegionCompression(size=8, region_size=4))
        >>> env.transform.num_regions
        8
    """

    def __init__(
        self,
        size: int = 8,
        region_size: int = 4,
        max_parts: int = 2,
        passable: Callable[[], torch.Tensor] | None = None,
    ) -> None:
        if not isinstance(max_parts, int) or max_parts < 1:
            raise ValueError(f"max_parts must be an integer >= 1, got {max_parts!r}")
        super().__init__(size=size, region_size=region_size)
        self.max_parts = max_parts
        self.passable = passable
        self._table: torch.Tensor | None = None  # region id per grid and cell, [n, H, W]
        self._layout: torch.Tensor | None = None  # the passable cells the table was built from
        self._shared = False

    @staticmethod
    def _check_full_blocks(size: Any, region_size: Any) -> None:
        """A square side, or both sides of a rectangle, that blocks of ``region_size`` tile."""
        if isinstance(size, int):
            RegionCompression._check_full_blocks(size, region_size)
            return
        sides = tuple(size) if isinstance(size, (tuple, list)) else ()
        if len(sides) != 2 or not all(isinstance(v, int) and v >= 1 for v in sides):
            raise ValueError(
                f"size must be a positive integer or a pair (width, height) of them, got {size!r}"
            )
        width, height = sides
        if (
            not isinstance(region_size, int)
            or region_size < 1
            or width % region_size
            or (height % region_size)
        ):
            both = [d for d in range(1, min(sides) + 1) if width % d == 0 and height % d == 0]
            raise ValueError(
                f"region_size must divide both sides of the {width} x {height} grid to tile it "
                f"into connected blocks; allowed values {both}, got {region_size!r}"
            )

    @property
    def num_regions(self) -> int:
        return super().num_regions * self.max_parts

    def _passable_cells(self) -> torch.Tensor:
        if self.passable is not None:
            return self.passable()
        cells = getattr(getattr(self.parent, "base_env", None), "passable_cells", None)
        if cells is None:
            raise RuntimeError(
                "ConnectedRegionCompression reads the walls of the env it is appended to: append "
                "it to a TransformedEnv whose base env has passable_cells() (KeyDoorTreasureEnv "
                "has), or give it passable="
            )
        return cells()

    def refresh(self) -> None:
        """Rebuild the region table if the env's layouts changed since it was built."""
        passable = self._passable_cells()
        if self._layout is not None and torch.equal(passable, self._layout):
            return
        part = block_parts(passable, self.region_size)
        if int(part.max()) >= self.max_parts:
            raise ValueError(
                f"a block of this layout has {int(part.max()) + 1} parts; raise max_parts "
                f"(got {self.max_parts})"
            )
        ys = torch.arange(self.height, device=passable.device).view(-1, 1)
        xs = torch.arange(self.width, device=passable.device).view(1, -1)
        blocks = (ys // self.region_size) * self.regions_per_row + xs // self.region_size
        self._table = blocks.unsqueeze(0) * self.max_parts + part
        self._layout = passable.clone()
        self._shared = bool((self._table == self._table[:1]).all())

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        self.refresh()
        return super()._reset(tensordict, tensordict_reset)

    def compress(self, position: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if self._table is None:
            self.refresh()
        _, local_cell = super().compress(position)
        x, y = position[..., 0], position[..., 1]
        if self._shared:
            return self._table[0][y, x], local_cell
        grids = self._table.shape[0]
        if position.dim() < 2 or position.shape[0] != grids:
            raise ValueError(
                f"the env's {grids} grids have different layouts: positions need the grid index "
                f"as leading dimension (shape [{grids}, ..., 2]), got {tuple(position.shape)}"
            )
        grid = torch.arange(grids, device=position.device).view(-1, *([1] * (x.dim() - 1)))
        return self._table[grid, y, x], local_cell
