"""Cost per env step as the grid, and with it the option count, grows: both architectures.

    python benchmarks/scaling.py                       # 8, 16, 24, 32, 48; about 6-9 minutes
    python benchmarks/scaling.py --sizes 8 32 --warmup-batches 50 --timed-batches 50  # a look
    python benchmarks/scaling.py --option-storage on_demand full  # against the whole capacity

Every run is a default Key-Door-Treasure run (``TrainConfig``, seed 0, connected compression
over 4x4 blocks) at one grid size, with the same ``--num-envs`` grids at every size so that a
batch holds the same env steps everywhere and only the grid and its options differ. It trains
``--warmup-batches`` learning batches (options are discovered, the SIL buffer fills, epsilon
has decayed), then ``--timed-batches`` more, timed from the end of the last warm-up batch's
learning to the end of the last batch's (collection and learning both count, the final
checkpoint does not). Sizes run one after the other, the two architectures (and the
``--option-storage`` values, ``worker.option_storage``) interleaved, each run in a fresh process
on one torch thread.

``--rounds`` repeats the whole set, interleaved, since one run's figure moves by 10-15% on a
shared machine. Prints a Markdown table of every run (wall s, env steps and us per env step of
the timed batches; the same in this process's CPU time, which on a machine shared with other
jobs leaves out the waits for a core; the options at the timed batches' start and end; the
layers each per-option stack holds at the end and the registry's capacity; the workers'
parameters and Adam moments in MB), a table of the medians over rounds and their ratio to the
first size's, and, last,
``cpu_us_per_step_ratio_32_vs_8 ...`` and ``us_per_step_ratio_32_vs_8 separate=<x>
multihead=<y>`` (wall, ratios of medians), of the first ``--option-storage``.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import torch
from machine_info import describe_machine, load_average

from torchrl_hrl.experiment import (
    BudgetConfig,
    CollectorConfig,
    HRLTrainer,
    KDTEnvConfig,
    TrainConfig,
)
from torchrl_hrl.options.workers import OPTION_STORAGES

ARCHITECTURES = ("separate", "multihead")


class BatchClock:
    """The run's updater, with the time at the end of each learning batch recorded: the
    trainer's own loop is timed batch by batch, whatever the episodes do (on big grids every
    grid's episode ends together, at truncation, dozens of batches apart)."""

    def __init__(self, updater) -> None:
        self.updater = updater
        self.ends: list[float] = []
        self.cpu_ends: list[float] = []
        self.options: list[int] = []

    def learn(self, batch, *, episodes: int) -> dict[str, float]:
        figures = self.updater.learn(batch, episodes=episodes)
        self.ends.append(time.perf_counter())
        self.cpu_ends.append(time.process_time())
        self.options.append(self.updater.agent.registry.num_options)
        return figures

    def __getattr__(self, name: str):
        return getattr(self.updater, name)


def timed_run(size: int, architecture: str, storage: str, args: argparse.Namespace) -> dict:
    """One run of ``warmup + timed`` batches; the timed batches' figures."""
    torch.set_num_threads(1)
    frames = args.num_envs * CollectorConfig().steps_per_batch  # env steps of one batch
    config = TrainConfig(
        env=KDTEnvConfig(size=size, num_envs=args.num_envs),
        budget=BudgetConfig(env_steps=(args.warmup_batches + args.timed_batches) * frames),
        episodes=None,
        seed=0,
        checkpoint_every=0,
    )
    config.worker.architecture = architecture
    config.worker.option_storage = storage
    config.logger.progress = False
    config.logger.backend = "none"
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = HRLTrainer.from_config(config, run_dir)
        clock = trainer.updater = BatchClock(trainer.updater)
        start = time.perf_counter()
        trainer.train()
        run_s = time.perf_counter() - start
        capacity = clock.agent.registry.capacity
        layers = clock.agent.workers.layers_held
        worker_bytes = sum(
            tensor.numel() * tensor.element_size()
            for parameter in clock.agent.workers.parameters()
            for tensor in (parameter, *clock.optimizer.state[parameter].values())
        )
    # the window: from the end of the last warm-up batch to the end of the last batch
    last_warmup = args.warmup_batches - 1
    wall = clock.ends[-1] - clock.ends[last_warmup]
    cpu = clock.cpu_ends[-1] - clock.cpu_ends[last_warmup]
    steps = args.timed_batches * frames
    return {
        "wall_s": wall,
        "env_steps": steps,
        "us_per_step": 1e6 * wall / steps,
        "cpu_us_per_step": 1e6 * cpu / steps,
        "options": f"{clock.options[args.warmup_batches - 1]}-{clock.options[-1]}",
        "layers": layers,
        "worker_mb": worker_bytes / 2**20,
        "capacity": capacity,
        "run_s": run_s,
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--sizes", type=int, nargs="+", default=[8, 16, 24, 32, 48])
    parser.add_argument("--num-envs", type=int, default=32, help="grids of every run")
    parser.add_argument("--warmup-batches", type=int, default=150, help="untimed batches first")
    parser.add_argument("--timed-batches", type=int, default=150, help="batches timed after")
    parser.add_argument(
        "--option-storage",
        nargs="+",
        default=["on_demand"],
        choices=[storage for storage in OPTION_STORAGES if storage != "auto"],
        help="worker.option_storage values to run; the first gives the last lines",
    )
    parser.add_argument(
        "--rounds",
        type=int,
        default=1,
        help="times the whole set of runs is repeated; figures are medians over rounds",
    )
    args = parser.parse_args()
    if args.rounds < 1:
        parser.error(f"--rounds must be >= 1, got {args.rounds}")
    torch.set_num_threads(1)
    print(describe_machine())
    print(
        f"{args.num_envs} grids, {args.warmup_batches} warm-up + {args.timed_batches} timed "
        f"batches per run, seed 0, {args.rounds} round(s)\n"
    )
    print(
        "| round | grid | architecture | option storage | wall s | env steps | us per env step "
        "| CPU us per env step | options | layers held | capacity | worker MB | run s |"
    )
    print("|---:|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    runs = [
        (size, architecture, storage)
        for size in args.sizes
        for architecture in ARCHITECTURES
        for storage in args.option_storage
    ]
    results: dict[tuple[int, str, str], list[dict]] = {run: [] for run in runs}
    # every run in a fresh process, one at a time: in one process a run's cost depended on the
    # runs before it (what the allocator and the caches kept), by up to 15%
    processes = ProcessPoolExecutor(1, mp_context=get_context("spawn"), max_tasks_per_child=1)
    for round_ in range(1, args.rounds + 1):
        for run in runs:
            result = processes.submit(timed_run, *run, args).result()
            results[run].append(result)
            size, architecture, storage = run
            print(
                f"| {round_} | {size}x{size} | {architecture} | {storage} | "
                f"{result['wall_s']:.1f} | {result['env_steps']:,} | "
                f"{result['us_per_step']:.0f} | {result['cpu_us_per_step']:.0f} | "
                f"{result['options']} | {result['layers']} | {result['capacity']} | "
                f"{result['worker_mb']:.1f} | {result['run_s']:.1f} |",
                flush=True,
            )
    processes.shutdown()
    print(f"\nload average {load_average()} at the end\n")

    def median(run: tuple[int, str, str], figure: str) -> float:
        return statistics.median(result[figure] for result in results[run])

    print(
        "| grid | architecture | option storage | median us per env step | ratio to first size "
        "| median CPU us per env step | CPU ratio |"
    )
    print("|---|---|---|---:|---:|---:|---:|")
    for size, architecture, storage in runs:
        first = args.sizes[0], architecture, storage
        wall, cpu = (
            median((size, architecture, storage), "us_per_step"),
            median((size, architecture, storage), "cpu_us_per_step"),
        )
        print(
            f"| {size}x{size} | {architecture} | {storage} | {wall:.0f} | "
            f"{wall / median(first, 'us_per_step'):.2f} | {cpu:.0f} | "
            f"{cpu / median(first, 'cpu_us_per_step'):.2f} |"
        )
    if 8 in args.sizes and 32 in args.sizes:
        print()
        for storage in reversed(args.option_storage):  # the first storage's lines last
            label = "" if storage == args.option_storage[0] else f" ({storage})"
            for figure, name in (("cpu_us_per_step", "cpu_"), ("us_per_step", "")):
                ratios = {
                    arch: median((32, arch, storage), figure) / median((8, arch, storage), figure)
                    for arch in ARCHITECTURES
                }
                figures = " ".join(f"{arch}={ratio:.2f}" for arch, ratio in ratios.items())
                print(f"{name}us_per_step_ratio_32_vs_8{label} {figures}")


if __name__ == "__main__":
    main()
