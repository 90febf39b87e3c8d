"""Networks whose weights are stacked over options and gathered by option id.

Every option's (or every trunk's) layer lives in one parameter tensor ``[count, ...]``. A batch
goes through them in one of two ways:

- ``forward(x, index)``: each row with its own layer, one broadcast product (or, for one-hot
  inputs, one lookup of weight rows);
- ``forward_blocks(x, index)``: a block of rows per layer, one batched matrix product. A caller
  whose inputs take few distinct values (one-hot cells) evaluates each option once on all of
  them and gathers, which for a large batch is fewer and cheaper operations than per row.

Shapes never change when options are discovered, so optimisers and checkpoints see the same
parameters all run.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn
from torch.nn.functional import embedding


class StackedLinear(nn.Module):
    """``count`` independent linear layers ``in_features -> out_features`` in one tensor.

    ``forward(x, index)`` applies layer ``index[n]`` to row ``x[n]`` as one broadcast product over
    weights gathered as ``[N, out, in]`` (``nn.Linear``'s layout), summed over ``in``.

    With ``multi_hot_input=True`` the input is an integer tensor ``[N, k]`` of the positions of
    the ones of a multi-hot vector (e.g. a one-hot cell): the layer adds ``k`` weight rows, stored
    as ``[count, in, out]`` so that they are one ``embedding`` lookup, instead of gathering whole
    matrices to multiply them by zeros (same result and gradient, far less memory traffic).

    ``forward_blocks(x, index)`` applies layer ``index[u]`` to every row of block ``x[u]``
    (``[U, D, in]``; for multi-hot input, ``[D, k]`` positions shared by all blocks, or ``None``
    for the ``in_features`` one-hot vectors in order), giving ``[U, D, out]``. ``index`` is a
    tensor of layer ids or a ``slice`` of them (the weights are then views, not copies).

    Each layer is initialised like ``nn.Linear`` (uniform in ``+-1/sqrt(in_features)``). Rows of
    layers absent from ``index`` get exactly zero gradient.

    Examples:
        >>> import torch
        >>> from torchrl_hrl.modules import StackedLinear
        >>> layer = StackedLinear(count=3, in_features=2, out_features=5)
        >>> layer(torch.ones(4, 2), torch.tensor([0, 2, 2, 1])).shape
        torch.Size([4, 5])
        >>> hot = StackedLinear(count=3, in_features=2, out_features=5, multi_hot_input=True)
        >>> hot(torch.tensor([[1], [0]]), torch.tensor([2, 2])).shape
        torch.Size([2, 5])
        >>> hot.forward_blocks(torch.tensor([[0], [1]]), torch.tensor([2, 0])).shape
        torch.Size([2, 2, 5])
    """

    def __init__(
        self, *, count: int, in_features: int, out_features: int, multi_hot_input: bool = False
    ) -> None:
        super().__init__()
        self.multi_hot_input = multi_hot_input
        shape = (in_features, out_features) if multi_hot_input else (out_features, in_features)
        bound = 1.0 / math.sqrt(in_features)
        self.weight = nn.Parameter(torch.empty(count, *shape).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(count, out_features).uniform_(-bound, bound))

    @property
    def parameters_per_layer(self) -> int:
        """Parameters of one of the stacked layers."""
        return self.weight[0].numel() + self.bias[0].numel()

    def forward(self, x: Tensor, index: Tensor) -> Tensor:
        bias = self.bias.index_select(0, index)
        if self.multi_hot_input:
            count, in_features, out_features = self.weight.shape
            rows = index.unsqueeze(-1) * in_features + x
            table = self.weight.view(count * in_features, out_features)
            picked = embedding(rows, table)
            # one hot position (the cell alone) is a row, no sum needed (a third less time)
            return (picked.squeeze(1) if picked.shape[1] == 1 else picked.sum(1)) + bias
        weight = self.weight.index_select(0, index)
        # A broadcast product and a sum, not bmm: MKL's bmm on [N, out, in] x [N, in, 1] runs
        # N tiny matrix-vector products and its backward is 2-3x slower than this one.
        return (weight * x.unsqueeze(1)).sum(-1) + bias

    def forward_blocks(self, x: Tensor | None, index: Tensor | slice) -> Tensor:
        if isinstance(index, slice):
            bias, weight = self.bias[index].unsqueeze(1), self.weight[index]
        else:  # index_select: faster than advanced indexing, forward and backward
            bias = self.bias.index_select(0, index).unsqueeze(1)
            weight = self.weight.index_select(0, index)
        if not self.multi_hot_input:
            return torch.baddbmm(bias, x, weight.transpose(1, 2))
        if x is None:  # the one-hot vector of every input position, in order: the rows
            return weight + bias
        blocks, _, out_features = weight.shape
        rows, hot = x.shape
        picked = weight.index_select(1, x.reshape(-1)).view(blocks, rows, hot, out_features)
        return picked.sum(2) + bias


class StackedMLP(nn.Module):
    """A ReLU MLP of stacked layers: ``forward(x, index)`` runs MLP ``index[n]`` on ``x[n]``.

    ``sizes`` are the layer widths, input first. ``multi_hot_input`` makes the first layer read
    multi-hot positions (see :class:`StackedLinear`). ``activate_output`` applies ReLU after the
    last layer too (for a trunk feeding heads). ``forward_blocks(x, index)`` runs MLP
    ``index[u]`` on every row of block ``u``, as :meth:`StackedLinear.forward_blocks`.
    """

    def __init__(
        self,
        *,
        count: int,
        sizes: list[int],
        activate_output: bool,
        multi_hot_input: bool = False,
    ) -> None:
        super().__init__()
        self.layers = nn.ModuleList(
            StackedLinear(
                count=count,
                in_features=n_in,
                out_features=n_out,
                multi_hot_input=multi_hot_input and position == 0,
            )
            for position, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:]))
        )
        self.activate_output = activate_output

    @property
    def parameters_per_network(self) -> int:
        """Parameters of one of the stacked MLPs."""
        return sum(layer.parameters_per_layer for layer in self.layers)

    def forward(self, x: Tensor, index: Tensor) -> Tensor:
        return self._run(x, index, blocks=False)

    def forward_blocks(self, x: Tensor | None, index: Tensor | slice) -> Tensor:
        return self._run(x, index, blocks=True)

    def _run(self, x: Tensor | None, index: Tensor | slice, *, blocks: bool) -> Tensor:
        last = len(self.layers) - 1
        for position, layer in enumerate(self.layers):
            x = layer.forward_blocks(x, index) if blocks else layer(x, index)
            if position < last or self.activate_output:
                x = torch.relu(x)
        return x
