"""Networks whose weights are stacked over options and gathered by option id.

Every option's (or every trunk's) layer lives in one parameter tensor ``[layers, ...]``. A batch
goes through them in one of two ways:

- ``forward(x, index)``: each row with its own layer, one broadcast product (or, for one-hot
  inputs, one lookup of weight rows);
- ``forward_blocks(x, index)``: a block of rows per layer, one batched matrix product. A caller
  whose inputs take few distinct values (one-hot cells) evaluates each option once on all of
  them and gathers, which for a large batch is fewer and cheaper operations than per row.

A stack holds only the layers in use and adds more at its end when asked (``hold``), each
starting from the values it would have had in a stack allocated whole, so that what an update
costs follows the options discovered, not the most there could be. The parameters stay the same
objects when they grow, so an optimiser keeps them; its state is fitted to the new rows.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn


class StackedLinear(nn.Module):
    """Up to ``count`` independent linear layers ``in_features -> out_features`` in one tensor.

    ``forward(x, index)`` applies layer ``index[n]`` to row ``x[n]`` as one broadcast product over
    weights gathered as ``[N, out, in]`` (``nn.Linear``'s layout), summed over ``in``.

    With ``multi_hot_input=True`` the input is an integer tensor ``[N, k]`` of the positions of
    the ones of a multi-hot vector (e.g. a one-hot cell): the layer adds ``k`` weight rows, stored
    as ``[count, in, out]`` so that they are one lookup of rows, instead of gathering whole
    matrices to multiply them by zeros (same result and gradient, far less memory traffic).

    ``forward_blocks(x, index)`` applies layer ``index[u]`` to every row of block ``x[u]``
    (``[U, D, in]``; for multi-hot input, ``[D, k]`` positions shared by all blocks, or ``None``
    for the ``in_features`` one-hot vectors in order), giving ``[U, D, out]``. ``index`` is a
    tensor of layer ids or a ``slice`` of them (the weights are then views, not copies).

    Only the first :attr:`held` layers are stored (``held=None``: all ``count``); :meth:`hold`
    adds (or drops) layers at the end. Whatever is held, layer ``j`` starts from the same values:
    row ``draw_offset + j`` of one uniform draw in ``+-1/sqrt(in_features)`` (``nn.Linear``'s
    initialisation) of ``[draw_offset + count, ...]`` weights, then biases, taken from torch's
    global generator at construction, which advances exactly as by that draw. So a run does not
    depend on when its layers were added, and ``draw_offset`` leading rows of the draw that no
    layer ever uses (the exploration options') are neither stored nor trained. The generator
    state is a buffer, so a loaded layer grows as the saved one would have. Rows of layers absent
    from ``index`` get exactly zero gradient.

    Examples:
        >>> import torch
        >>> from torchrl_hrl.options import StackedLinear
        >>> layer = StackedLinear(count=3, in_features=2, out_features=5)
        >>> layer(torch.ones(4, 2), torch.tensor([0, 2, 2, 1])).shape
        torch.Size([4, 5])
        >>> hot = StackedLinear(count=3, in_features=2, out_features=5, multi_hot_input=True)
        >>> hot(torch.tensor([[1], [0]]), torch.tensor([2, 2])).shape
        torch.Size([2, 5])
        >>> hot.forward_blocks(torch.tensor([[0], [1]]), torch.tensor([2, 0])).shape
        torch.Size([2, 2, 5])
        >>> grown = StackedLinear(count=3, in_features=2, out_features=5, held=1)
        >>> grown.hold(3), grown.held
        (True, 3)
    """

    def __init__(
        self,
        *,
        count: int,
        in_features: int,
        out_features: int,
        multi_hot_input: bool = False,
        held: int | None = None,
        draw_offset: int = 0,
    ) -> None:
        super().__init__()
        held = count if held is None else held
        if not 0 <= held <= count:
            raise ValueError(f"held must lie in [0, count={count}], got {held}.")
        self.multi_hot_input = multi_hot_input
        self.count, self.draw_offset = count, draw_offset
        self.in_features, self.out_features = in_features, out_features
        self.register_buffer("init_rng_state", torch.get_rng_state())
        weight, bias = self._draw(torch.default_generator)
        self.weight = nn.Parameter(weight[draw_offset : draw_offset + held].clone())
        self.bias = nn.Parameter(bias[draw_offset : draw_offset + held].clone())

    def _draw(self, generator: torch.Generator) -> tuple[Tensor, Tensor]:
        """The whole initial draw, weights then biases, ``[draw_offset + count, ...]``."""
        rows, bound = self.draw_offset + self.count, 1.0 / math.sqrt(self.in_features)
        shape = (
            (self.in_features, self.out_features)
            if self.multi_hot_input
            else (self.out_features, self.in_features)
        )
        weight = torch.empty(rows, *shape).uniform_(-bound, bound, generator=generator)
        bias = torch.empty(rows, self.out_features).uniform_(-bound, bound, generator=generator)
        return weight, bias

    @property
    def held(self) -> int:
        """Layers stored now (ids ``0 .. held - 1``)."""
        return self.weight.shape[0]

    @property
    def parameters_per_layer(self) -> int:
        """Parameters of one of the stacked layers."""
        return self.in_features * self.out_features + self.out_features

    def hold(self, layers: int) -> bool:
        """Store exactly ``layers`` layers: new ones start from their initial values, dropped
        ones are lost. The parameters stay the same ``nn.Parameter`` objects, each swapped onto a
        new tensor (``torch.utils.swap_tensors``, gradient cleared), so optimisers and modules
        holding them follow, but an optimiser's state must be fitted (:meth:`fit_rows`). A
        graph built before stays on the old tensors: a later graph's backward works, and a
        backward through the earlier one raises rather than write a gradient of the old shape.
        Returns whether the count changed."""
        if not 0 <= layers <= self.count:
            raise ValueError(f"layers must lie in [0, count={self.count}], got {layers}.")
        held = self.held
        if layers == held:
            return False
        if layers > held and self.shared:
            raise RuntimeError(
                f"{type(self).__name__} cannot grow from {held} to {layers} layers: its weights "
                "are shared with another process (a multi-process collector maps them at their "
                "size), whose copy would keep the old ones; build the workers of a policy shared "
                "with other processes with WorkerConfig(option_storage='full') or 'auto'."
            )
        if layers < held:
            weight, bias = self.weight.data[:layers].clone(), self.bias.data[:layers].clone()
        else:
            generator = torch.Generator()
            generator.set_state(self.init_rng_state.cpu())
            new = slice(self.draw_offset + held, self.draw_offset + layers)
            drawn_weight, drawn_bias = (
                t[new].to(self.weight.device) for t in self._draw(generator)
            )
            weight = torch.cat([self.weight.data, drawn_weight])
            bias = torch.cat([self.bias.data, drawn_bias])
        for parameter, data in ((self.weight, weight), (self.bias, bias)):
            # A new tensor behind the same Parameter object, which optimisers and the losses
            # keep. Replacing ``.data`` instead would keep autograd's accumulator of the old
            # shape while any graph built before holds it, and the next backward would fail
            # on the shape; a graph built before the growth keeps the old tensor.
            torch.utils.swap_tensors(parameter, nn.Parameter(data, parameter.requires_grad))
        return True

    @property
    def shared(self) -> bool:
        """Whether the weights are shared with another process: in CPU shared memory (torchrl's
        shared-memory weight sync maps them there), or pickled with its parameters on the meta
        device (the stateless copy a multi-process collector sends its workers, whose weights
        travel apart at their shapes of that moment)."""
        in_shared_memory = self.weight.device.type == "cpu" and self.weight.is_shared()
        return in_shared_memory or self.__dict__.get("_sent_stateless", False)

    def __getstate__(self) -> dict:
        if self.weight.is_meta:
            self._sent_stateless = True
        return super().__getstate__()

    def in_layout(self, saved: Tensor) -> Tensor:
        """A saved tensor of rows (a parameter, an optimiser moment) in this layout: one of
        ``draw_offset + count`` rows is of the layout before layers were held on demand, whose
        first ``draw_offset`` rows (never trained) are not stored any more."""
        if self.draw_offset and saved.shape[0] == self.draw_offset + self.count:
            return saved[self.draw_offset :]
        return saved

    def fit_rows(self, state: Tensor) -> Tensor:
        """``state`` (a tensor shaped like a parameter's rows, e.g. an Adam moment) in this
        layout with as many rows as the layers held: rows past them dropped, missing ones zeros
        (the state of a layer never trained)."""
        state = self.in_layout(state)
        held, rows = self.held, state.shape[0]
        if rows == held:
            return state
        if rows > held:
            return state[:held]
        return torch.cat([state, state.new_zeros(held - rows, *state.shape[1:])])

    def _load_from_state_dict(self, state_dict, prefix, local_metadata, strict, missing, *rest):
        # hold the saved layers first: the load then copies values of matching shapes
        weight_key, bias_key = prefix + "weight", prefix + "bias"
        if weight_key in state_dict and bias_key in state_dict:
            for key in (weight_key, bias_key):
                state_dict[key] = self.in_layout(state_dict[key])
            self.hold(min(state_dict[weight_key].shape[0], self.count))
        rng_key = prefix + "init_rng_state"
        super()._load_from_state_dict(state_dict, prefix, local_metadata, strict, missing, *rest)
        if rng_key not in state_dict and rng_key in missing:  # saved before it was kept
            missing.remove(rng_key)

    def forward(self, x: Tensor, index: Tensor) -> Tensor:
        bias = self.bias.index_select(0, index)
        if self.multi_hot_input:
            count, in_features, out_features = self.weight.shape
            rows = index.unsqueeze(-1) * in_features + x
            table = self.weight.view(count * in_features, out_features)
            # index_select, not embedding: the same rows and the same gradient, summed in the
            # same order, and forward and backward cost 5-50% less, by shape and run
            # (benchmarks/multi_hot_lookup.py; docs/BENCHMARKS.md, "Seeds in one process")
            picked = table.index_select(0, rows.reshape(-1))
            # one hot position (the cell alone) is a row, no sum needed (a third less time)
            if rows.shape[1] == 1:
                return picked + bias
            return picked.view(*rows.shape, out_features).sum(1) + bias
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
    ``index[u]`` on every row of block ``u``, as :meth:`StackedLinear.forward_blocks`. ``held``,
    ``draw_offset``, :meth:`hold` and :meth:`fit_optimizer_state`: the layers stored on demand,
    as :class:`StackedLinear`'s, the same for every layer.
    """

    def __init__(
        self,
        *,
        count: int,
        sizes: list[int],
        activate_output: bool,
        multi_hot_input: bool = False,
        held: int | None = None,
        draw_offset: int = 0,
    ) -> None:
        super().__init__()
        self.layers = nn.ModuleList(
            StackedLinear(
                count=count,
                in_features=n_in,
                out_features=n_out,
                multi_hot_input=multi_hot_input and position == 0,
                held=held,
                draw_offset=draw_offset,
            )
            for position, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:]))
        )
        self.activate_output = activate_output

    @property
    def held(self) -> int:
        """MLPs stored now."""
        return self.layers[0].held

    def hold(self, networks: int) -> bool:
        """Store exactly ``networks`` MLPs (:meth:`StackedLinear.hold`); whether that changed."""
        return any([layer.hold(networks) for layer in self.layers])

    def fit_optimizer_state(self, optimizer: torch.optim.Optimizer) -> None:
        """Gives every state tensor of ``optimizer`` shaped like one of these parameters' rows as
        many rows as the parameter (:meth:`StackedLinear.fit_rows`), after :meth:`hold` or a
        load."""
        for layer, state, name, value in self._row_states(optimizer):
            state[name] = layer.fit_rows(value)

    def optimizer_rows(self, optimizer: torch.optim.Optimizer) -> int:
        """The most rows of ``optimizer``'s state of these parameters, in this layout (0: none)."""
        return max(
            (layer.in_layout(value).shape[0] for layer, *_, value in self._row_states(optimizer)),
            default=0,
        )

    def _row_states(self, optimizer: torch.optim.Optimizer):
        """``(layer, state, name, value)`` of every state tensor of ``optimizer`` that has a
        row per layer of one of these parameters (an Adam moment; not its step count)."""
        for layer in self.layers:
            for parameter in (layer.weight, layer.bias):
                state = optimizer.state.get(parameter, {})
                for name, value in list(state.items()):
                    if (
                        isinstance(value, Tensor)
                        and value.ndim == parameter.ndim
                        and value.shape[1:] == parameter.shape[1:]
                    ):
                        yield layer, state, name, value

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
