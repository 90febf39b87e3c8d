"""Collector frames per second with the hierarchical policy (manager + option workers).

Runs ``torchrl.collectors.Collector`` over the batched Key-Door-Treasure env with the full option
stack (compression, option termination, primer, ``HierarchicalPolicy``) for B = 64, 256, 1024,
both worker architectures, 8x8 and 16x16, one torch thread, and prints a Markdown table of the
median of 5 runs. Only acting is timed (no learning step). ``--quick`` runs a short check.

    python benchmarks/policy_throughput.py [--quick]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from torchrl.collectors import Collector
from torchrl.envs import Compose, InitTracker, TransformedEnv

from torchrl_hrl.envs import KeyDoorTreasureEnv, RegionCompression
from torchrl_hrl.modules import (
    HierarchicalPolicy,
    OptionRegistry,
    OptionTermination,
    OptionWorkers,
    TabularManager,
    WorkerConfig,
)

BATCH_SIZES = (64, 256, 1024)
ARCHITECTURES = ("separate", "multihead")
SIZES = (8, 16)


def make_collector(*, size: int, architecture: str, batch: int, steps: int, batches: int):
    compression = RegionCompression(size=size, region_size=4)
    registry = OptionRegistry(num_regions=compression.num_regions, capacity=128)
    workers = OptionWorkers(
        registry,
        WorkerConfig(architecture=architecture),
        num_cells=compression.cells_per_region,
        num_actions=4,
    )
    policy = HierarchicalPolicy(TabularManager(registry), workers.actor)
    env = TransformedEnv(
        KeyDoorTreasureEnv(size=size, batch_size=(batch,), seed=0),
        Compose(
            compression,
            InitTracker(),
            policy.primer(batch_size=(batch,)),
            OptionTermination(registry),
        ),
    )
    return Collector(
        env, policy, frames_per_batch=batch * steps, total_frames=batch * steps * batches
    )


def frames_per_second(*, size: int, architecture: str, batch: int, steps: int, batches: int):
    """Frames per second of one collector run, its first (warm-up) batch excluded."""
    collector = make_collector(
        size=size, architecture=architecture, batch=batch, steps=steps, batches=batches + 1
    )
    iterator = iter(collector)
    next(iterator)
    start = time.perf_counter()
    frames = sum(batch_td.numel() for batch_td in iterator)
    elapsed = time.perf_counter() - start
    collector.shutdown()
    return frames / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one short run per setting")
    args = parser.parse_args()
    torch.set_num_threads(1)
    repeats, steps, batches = (1, 8, 2) if args.quick else (5, 32, 4)

    print(f"| grid | architecture | B | frames/s (median of {repeats}) |")
    print("|---|---|---|---|")
    for size in SIZES:
        for architecture in ARCHITECTURES:
            for batch in BATCH_SIZES:
                runs = [
                    frames_per_second(
                        size=size,
                        architecture=architecture,
                        batch=batch,
                        steps=steps,
                        batches=batches,
                    )
                    for _ in range(repeats)
                ]
                median = statistics.median(runs)
                print(f"| {size}x{size} | {architecture} | {batch} | {median:,.0f} |", flush=True)


if __name__ == "__main__":
    main()
