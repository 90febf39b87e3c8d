"""Where each of several independent runs lives in one learner's tensors."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass(frozen=True)
class RunLayout:
    """``runs`` independent runs through one learner: run ``r`` owns env rows ``r * G .. (r +
    1) * G - 1`` (``G = grids_per_run``) and regions ``r * R .. (r + 1) * R - 1`` (``R =
    regions_per_run``). Every option starts in one region, so each option, its layers and its
    Q-table entries belong to one run, and nothing a run learns is read by another.

    Examples:
        >>> import torch
        >>> from torchrl_hrl.runs import RunLayout
        >>> layout = RunLayout(runs=2, grids_per_run=3, regions_per_run=4)
        >>> layout.region_offsets().tolist()
        [0, 0, 0, 4, 4, 4]
        >>> layout.run_means(torch.tensor([1.0, 3.0, 10.0]), torch.tensor([0, 0, 1])).tolist()
        [2.0, 10.0]
    """

    runs: int
    grids_per_run: int
    regions_per_run: int

    def __post_init__(self) -> None:
        for name in ("runs", "grids_per_run", "regions_per_run"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}.")

    @property
    def num_regions(self) -> int:
        """Regions of all runs together."""
        return self.runs * self.regions_per_run

    @property
    def num_grids(self) -> int:
        """Env rows of all runs together."""
        return self.runs * self.grids_per_run

    def region_offsets(self, device: torch.device | str | None = None) -> Tensor:
        """Per env row, the first region of its run, ``[num_grids]``."""
        rows = torch.arange(self.num_grids, device=device)
        return rows // self.grids_per_run * self.regions_per_run

    def run_of_region(self, region: Tensor) -> Tensor:
        """The run that owns each region id."""
        return region // self.regions_per_run

    def run_of_row(self, row: Tensor) -> Tensor:
        """The run that owns each env row."""
        return row // self.grids_per_run

    def run_means(self, values: Tensor, run: Tensor, weights: Tensor | None = None) -> Tensor:
        """Each run's mean of ``values`` over its own entries, ``[runs]`` (0 for a run with
        none): the loss a run alone would have reduced with ``reduction="mean"``, so that the
        sum over runs gives each run's parameters exactly its own gradient. With ``weights``
        (importance weights, already multiplied into ``values`` as torchrl's ``reduction="none"``
        does) it is each run's weighted mean ``sum(w * x) / sum(w)``, as torchrl's weighted
        ``"mean"``."""
        totals = values.new_zeros(self.runs).index_add(0, run, values)
        counts = values.new_zeros(self.runs).index_add(
            0, run, torch.ones_like(values) if weights is None else weights.to(values.dtype)
        )
        return totals / counts.clamp_min(torch.finfo(values.dtype).tiny)
