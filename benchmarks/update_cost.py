"""Cost of one worker update: SIL, the relabelled critic and A2C, for both architectures.

Times, with one torch thread, the median of 20 runs (after warm-up) of
- a SIL update: sample 512 from the prioritised buffer (1e4 transitions) + ``SILLoss`` + backward
  + Adam step + priority update;
- a relabelled critic update: sample 512 + ``RelabeledValueLoss`` (TD(0)) + backward + Adam step;
- an A2C update: ``A2CLoss`` with GAE on a [64 grids, 18 steps] collector-shaped batch + backward
  + Adam step;
- a write: ``OptionSegmentRelabeler`` on that batch + ``buffer.extend``,
on the 8x8 setting (4 regions, 16 cells per region) with every navigation option registered.
The SIL update is also split into its parts. The losses are built as ``make_losses`` builds
them; Adam is the fused CPU kernel (``fused=True``): the default multi-tensor Adam costs ~2 ms
more per step on these stacked option tensors.

Then, for the real setting, it trains the default 8x8 run (``TrainConfig()``) for
``--episodes`` episodes per architecture (``HRLTrainer.from_config``) and times
``HRLUpdater.sil_update`` on that run's own buffer, networks and optimiser (which also clips the
gradient norm).

Prints Markdown tables of wall and CPU milliseconds; ``--quick`` runs 3 repeats instead of 20
and trains 100 episodes.

    python benchmarks/update_cost.py [--quick] [--episodes 300]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable

import torch
from machine_info import describe_machine, load_average
from tensordict import TensorDict

from torchrl_hrl.data import OptionSegmentRelabeler, make_sil_buffer
from torchrl_hrl.data.sil_buffer import prioritized_sampler_backend
from torchrl_hrl.experiment import HRLTrainer, TrainConfig
from torchrl_hrl.objectives import RelabeledValueLoss, SILLoss, make_worker_a2c_loss
from torchrl_hrl.options import OptionKind, OptionRegistry, OptionWorkers, WorkerConfig

ARCHITECTURES = ("separate", "multihead")
NUM_REGIONS, NUM_CELLS, NUM_ACTIONS = 4, 16, 4
GRIDS, STEPS, OPTION_STEPS = 64, 18, 6
CAPACITY, BATCH = 10_000, 512


def make_registry() -> OptionRegistry:
    """Exploration of every region and navigation between every pair of regions."""
    registry = OptionRegistry(num_regions=NUM_REGIONS, capacity=64)
    start, target = torch.cartesian_prod(torch.arange(NUM_REGIONS), torch.arange(NUM_REGIONS)).T
    registry.register_navigation(start[start != target], target[start != target])
    return registry


def collector_batch(registry: OptionRegistry) -> TensorDict:
    """A [GRIDS, STEPS] batch of navigation options, each ending after OPTION_STEPS steps."""
    navigation = (registry.kind == OptionKind.NAVIGATION).nonzero().squeeze(-1)
    segment = torch.arange(STEPS) // OPTION_STEPS
    option = navigation[torch.randint(len(navigation), (GRIDS, segment[-1] + 1))][:, segment]
    end = ((torch.arange(STEPS) % OPTION_STEPS) == OPTION_STEPS - 1).expand(GRIDS, STEPS)
    region = registry.start_region[option]
    next_region = torch.where(end, torch.randint(NUM_REGIONS, (GRIDS, STEPS)), region)
    zeros = torch.zeros(GRIDS, STEPS, dtype=torch.long)
    steps = (torch.arange(STEPS) % OPTION_STEPS).expand(GRIDS, STEPS)
    return TensorDict(
        {
            "local_cell": torch.randint(NUM_CELLS, (GRIDS, STEPS)),
            "option": option,
            "action": torch.randint(NUM_ACTIONS, (GRIDS, STEPS)),
            "region": region,
            "stage": zeros,
            "option_start_region": region,
            "option_start_stage": zeros,
            "option_steps": steps,
            "next": {
                "local_cell": torch.randint(NUM_CELLS, (GRIDS, STEPS)),
                "option": option,
                "option_steps": steps + 1,
                "region": next_region,
                "stage": zeros,
                "event": zeros,
                "worker_reward": torch.where(end, 0.8, 0.0).unsqueeze(-1),
                "option_end": end.unsqueeze(-1),
                "option_terminated": end.unsqueeze(-1),
            },
        },
        [GRIDS, STEPS],
    )


def median_ms(run: Callable[[], None], repeats: int) -> tuple[float, float]:
    """Median wall time and median CPU time of this process, in milliseconds.

    On a machine shared with other jobs the wall time includes waiting for a core; with one
    torch thread the CPU time is close to the wall time the same code takes on a quiet core.
    """
    for _ in range(3):
        run()
    wall, cpu = [], []
    for _ in range(repeats):
        wall_start, cpu_start = time.perf_counter(), time.process_time()
        run()
        wall.append(time.perf_counter() - wall_start)
        cpu.append(time.process_time() - cpu_start)
    return 1000 * statistics.median(wall), 1000 * statistics.median(cpu)


def update_costs(architecture: str, repeats: int) -> dict[str, tuple[float, float]]:
    torch.manual_seed(0)
    registry = make_registry()
    workers = OptionWorkers(
        registry,
        WorkerConfig(architecture=architecture),
        num_cells=NUM_CELLS,
        num_actions=NUM_ACTIONS,
    )
    batch = collector_batch(registry)
    relabeler = OptionSegmentRelabeler(registry, max_option_steps=OPTION_STEPS)
    buffer = make_sil_buffer(capacity=CAPACITY, batch_size=BATCH)
    while len(buffer) < CAPACITY:
        buffer.extend(relabeler(collector_batch(registry)))

    # as make_losses builds it: the networks used in place, no functional parameter copies
    sil = SILLoss(workers.actor, workers.value, functional=False)
    critic = RelabeledValueLoss(workers.value)
    a2c = make_worker_a2c_loss(workers.actor, workers.value)
    optimisers = {
        name: torch.optim.Adam(loss.parameters(), lr=7e-4, eps=1e-8, fused=True)
        for name, loss in (("sil", sil), ("critic", critic), ("a2c", a2c))
    }

    def step(name: str, losses: TensorDict) -> None:
        optimisers[name].zero_grad()
        sum(value for key, value in losses.items() if key.startswith("loss_")).backward()
        optimisers[name].step()

    def sil_update() -> None:
        sample = buffer.sample()
        out = sil(sample)
        step("sil", out)
        buffer.update_priority(sample["index"], out["priority"])

    sample = buffer.sample()

    def sil_backward() -> None:
        out = sil(sample)
        sum(value for key, value in out.items() if key.startswith("loss_")).backward()

    def write() -> None:
        buffer.extend(relabeler(batch))

    return {
        "SIL update (sample 512, loss, step, priorities)": median_ms(sil_update, repeats),
        "  of which: sample 512": median_ms(buffer.sample, repeats),
        "  of which: SILLoss forward + backward": median_ms(sil_backward, repeats),
        "  of which: Adam step": median_ms(optimisers["sil"].step, repeats),
        "  of which: priority update": median_ms(
            lambda: buffer.update_priority(sample["index"], torch.rand(BATCH)), repeats
        ),
        "relabelled critic update (sample 512, TD(0))": median_ms(
            lambda: step("critic", critic(buffer.sample())), repeats
        ),
        f"A2C update (GAE, [{GRIDS}, {STEPS}] batch)": median_ms(
            lambda: step("a2c", a2c(batch.clone())), repeats
        ),
        f"write: relabel [{GRIDS}, {STEPS}] batch + extend": median_ms(write, repeats),
    }


def trained_run_sil_update(architecture: str, repeats: int, episodes: int) -> dict:
    """``HRLUpdater.sil_update`` timed on a default 8x8 run after ``episodes`` episodes."""
    config = TrainConfig.from_dict(
        {"worker": {"architecture": architecture}, "episodes": episodes, "checkpoint_every": 0}
    )
    config.logger.progress = False
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = HRLTrainer.from_config(config, run_dir)
        trainer.train()
        updater = trainer.updater
        options = updater.buffer.sample()["option"]
        wall, cpu = median_ms(updater.sil_update, repeats)
    registry = updater.agent.registry
    return {
        "option slots": registry.capacity,
        "options": registry.num_options,
        "distinct options per sample": int(options.unique().numel()),
        "wall ms": wall,
        "CPU ms": cpu,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 repeats, 100 episodes")
    parser.add_argument("--episodes", type=int, default=300, help="episodes of the 8x8 runs")
    args = parser.parse_args()
    torch.set_num_threads(1)
    repeats = 3 if args.quick else 20
    episodes = 100 if args.quick else args.episodes
    print(describe_machine())
    results = {architecture: update_costs(architecture, repeats) for architecture in ARCHITECTURES}
    print(f"load average {load_average()} at the end")
    print(f"prioritised sampler backend: {prioritized_sampler_backend()}; median of {repeats}")
    header = " | ".join(f"{arch} wall ms | {arch} CPU ms" for arch in ARCHITECTURES)
    print(f"| update | {header} |")
    print("|---|" + "---:|" * 2 * len(ARCHITECTURES))
    for row in results[ARCHITECTURES[0]]:
        cells = " | ".join(
            f"{wall:.2f} | {cpu:.2f}"
            for wall, cpu in (results[arch][row] for arch in ARCHITECTURES)
        )
        print(f"| {row} | {cells} |")
    print(f"\nHRLUpdater.sil_update on the default 8x8 run after {episodes} episodes:")
    trained = {arch: trained_run_sil_update(arch, repeats, episodes) for arch in ARCHITECTURES}
    columns = list(trained[ARCHITECTURES[0]])
    print("| architecture | " + " | ".join(columns) + " |")
    print("|---|" + "---:|" * len(columns))
    for arch, row in trained.items():
        cells = " | ".join(f"{v:.2f}" if isinstance(v, float) else str(v) for v in row.values())
        print(f"| {arch} | {cells} |")


if __name__ == "__main__":
    main()
