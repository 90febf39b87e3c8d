"""The start-up and per-batch costs of runs, next to the estimate preflight makes of them.

For each config (overrides as on the recipe's command line, one quoted argument per config)
it builds the run (``Trainer.from_config``, timed: the start-up, the collector's workers
included), trains ``--batches`` batches (each timed after the first, whose time holds the
first call's set-up) and prints them next to
:func:`torchrl_hrl.experiment.preflight.estimate_time`, whose constants these figures
calibrate. One torch thread, as the recipe.

    python benchmarks/preflight_costs.py [--batches 4] "env.size=32" "worker.hidden=4096" \\
        "collector.kind=multisync collector.workers=8 env.num_envs=16"
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time

import torch
from hydra import compose, initialize_config_dir
from machine_info import describe_machine, load_average

from torchrl_hrl.experiment import Trainer
from torchrl_hrl.experiment.cli.command_line import CONFIG_DIR, validated_config
from torchrl_hrl.experiment.cli.config_store import register_configs
from torchrl_hrl.experiment.preflight import estimate_time


def measure(overrides: list[str], batches: int) -> dict[str, float]:
    """Start-up seconds and the median seconds of a batch (after the first) of one config."""
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        config = validated_config(compose(config_name="train", overrides=overrides))
    config.logger.progress = False
    config.checkpoint_every = 0
    config.episodes = None
    config.budget.env_steps = batches * config.env.num_envs * config.collector.steps_per_batch
    estimate = estimate_time(config)
    with tempfile.TemporaryDirectory() as run_dir:
        start = time.perf_counter()
        trainer = Trainer.from_config(config, run_dir)
        built = time.perf_counter()
        ends = []
        trainer.register_op("post_steps_log", lambda figures: ends.append(time.perf_counter()))
        trainer.train()
    times = [b - a for a, b in zip(ends, ends[1:])]
    return {
        "start_s": built - start,
        "first_batch_s": ends[0] - built,
        "batch_s": statistics.median(times) if times else float("nan"),
        "estimated_start_s": estimate.start_s,
        "estimated_batch_s": estimate.batch_s,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("configs", nargs="+", help="one quoted string of overrides per config")
    parser.add_argument("--batches", type=int, default=4)
    args = parser.parse_args()
    torch.set_num_threads(1)
    register_configs()
    print(describe_machine(), f"load {load_average()}")
    print("| config | start s (estimate) | first batch s | batch s (estimate) |")
    print("|---|---|---|---|")
    for text in args.configs:
        figures = measure(text.split(), args.batches)
        print(
            f"| `{text}` | {figures['start_s']:.1f} ({figures['estimated_start_s']:.1f}) | "
            f"{figures['first_batch_s']:.2f} | {figures['batch_s']:.3f} "
            f"({figures['estimated_batch_s']:.3f}) |",
            flush=True,
        )


if __name__ == "__main__":
    main()
