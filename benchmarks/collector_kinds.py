"""Collection frames per second by collector kind: one process against two env processes.

Issue #10 asks whether ``collector.kind=multisync`` or ``multiasync`` pays on these tiny envs.
For 8x8 and 16x16, each with the recipe's ``num_envs`` (16 and 32, ``env=kdt8`` / ``kdt16``) and
with 256 grids, and for ``steps_per_batch`` 4 (the recipe's) and 32, it builds the recipe's run
(``HRLTrainer.from_config``, full hierarchical policy) once per kind: ``single``
(``Collector``), ``multisync`` (``MultiSyncCollector``) and ``multiasync``
(``MultiAsyncCollector``), the multi kinds with ``--workers`` processes. It measures frames/s
two ways:

* collect: ``HRLTrainer.collect_batch``, the collector's parts with option discovery after each
  (every step in one process, every batch with the multi kinds), no learning; the multi kinds
  send the weights (``update_policy_weights_()``) after each batch, as training does;
* train: the same plus ``HRLUpdater.learn`` on each batch (worker reward, manager, A2C,
  relabelling, SIL and critic updates), i.e. the training loop's frames/s.

Each setting runs the kinds one after the other, one run per kind for both modes, collection
first (so it acts with the untrained policy, as a run starts). The kinds cannot take turns
repeat by repeat: a ``MultiAsyncCollector`` worker whose batch waits in the queue over
torchrl's one-second timeout collects another over it, so a paused one loses batches (and the
relabeller then refuses the gap). Each mode skips ``--warmup`` batches, then times
``--repeats`` stretches of ``--batches`` batches' worth of frames (``grids * steps``); figures
are their medians, one torch thread per process. Prints the machine line, then a Markdown
table: grid, grids, steps/batch, kind, collect and train frames/s, each with its ratio to
``single``.

    python benchmarks/collector_kinds.py            # the full table, about 5 minutes on 2 cores
    python benchmarks/collector_kinds.py --sizes 8 --grids 16 --steps 4 --repeats 1 --batches 2
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass

import torch
from machine_info import describe_machine, load_average
from tensordict import TensorDictBase

from torchrl_hrl.experiment import (
    CollectorConfig,
    HRLTrainer,
    KDTEnvConfig,
    LoggerConfig,
    TrainConfig,
)

KINDS = ("single", "multisync", "multiasync")
LABELS = {
    "single": "Collector",
    "multisync": "MultiSyncCollector",
    "multiasync": "MultiAsyncCollector",
}
RECIPE_NUM_ENVS = {
    8: 16,
    16: 32,
}  # env=kdt8 / env=kdt16 in torchrl_hrl/experiment/cli/config_store.py
MODES = ("collect", "train")


@dataclass
class KindRun:
    """One collector kind's recipe run, iterated through both modes (its workers start once)."""

    kind: str
    trainer: HRLTrainer
    batches: Iterator[TensorDictBase]
    episodes: int = 0

    def step(self, *, learn: bool) -> int:
        """One learning batch as the training loop handles it (minus logging): its parts
        collected with discovery after each; with ``learn``, the updates. Returns its frames."""
        batch = self.trainer.collect_batch(self.batches)
        if learn:
            self.episodes += int(batch["next", "done"].sum())
            self.trainer.updater.learn(batch, episodes=self.episodes)
        if self.trainer.syncs_weights:
            self.trainer.collector.update_policy_weights_()
        return batch.numel()

    def frames_per_second(self, *, frames: int, learn: bool) -> float:
        """Frames/s of whole batches until ``frames`` are in (an async batch is one worker's)."""
        start, collected = time.perf_counter(), 0
        while collected < frames:
            collected += self.step(learn=learn)
        return collected / (time.perf_counter() - start)


def start_run(
    kind: str, *, size: int, grids: int, steps: int, workers: int, run_dir: str
) -> KindRun:
    """The recipe's run of ``size`` x ``size`` with this collector kind."""
    config = TrainConfig(
        env=KDTEnvConfig(size=size, num_envs=grids),
        collector=CollectorConfig(steps_per_batch=steps, kind=kind, workers=workers),
        logger=LoggerConfig(backend="none", progress=False),
        checkpoint_every=0,
    )
    trainer = HRLTrainer.from_config(config, run_dir)
    return KindRun(kind, trainer, iter(trainer.collector))


def measure(
    kind: str,
    *,
    size: int,
    grids: int,
    steps: int,
    workers: int,
    repeats: int,
    batches: int,
    warmup: int,
) -> dict[str, float]:
    """Median frames/s of each mode for one kind, on one run whose workers start once."""
    with tempfile.TemporaryDirectory() as run_dir:
        run = start_run(kind, size=size, grids=grids, steps=steps, workers=workers, run_dir=run_dir)
        try:
            medians = {}
            for mode in MODES:
                learn = mode == "train"
                for _ in range(warmup):
                    run.step(learn=learn)
                rates = [
                    run.frames_per_second(frames=batches * grids * steps, learn=learn)
                    for _ in range(repeats)
                ]
                medians[mode] = statistics.median(rates)
        finally:
            run.trainer.collector.shutdown()
    return medians


def table_rows(
    size: int, grids: int, steps: int, medians: dict[str, dict[str, float]]
) -> list[str]:
    """One Markdown row per kind (``medians[kind][mode]``): frames/s and the ratio to single."""
    rows = []
    for kind in KINDS:
        cells = [
            f"{medians[kind][mode]:,.0f} | {medians[kind][mode] / medians['single'][mode]:.2f}"
            for mode in MODES
        ]
        rows.append(f"| {size}x{size} | {grids} | {steps} | {LABELS[kind]} | {' | '.join(cells)} |")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--sizes", type=int, nargs="+", default=[8, 16], choices=[8, 16])
    parser.add_argument(
        "--grids", type=int, nargs="+", help="grids per setting (default: the recipe's, and 256)"
    )
    parser.add_argument("--steps", type=int, nargs="+", default=[4, 32], help="steps per batch")
    parser.add_argument("--workers", type=int, default=2, help="processes of the multi kinds")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--batches", type=int, default=5, help="timed batches per repeat")
    parser.add_argument("--warmup", type=int, default=2, help="untimed batches per mode")
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(describe_machine())
    print(
        f"frames/s, median of {args.repeats} x {args.batches} batches after {args.warmup}; "
        f"multi kinds with {args.workers} workers\n"
    )
    print("| grid | grids | steps/batch | kind | collect fps | / single | train fps | / single |")
    print("|---|---:|---:|---|---:|---:|---:|---:|")
    for size in args.sizes:
        for grids in args.grids or (RECIPE_NUM_ENVS[size], 256):
            for steps in args.steps:
                medians = {
                    kind: measure(
                        kind,
                        size=size,
                        grids=grids,
                        steps=steps,
                        workers=args.workers,
                        repeats=args.repeats,
                        batches=args.batches,
                        warmup=args.warmup,
                    )
                    for kind in KINDS
                }
                print("\n".join(table_rows(size, grids, steps, medians)), flush=True)
    print(f"load average {load_average()} at the end")


if __name__ == "__main__":
    main()
