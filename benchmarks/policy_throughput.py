"""Collector frames per second with the hierarchical policy (manager + option workers).

Runs ``torchrl.collectors.Collector`` over the batched Key-Door-Treasure env with the training
stack of the trainer's ``build_agent`` (compression, option termination, primer,
``HierarchicalPolicy``) for B = 64, 256, 1024,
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

from torchrl_hrl.modules import WorkerConfig
from torchrl_hrl.trainers.agent import build_agent
from torchrl_hrl.trainers.config import EnvConfig, TrainConfig

BATCH_SIZES = (64, 256, 1024)
ARCHITECTURES = ("separate", "multihead")
SIZES = (8, 16)


def make_collector(*, size: int, architecture: str, batch: int, steps: int, batches: int):
    """The training stack of ``recipes/train.py`` (env, compression, options, policy)."""
    config = TrainConfig(env=EnvConfig(size=size), worker=WorkerConfig(architecture=architecture))
    agent = build_agent(config, num_envs=batch)
    return Collector(
        agent.env,
        agent.policy,
        frames_per_batch=batch * steps,
        total_frames=batch * steps * batches,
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
