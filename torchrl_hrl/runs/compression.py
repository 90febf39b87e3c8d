"""Several runs' regions apart in one compression."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from torchrl_hrl.compression.base import StateCompression
from torchrl_hrl.runs.layout import RunLayout


class RunCompression(StateCompression):
    """``compression`` with each run's regions apart: a row of run ``r`` (read off the first
    batch dim: the env's rows, run by run) gets region ``r * R + region``, so
    the registry, the manager's table and the workers hold every run's options apart
    (:class:`RunLayout`). The local cell is the compression's own.
    """

    def __init__(self, compression: StateCompression, layout: RunLayout) -> None:
        if compression.num_regions != layout.regions_per_run:
            raise ValueError(
                f"the layout has {layout.regions_per_run} regions per run, the compression "
                f"{compression.num_regions}."
            )
        super().__init__()
        self.compression = compression
        self.layout = layout
        self.in_keys = list(compression.in_keys)
        self.set_keys(
            position=compression.tensor_keys.position,
            region=compression.tensor_keys.region,
            local_cell=compression.tensor_keys.local_cell,
        )
        self.register_buffer("offsets", layout.region_offsets(), persistent=False)

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        # the wrapped compression's own reset (a layout-aware one reads the walls there) writes
        # the regions and local cells; each region then moves to its run's, not computed twice
        reset = self.compression._reset(tensordict, tensordict_reset)
        k = self.tensor_keys
        region, _ = self._apart(reset.get(k.region), reset.get(k.local_cell))
        return reset.set(k.region, region)

    def _keys_changed(self) -> None:
        super()._keys_changed()
        if hasattr(self, "compression"):  # the wrapped compression's inputs, whatever they are
            self.in_keys = list(self.compression.in_keys)

    @property
    def num_regions(self) -> int:
        return self.layout.num_regions

    @property
    def cells_per_region(self) -> int:
        return self.compression.cells_per_region

    def compress(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self._apart(*self.compression.compress(*inputs))

    def _compress_tensordict(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, ...]:
        return self._apart(*self.compression._compress_tensordict(tensordict))

    def _apart(self, region: torch.Tensor, local_cell: torch.Tensor):
        if region.shape[:1] != self.offsets.shape:
            raise ValueError(
                f"RunCompression reads the run from the first batch dim, which must be the "
                f"{self.offsets.numel()} env rows, got {tuple(region.shape)}."
            )
        offsets = self.offsets.to(region.device).view(-1, *([1] * (region.ndim - 1)))
        return region + offsets, local_cell
