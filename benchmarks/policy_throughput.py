"""Collector frames per second with the hierarchical policy (manager + option workers) and the
flat baselines' actor.

Runs the recipe's one-process collector (``make_collector`` with ``collector.kind="single"``)
over the env stack of ``make_env`` (compression, ``InitTracker``, option-state primer,
``OptionTermination``) with the ``HierarchicalPolicy`` of ``make_agent``, for
B = 64, 256, 1024, both worker architectures, 8x8 and 16x16, one torch thread, and prints a
Markdown table of the median of 5 runs. Only acting is timed: no learning step, so no option
discovery or worker reward either (the learner computes both from the collected batches;
``collector_kinds.py`` times them with the updates). A plain tiny MLP policy on the bare env
is measured alongside as the reference the option machinery is compared against (the numbers
move with the machine's load; the ratio moves less). The flat baselines' actor (one-hot cell
and stage, two hidden layers of 64, as ``agent=flat_ppo`` and ``agent=flat_sil`` build it, on
the env ``make_env`` gives them) is compared with the same network written plainly
(``F.one_hot`` of the cell into two hidden layers of 64, on the bare env). ``--quick`` runs a
short check.

    python benchmarks/policy_throughput.py [--quick]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from machine_info import describe_machine, load_average
from tensordict.nn import TensorDictModule
from torch import nn
from torch.distributions import Categorical
from torchrl.collectors import Collector
from torchrl.envs.utils import ExplorationType
from torchrl.modules import ProbabilisticActor

from torchrl_hrl.envs.kdt import KeyDoorTreasureEnv
from torchrl_hrl.experiment import (
    CollectorConfig,
    FlatPPOConfig,
    KDTEnvConfig,
    TrainConfig,
    make_agent,
    make_collector,
)
from torchrl_hrl.experiment.flat_build import make_flat_agent
from torchrl_hrl.options import WorkerConfig

BATCH_SIZES = (64, 256, 1024)
ARCHITECTURES = ("separate", "multihead")
SIZES = (8, 16)
BASELINE = "plain MLP (no options)"
FLAT = "flat agent"
FLAT_BASELINE = "plain one-hot MLP 2x64"


class PositionMLP(nn.Module):
    """The plain baseline: cell coordinates -> action logits, one hidden layer of 64."""

    def __init__(self, num_actions: int) -> None:
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(2, 64), nn.Tanh(), nn.Linear(64, num_actions))

    def forward(self, position: torch.Tensor) -> torch.Tensor:
        return self.mlp(position.to(torch.float32))


class OneHotCellMLP(nn.Module):
    """The flat agent's network written plainly: the cell one-hot (``F.one_hot``) into two
    hidden layers of 64, the same layer sizes as the flat agent's actor (less the stage's
    three units)."""

    def __init__(self, size: int, num_actions: int) -> None:
        super().__init__()
        self.size = size
        self.mlp = nn.Sequential(
            nn.Linear(size * size, 64),
            nn.Tanh(),
            nn.Linear(64, 64),
            nn.Tanh(),
            nn.Linear(64, num_actions),
        )

    def forward(self, position: torch.Tensor) -> torch.Tensor:
        cell = position[..., 0] * self.size + position[..., 1]
        return self.mlp(nn.functional.one_hot(cell, self.size * self.size).float())


def make_baseline_collector(*, size: int, batch: int, steps: int, network: nn.Module) -> Collector:
    """The bare env with a plain MLP policy, collected as ``make_collector`` collects."""
    env = KeyDoorTreasureEnv(size=size, batch_size=(batch,), seed=0)
    module = TensorDictModule(network, in_keys=["position"], out_keys=["logits"])
    actor = ProbabilisticActor(
        module, in_keys=["logits"], distribution_class=Categorical, return_log_prob=True
    )
    return Collector(
        env,
        actor,
        frames_per_batch=batch * steps,
        total_frames=-1,
        exploration_type=ExplorationType.RANDOM,
        track_traj_ids=False,
        auto_register_policy_transforms=False,  # the MLP needs none of the option stack's
    )


def make_policy_collector(*, size: int, policy: str, batch: int, steps: int) -> Collector:
    """The recipe's one-process collector of the hierarchical policy, or the baseline's."""
    if policy in (BASELINE, FLAT_BASELINE):
        network = PositionMLP(4) if policy == BASELINE else OneHotCellMLP(size, 4)
        return make_baseline_collector(size=size, batch=batch, steps=steps, network=network)
    if policy == FLAT:
        config = TrainConfig(
            env=KDTEnvConfig(size=size, num_envs=batch),
            agent=FlatPPOConfig(steps_per_batch=steps),
        )
        return make_collector(config, make_flat_agent(config).actor)
    config = TrainConfig(
        env=KDTEnvConfig(size=size, num_envs=batch),
        worker=WorkerConfig(architecture=policy),
        # whole batches of `steps` steps: acting alone, no per-step hand-over for discovery
        collector=CollectorConfig(steps_per_batch=steps, steps_per_discovery=steps),
    )
    return make_collector(config, make_agent(config).policy)


def frames_per_second(*, size: int, policy: str, batch: int, steps: int, batches: int) -> float:
    """Frames per second of one collector run, its first (warm-up) batch excluded."""
    collector = make_policy_collector(size=size, policy=policy, batch=batch, steps=steps)
    iterator = iter(collector)
    next(iterator)
    start = time.perf_counter()
    frames = sum(next(iterator).numel() for _ in range(batches))
    elapsed = time.perf_counter() - start
    collector.shutdown()
    return frames / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one short run per setting")
    args = parser.parse_args()
    torch.set_num_threads(1)
    repeats, steps, batches = (1, 8, 2) if args.quick else (5, 32, 4)

    policies = (*ARCHITECTURES, BASELINE, FLAT, FLAT_BASELINE)
    ratios_of = {name: BASELINE for name in ARCHITECTURES} | {FLAT: FLAT_BASELINE}
    print(describe_machine())
    print(f"frames/s, median of {repeats}; the policies alternate within each repeat")
    print(
        "| grid | B | "
        + " | ".join(policies)
        + " | "
        + " | ".join(f"{name} / {reference}" for name, reference in ratios_of.items())
        + " |"
    )
    print("|---|---:|" + "---:|" * (len(policies) + len(ratios_of)))
    for size in SIZES:
        for batch in BATCH_SIZES:
            runs = {policy: [] for policy in policies}
            for _ in range(repeats):
                for policy in policies:
                    runs[policy].append(
                        frames_per_second(
                            size=size, policy=policy, batch=batch, steps=steps, batches=batches
                        )
                    )
            median = {policy: statistics.median(values) for policy, values in runs.items()}
            speeds = " | ".join(f"{median[policy]:,.0f}" for policy in policies)
            ratios = " | ".join(
                f"{median[name] / median[reference]:.2f}" for name, reference in ratios_of.items()
            )
            print(f"| {size}x{size} | {batch} | {speeds} | {ratios} |", flush=True)
    print(f"load average {load_average()} at the end")


if __name__ == "__main__":
    main()
