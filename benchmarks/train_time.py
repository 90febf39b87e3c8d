"""Wall time of whole training runs, both worker architectures side by side.

    python benchmarks/train_time.py                  # 8x8 and 16x16, 1000 episodes, 3 repeats
    python benchmarks/train_time.py --sizes 8 --repeats 1 --episodes 200   # quick look

Runs are interleaved (separate, multihead, separate, ...) so both architectures see the same
machine load; each repeat uses seed = repeat index. The figure is the trainer's own wall time
(collection and updates, without interpreter start-up), median over repeats, one torch thread.
Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile

import torch
from machine_info import describe_machine

from torchrl_hrl.experiment import (
    HRLTrainer,
    KDTEnvConfig,
    TrainConfig,
)

ARCHITECTURES = ("separate", "multihead")


def run_once(size: int, architecture: str, seed: int, episodes: int) -> dict:
    config = TrainConfig(episodes=episodes, seed=seed, checkpoint_every=0)
    defaults = KDTEnvConfig()
    config.env = KDTEnvConfig(size=size, num_envs=defaults.num_envs if size == 8 else 32)
    config.worker.architecture = architecture
    config.logger.progress = False
    config.logger.backend = "none"
    with tempfile.TemporaryDirectory() as run_dir:
        return HRLTrainer.from_config(config, run_dir).train()


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--sizes", type=int, nargs="+", default=[8, 16])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--episodes", type=int, default=1000)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(describe_machine())
    print(f"{args.episodes} episodes, {args.repeats} repeats\n")
    print(
        "| grid | architecture | wall s (median) | min | max | env steps/s | multihead / separate |"
    )
    print("|---|---|---|---|---|---|---|")
    for size in args.sizes:
        results = {arch: [] for arch in ARCHITECTURES}
        for repeat in range(args.repeats):
            for arch in ARCHITECTURES:
                results[arch].append(run_once(size, arch, repeat, args.episodes))
        medians = {a: statistics.median(r["wall_s"] for r in results[a]) for a in ARCHITECTURES}
        for arch in ARCHITECTURES:
            walls = [r["wall_s"] for r in results[arch]]
            rate = statistics.median(r["env_steps"] / r["wall_s"] for r in results[arch])
            ratio = (
                f"{medians['multihead'] / medians['separate']:.2f}" if arch == "multihead" else ""
            )
            print(
                f"| {size}x{size} | {arch} | {medians[arch]:.1f} | {min(walls):.1f} | "
                f"{max(walls):.1f} | {rate:,.0f} | {ratio} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
