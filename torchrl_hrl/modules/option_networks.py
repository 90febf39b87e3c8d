"""Networks whose weights are stacked over options and gathered by option id.

Every option's (or every trunk's) layer lives in one parameter tensor ``[count, in, out]``; a
batch of inputs, each with its own option id, goes through one batched matmul. Shapes never
change when options are discovered, so optimisers and checkpoints see the same parameters all run.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn
from torch.nn.functional import embedding


class StackedLinear(nn.Module):
    """``count`` independent linear layers ``in_features -> out_features`` in one tensor.

    ``forward(x, index)`` applies layer ``index[n]`` to row ``x[n]``. An integer ``x`` of shape
    ``[N, k]`` stands for the multi-hot input with ones at those ``k`` positions: the layer then
    adds ``k`` gathered weight rows instead of gathering whole matrices and multiplying by mostly
    zeros (same result, same gradient, far less memory traffic). Each layer is initialised like
    ``nn.Linear`` (uniform in ``+-1/sqrt(in_features)``). Rows of layers absent from ``index`` get
    exactly zero gradient.

    Examples:
        >>> layer = StackedLinear(count=3, in_features=2, out_features=5)
        >>> layer(torch.ones(4, 2), torch.tensor([0, 2, 2, 1])).shape
        torch.Size([4, 5])
        >>> dense = layer(torch.tensor([[0.0, 1.0]]), torch.tensor([2]))
        >>> torch.allclose(dense, layer(torch.tensor([[1]]), torch.tensor([2])))
        True
    """

    def __init__(self, *, count: int, in_features: int, out_features: int) -> None:
        super().__init__()
        bound = 1.0 / math.sqrt(in_features)
        weight = torch.empty(count, in_features, out_features).uniform_(-bound, bound)
        self.weight = nn.Parameter(weight)
        self.bias = nn.Parameter(torch.empty(count, out_features).uniform_(-bound, bound))

    @property
    def parameters_per_layer(self) -> int:
        """Parameters of one of the stacked layers."""
        return self.weight[0].numel() + self.bias[0].numel()

    def forward(self, x: Tensor, index: Tensor) -> Tensor:
        bias = self.bias.index_select(0, index)
        if not x.is_floating_point():
            count, in_features, out_features = self.weight.shape
            rows = index.unsqueeze(-1) * in_features + x
            table = self.weight.view(count * in_features, out_features)
            return embedding(rows, table).sum(1) + bias
        weight = self.weight.index_select(0, index)
        return torch.matmul(x.unsqueeze(1), weight).squeeze(1) + bias


class StackedMLP(nn.Module):
    """A ReLU MLP of stacked layers: ``forward(x, index)`` runs MLP ``index[n]`` on ``x[n]``.

    ``sizes`` are the layer widths, input first; ``x`` may be multi-hot positions as in
    :class:`StackedLinear`. ``activate_output`` applies ReLU after the last layer too (for a trunk
    feeding heads).
    """

    def __init__(self, *, count: int, sizes: list[int], activate_output: bool) -> None:
        super().__init__()
        self.layers = nn.ModuleList(
            StackedLinear(count=count, in_features=n_in, out_features=n_out)
            for n_in, n_out in zip(sizes[:-1], sizes[1:])
        )
        self.activate_output = activate_output

    @property
    def parameters_per_network(self) -> int:
        """Parameters of one of the stacked MLPs."""
        return sum(layer.parameters_per_layer for layer in self.layers)

    def forward(self, x: Tensor, index: Tensor) -> Tensor:
        last = len(self.layers) - 1
        for position, layer in enumerate(self.layers):
            x = layer(x, index)
            if position < last or self.activate_output:
                x = torch.relu(x)
        return x
