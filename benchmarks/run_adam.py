"""What per-run Adam costs: :class:`~torchrl_hrl.runs.RunAdam` against torch's fused Adam over
the same stacked option layers.

    python benchmarks/run_adam.py [--layers 500] [--runs 10]

The parameters are those of a separate-worker policy and critic on 8x8 and 16x16 (16 cells per
region, hidden 64): trunk ``[layers, 16, 64]`` and heads ``[layers, 64, 5]`` and ``[layers, 64,
1]``, with biases; each layer owned by one of ``--runs`` runs. Times the median of 20 steps
(after warm-up) of:

- ``RunAdam.step`` with every run stepping and clipping (per-run norms, each stepping row of
  each tensor handed to torch's fused kernel with its run's count);
- torch's fused Adam (``torch.optim.Adam(fused=True)``, one kernel over every tensor), which
  has one step count per tensor and steps every row: what the batched learner cannot use as it
  is, since it would couple the runs;
- the fused kernel through torch's functional ``torch.optim.adam.adam`` over a view of every
  layer, each with its own count: its per-tensor Python work (grouping the tensors, adding one
  to each count) is what ``RunAdam`` skips by calling the kernel itself.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from machine_info import describe_machine
from torch.optim.adam import adam

from torchrl_hrl.runs import RunAdam


def median_ms(step, repeats: int = 20) -> float:
    for _ in range(3):
        step()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        step()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--layers", type=int, default=500)
    parser.add_argument("--runs", type=int, default=10)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(describe_machine())
    layers = args.layers
    shapes = [(layers, 16, 64), (layers, 64), (layers, 64, 5), (layers, 5)]
    shapes += [(layers, 16, 64), (layers, 64), (layers, 64, 1), (layers, 1)]

    def parameters() -> list[torch.nn.Parameter]:
        made = [torch.nn.Parameter(torch.randn(shape)) for shape in shapes]
        for parameter in made:
            parameter.grad = torch.randn_like(parameter)
        return made

    owner = torch.arange(layers) % args.runs
    run_params = parameters()
    run_adam = RunAdam(run_params, lambda parameter: owner, runs=args.runs)
    stepping = torch.ones(args.runs, dtype=torch.bool)
    fused_params = parameters()
    fused = torch.optim.Adam(fused_params, fused=True)
    row_params = parameters()
    rows = [parameter.data[i] for parameter in row_params for i in range(layers)]
    grads = [parameter.grad[i] for parameter in row_params for i in range(layers)]
    moments = [torch.zeros_like(row) for row in rows]
    squares = [torch.zeros_like(row) for row in rows]
    counts = [torch.tensor(0.0) for _ in rows]
    settings = {"beta1": 0.9, "beta2": 0.999, "lr": 7e-4, "weight_decay": 0.0, "eps": 1e-8}

    def per_row() -> None:
        adam(rows, grads, moments, squares, [], counts, fused=True, amsgrad=False,
             maximize=False, **settings)  # fmt: skip

    timings = {
        "RunAdam.step (per-run counts, masks, clipping)": median_ms(
            lambda: run_adam.step(stepping, max_norm=0.5)
        ),
        "torch fused Adam, whole tensors (one count per tensor)": median_ms(fused.step),
        "torch fused Adam, one view per layer (a count per layer)": median_ms(per_row),
    }
    print(f"\n{layers} option layers of {args.runs} runs, 8 parameter tensors\n")
    print("| step | ms |")
    print("|---|---|")
    for name, ms in timings.items():
        print(f"| {name} | {ms:.2f} |")


if __name__ == "__main__":
    main()
