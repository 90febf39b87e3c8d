"""Collection frames per second on MiniGrid: the hierarchical policy against a random policy.

Issue 12's target: collecting with the hierarchical policy runs at >= 0.7x the frames/s of a
random policy on the same env stack, so that our layers are not the bottleneck. Both policies
run through the recipe's one-process collector (``make_collector``, ``collector.kind="single"``,
one step of every grid per yield as in training) over the training env stack of ``make_env``
with ``env=minigrid`` (the gymnasium ``SyncVectorEnv`` of 16 grids, compression,
``StageEvents``, the reward transform, ``InitTracker``, option-state primer,
``OptionTermination``), so the only difference is the policy:

* hierarchical: ``make_agent(config).policy`` (manager + option workers), in the collector's
  exploration mode (``ExplorationType.RANDOM``, as in training). During its warm-up every
  collected part goes through the agent's ``OptionDiscovery`` as the trainer does, so the
  registry holds the options such a run has found; the timed stretches only collect
  (discovery and the updates are the learner's work, timed in ``collector_kinds.py``);
* random: ``torchrl.envs.utils.RandomPolicy(env.full_action_spec)``, uniform over MiniGrid's
  7 actions, in a second collector of the same factories.

After the warm-up the two collectors alternate, each timed over ``--frames`` frames per repeat,
on one torch thread; the median of ``--repeats`` is printed. One more hierarchical stretch
times the policy's own calls (forward hooks) to give its share of the collection time. Nothing
is asserted: the figures move with the machine's load.

    python benchmarks/minigrid_collection.py [--quick] [--env-id ID [ID ...]] [--frames N]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Iterator

import torch
from machine_info import describe_machine, load_average
from torch import nn
from torchrl.envs.utils import RandomPolicy

from torchrl_hrl.experiment import (
    MiniGridEnvConfig,
    TrainConfig,
    make_agent,
    make_collector,
)

ENV_IDS = ("MiniGrid-DoorKey-8x8-v0", "MiniGrid-DoorKey-16x16-v0")
NUM_ENVS = 16
FRAMES = 8192  # per timed stretch: about 2 s at the ~4-5k frames/s of 16 MiniGrid grids
WARMUP_FRAMES = 8192
REPEATS = 5
TARGET = 0.7  # issue 12: hierarchical / random frames/s


class PolicyTimer:
    """Wall time spent inside ``module``'s calls, from forward pre- and post-hooks."""

    def __init__(self, module: nn.Module) -> None:
        self.seconds, self.calls, self._start = 0.0, 0, 0.0
        self._handles = [
            module.register_forward_pre_hook(self._before),
            module.register_forward_hook(self._after),
        ]

    def _before(self, module, args) -> None:
        self._start = time.perf_counter()

    def _after(self, module, args, output) -> None:
        self.seconds += time.perf_counter() - self._start
        self.calls += 1

    def remove(self) -> None:
        for handle in self._handles:
            handle.remove()


def timed_fps(parts: Iterator, frames: int) -> float:
    """Frames per second of collecting at least ``frames`` frames from ``parts``."""
    count = 0
    start = time.perf_counter()
    while count < frames:
        count += next(parts).numel()
    return count / (time.perf_counter() - start)


def measure(env_id: str, *, num_envs: int, frames: int, warmup: int, repeats: int) -> dict:
    """Median frames/s of both policies on ``env_id``, the options registered, the policy share."""
    config = TrainConfig(env=MiniGridEnvConfig(id=env_id, num_envs=num_envs))
    agent = make_agent(config)
    hierarchical = make_collector(config, agent.policy)
    random_policy = RandomPolicy(hierarchical.env.full_action_spec)
    random = make_collector(config, random_policy)
    parts = {"hierarchical": iter(hierarchical), "random": iter(random)}
    try:
        count = 0
        while count < warmup:  # as the trainer: discovery after every part
            part = next(parts["hierarchical"])
            agent.discovery(part)
            count += part.numel()
        timed_fps(parts["random"], warmup)
        runs = {name: [] for name in parts}
        for _ in range(repeats):
            for name in ("random", "hierarchical"):
                runs[name].append(timed_fps(parts[name], frames))
        timer = PolicyTimer(agent.policy)
        start = time.perf_counter()
        timed_fps(parts["hierarchical"], frames)
        elapsed = time.perf_counter() - start
        timer.remove()
    finally:
        hierarchical.shutdown()
        random.shutdown()
    median = {name: statistics.median(values) for name, values in runs.items()}
    return {
        **median,
        "options": agent.registry.num_options,
        "capacity": agent.registry.capacity,
        "policy_share": timer.seconds / elapsed,
        "policy_ms": 1000 * timer.seconds / max(timer.calls, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a few seconds: short stretches")
    parser.add_argument(
        "--env-id", nargs="+", default=list(ENV_IDS), help="MiniGrid env ids to measure"
    )
    parser.add_argument("--num-envs", type=int, default=NUM_ENVS, help="grids of the env stack")
    parser.add_argument("--frames", type=int, default=FRAMES, help="frames per timed stretch")
    parser.add_argument(
        "--warmup-frames",
        type=int,
        default=WARMUP_FRAMES,
        help="frames of each policy before timing (with discovery for the hierarchical one)",
    )
    parser.add_argument("--repeats", type=int, default=REPEATS, help="timed stretches per policy")
    args = parser.parse_args()
    torch.set_num_threads(1)
    frames, warmup, repeats = args.frames, args.warmup_frames, args.repeats
    if args.quick:
        frames, warmup, repeats = 1024, 1024, 1

    print(describe_machine())
    print(
        f"make_env + make_collector (one process, {args.num_envs} grids, one step per yield), "
        f"frames/s over {frames} frames, median of {repeats}, random and hierarchical "
        f"alternating after {warmup} warm-up frames each; target hierarchical / random >= "
        f"{TARGET}"
    )
    print()
    print(
        "| env id | options (capacity) | random fps | hierarchical fps | hierarchical / random "
        "| policy share of collection | policy ms per call |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    ratios = {}
    for env_id in args.env_id:
        result = measure(
            env_id, num_envs=args.num_envs, frames=frames, warmup=warmup, repeats=repeats
        )
        ratios[env_id] = result["hierarchical"] / result["random"]
        print(
            f"| {env_id} | {result['options']} ({result['capacity']}) | {result['random']:,.0f} "
            f"| {result['hierarchical']:,.0f} | {ratios[env_id]:.2f} "
            f"| {result['policy_share']:.0%} | {result['policy_ms']:.2f} |",
            flush=True,
        )
    print()
    print(f"load average {load_average()} at the end")
    print("hierarchical_vs_random " + " ".join(f"{k}={v:.2f}" for k, v in ratios.items()))


if __name__ == "__main__":
    main()
