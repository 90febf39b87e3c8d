"""Tiny option-indexed actor and critic for loss tests: one table row per (option, cell)."""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torch.distributions import Categorical
from torchrl.modules import ProbabilisticActor, ValueOperator


class OptionTable(nn.Module):
    """Returns ``table[option, local_cell]``: every (option, cell) pair owns its outputs."""

    def __init__(self, n_options: int, n_cells: int, n_out: int, init: float = 0.0) -> None:
        super().__init__()
        self.table = nn.Parameter(torch.full((n_options, n_cells, n_out), init))

    def forward(self, local_cell: torch.Tensor, option: torch.Tensor) -> torch.Tensor:
        return self.table[option, local_cell]


def make_option_actor(n_options: int = 3, n_cells: int = 4, n_actions: int = 4):
    """A categorical policy over ``n_actions`` reading ``local_cell`` and ``option``."""
    module = TensorDictModule(
        OptionTable(n_options, n_cells, n_actions), ["local_cell", "option"], ["logits"]
    )
    return ProbabilisticActor(
        module, in_keys=["logits"], distribution_class=Categorical, return_log_prob=True
    )


def make_option_critic(n_options: int = 3, n_cells: int = 4, init: float = 0.0):
    """A state-value table reading ``local_cell`` and ``option``."""
    return ValueOperator(OptionTable(n_options, n_cells, 1, init), in_keys=["local_cell", "option"])
