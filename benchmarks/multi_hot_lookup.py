"""The one-hot first layer of the option networks: ``embedding`` against ``index_select``.

    python benchmarks/multi_hot_lookup.py

:class:`~torchrl_hrl.options.StackedLinear` with ``multi_hot_input=True`` stores its weights as
one table of rows (``[layers * cells, hidden]``) and reads row ``layer * cells + cell`` of each
input. ``torch.nn.functional.embedding`` and ``Tensor.index_select`` read the same rows, and
their backward passes sum the same gradient rows in the same order (the script checks that the
two gradients are equal, bit for bit); the layer uses ``index_select``. Times the median of 300
calls (``run_adam.median_ms``), one torch thread, of the layer's forward without gradient
(acting) and of forward and backward (an update), with the bias gathered as the layer gathers
it. Shapes: 16 cells per region and 64 hidden units (8x8 and 16x16), ``layers`` option layers
held (about 10 runs of 8x8 and of 16x16), ``rows`` inputs (a collector step of 10 runs, a SIL
batch of 10 runs, an A2C batch of 10 runs). Prints the machine line and a Markdown table.
"""

from __future__ import annotations

import torch
from machine_info import describe_machine
from run_adam import median_ms
from torch.nn.functional import embedding

CELLS, HIDDEN = 16, 64
CASES = ((128, 160), (128, 640), (128, 6400), (512, 640), (512, 6400))


def median_us(call) -> float:
    return 1e3 * median_ms(call, repeats=300)


def time_case(layers: int, rows: int) -> str:
    """One table row: both lookups' forward and forward + backward microseconds."""
    weight = torch.randn(layers, CELLS, HIDDEN, requires_grad=True)
    bias = torch.randn(layers, HIDDEN, requires_grad=True)
    layer = torch.randint(0, layers, (rows,))
    position = (layer * CELLS + torch.randint(0, CELLS, (rows,))).unsqueeze(-1)
    table = weight.view(layers * CELLS, HIDDEN)
    upstream = torch.randn(rows, HIDDEN)

    def by_embedding() -> torch.Tensor:
        return embedding(position, table).squeeze(1) + bias.index_select(0, layer)

    def by_index_select() -> torch.Tensor:
        return table.index_select(0, position.reshape(-1)) + bias.index_select(0, layer)

    ways = (by_embedding, by_index_select)
    gradients = []
    for forward in ways:
        weight.grad = None
        forward().backward(upstream)
        gradients.append(weight.grad.clone())
    with torch.no_grad():
        acting = [median_us(forward) for forward in ways]
    updates = [median_us(lambda forward=forward: forward().backward(upstream)) for forward in ways]
    same = torch.equal(*gradients)
    return (
        f"| {layers} | {rows} | {acting[0]:.1f} | {acting[1]:.1f} | {updates[0]:.1f} "
        f"| {updates[1]:.1f} | {same} |"
    )


def main() -> None:
    torch.set_num_threads(1)
    print(describe_machine())
    print(
        "\n| layers | rows | forward, embedding us | forward, index_select us "
        "| forward + backward, embedding us | forward + backward, index_select us "
        "| same gradient |"
    )
    print("|---|---|---|---|---|---|---|")
    for layers, rows in CASES:
        print(time_case(layers, rows))


if __name__ == "__main__":
    main()
