"""Where one training run's wall time goes, phase by phase.

    python benchmarks/where_time_goes.py      # 8x8 and 16x16, separate workers, 1000 episodes
    python benchmarks/where_time_goes.py --sizes 8 --episodes 200 --architecture multihead
    python benchmarks/where_time_goes.py --sizes 8 --seeds 10   # a batched group of seeds 0-9

A run of ``Trainer.from_config`` (one process, one torch thread, no logger) whose phases are
timed by wrapping the methods that do them: acting (the collector's steps: env, transforms and
policy), option discovery after each collected part, the episode log, the manager (worker
reward, SMDP update), the A2C update, relabelling into the SIL buffer, and the SIL and critic
updates (their buffer sampling counted apart). Each phase's time excludes the phases inside it,
so the rows add up to the trainer's wall time but for "the rest" (the loop, hooks, weight-sync
bookkeeping). Prints the machine line and a Markdown table per run: seconds, share of the wall
time, microseconds per env step and calls.

``--seeds N`` (N > 1) times a batched group of seeds 0..N-1 instead (``make_batched_trainer``,
what ``recipes/train.py seeds=[...] seed_group=batched`` trains): the same phases, each one call
for every run, its optimiser steps those of ``RunUpdater`` (backward, per-run clipping and
``RunAdam``). Its wall time is the group's, until its slowest run has its episodes, and its
env steps are all of its grids', a finished run's included (they keep stepping).

This is the cost model of a run dimension (many seeds in one process): what a batched
learner could share across runs is what each row costs per call, not per row of data.
"""

from __future__ import annotations

import argparse
import functools
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import torch
from machine_info import describe_machine

from torchrl_hrl.experiment import HRLTrainer, KDTEnvConfig, TrainConfig
from torchrl_hrl.experiment.batched_group import make_batched_trainer

#: (phase, object attribute path, method): the methods timed, by the phase they belong to.
PHASES = (
    ("acting", "collector", "__next__"),
    ("discovery", "updater", "discover"),
    ("episode log", "episodes", "record"),
    ("worker reward", "updater.agent", "worker_reward"),
    ("manager update", "updater.agent.manager", "update"),
    ("A2C update", "updater", "_a2c_update"),
    ("relabelling", "updater", "relabeler"),
    ("SIL buffer extend", "updater.buffer", "extend"),
    ("SIL/critic sampling", "updater.buffer", "sample"),
    ("SIL update", "updater", "sil_update"),
    ("critic update", "updater.losses", "critic"),
    ("optimiser steps", "updater", "_step_optimizer"),
    ("optimiser steps", "updater", "_step_runs"),
)
#: Methods of :data:`PHASES` that only a batched group's ``RunUpdater`` has (its optimiser
#: steps); a run alone's updater has none of them, and skips them.
BATCHED_ONLY = ("_step_runs",)
#: The parts of :data:`PHASES` that are called as functions rather than through a method.
CALLED_PARTS = ("worker_reward", "relabeler", "critic")


class PhaseClock:
    """Time spent per phase, exclusive of the phases called inside it."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self._inner: list[float] = []  # per running phase: time of the phases called inside

    def wrap(self, phase: str, function):
        @functools.wraps(function)
        def timed(*args, **kwargs):
            start = time.perf_counter()
            self._inner.append(0.0)
            try:
                return function(*args, **kwargs)
            finally:
                spent = time.perf_counter() - start
                self.seconds[phase] += spent - self._inner.pop()
                self.calls[phase] += 1
                if self._inner:
                    self._inner[-1] += spent

        return timed


class _TimedIterator:
    """The collector's iterator with each ``next`` timed as acting."""

    def __init__(self, iterator, clock: PhaseClock) -> None:
        self._next = clock.wrap("acting", iterator.__next__)

    def __iter__(self):
        return self

    def __next__(self):
        return self._next()


class _TimedCall:
    """A callable part (a module, the relabeller) whose calls are timed; everything else about
    it is the part's own."""

    def __init__(self, part, timed) -> None:
        self._part, self._timed = part, timed

    def __call__(self, *args, **kwargs):
        return self._timed(*args, **kwargs)

    def __getattr__(self, name: str):
        return getattr(self._part, name)


def _timed_parts(collect_batch, clock: PhaseClock):
    """``Trainer.collect_batch`` reading the collector's parts through a timed iterator."""
    return lambda parts: collect_batch(_TimedIterator(parts, clock))


def instrument(trainer: HRLTrainer, clock: PhaseClock) -> None:
    """Wraps the methods of :data:`PHASES` on ``trainer``'s parts, in place."""
    for phase, path, method in PHASES:
        if method == "__next__":  # the trainer's loop calls next() on the collector's iterator
            trainer.collect_batch = _timed_parts(trainer.collect_batch, clock)
            continue
        owner = functools.reduce(getattr, path.split("."), trainer)
        if method in BATCHED_ONLY and not hasattr(owner, method):
            continue
        part = getattr(owner, method)
        if method in CALLED_PARTS:
            setattr(owner, method, _TimedCall(part, clock.wrap(phase, part)))
        else:
            setattr(owner, method, clock.wrap(phase, part))


def run_once(
    size: int, architecture: str, episodes: int, seed: int, seeds: int
) -> tuple[float, int, PhaseClock]:
    """Trains one run of ``seed`` (``seeds`` 1) or a batched group of seeds ``0..seeds-1``;
    returns the training wall time, the env steps (all of its grids') and the phase clock."""
    config = TrainConfig(episodes=episodes, seed=seed, checkpoint_every=0)
    config.env = KDTEnvConfig(size=size, num_envs=16 if size == 8 else 32)
    config.worker.architecture = architecture
    config.logger.progress = False
    config.logger.backend = "none"
    clock = PhaseClock()
    with tempfile.TemporaryDirectory() as run_dir:
        if seeds > 1:
            trainer = make_batched_trainer(config, list(range(seeds)), Path(run_dir), resume=False)
        else:
            trainer = HRLTrainer.from_config(config, run_dir)
        instrument(trainer, clock)
        trainer.train()
    return trainer.wall_before, trainer.env_steps, clock


def table(wall: float, steps: int, clock: PhaseClock) -> str:
    lines = ["| phase | s | share | us per env step | calls |", "|---|---|---|---|---|"]
    accounted = 0.0
    for phase in dict.fromkeys(phase for phase, *_ in PHASES):
        seconds = clock.seconds[phase]
        accounted += seconds
        lines.append(
            f"| {phase} | {seconds:.2f} | {seconds / wall:.0%} | {1e6 * seconds / steps:.0f} "
            f"| {clock.calls[phase]:,} |"
        )
    rest = wall - accounted
    lines.append(f"| the rest | {rest:.2f} | {rest / wall:.0%} | {1e6 * rest / steps:.0f} | |")
    lines.append(f"| **run** | {wall:.2f} | 100% | {1e6 * wall / steps:.0f} | |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--sizes", type=int, nargs="+", default=[8, 16])
    parser.add_argument("--architecture", choices=("separate", "multihead"), default="separate")
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--seeds", type=int, default=1, help="N > 1: a batched group of seeds 0..N-1"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(describe_machine())
    for size in args.sizes:
        wall, steps, clock = run_once(size, args.architecture, args.episodes, args.seed, args.seeds)
        runs = f"seeds 0-{args.seeds - 1} batched" if args.seeds > 1 else f"seed {args.seed}"
        print(
            f"\n{size}x{size}, {args.architecture}, {runs}, {args.episodes} episodes: "
            f"{steps:,} env steps in {wall:.1f} s\n"
        )
        print(table(wall, steps, clock))


if __name__ == "__main__":
    main()
