"""What the tabular manager's choice and Q-update cost in a batched group, against the runs.

    python benchmarks/manager_choice.py             # 10 runs as 8x8 and as 16x16, 64 runs as 8x8
    PYTHONPATH=<other checkout> python benchmarks/manager_choice.py   # another library, same draw

A batched group's manager (``TabularManager(runs=N)``) holds one table for every run, each run
owning a block of the regions, and the registry hands out option ids to all runs in order of
discovery. Each case builds such a registry (``regions`` per run; ``options`` per run observed
at random inside each run's block: navigation between its regions and task events), then times
the median of 200 calls of:

- the choice: ``manager(td)`` with every row needing an option (``rows`` per run, one per
  grid: the acting batch of a collector step in which every grid starts an option);
- the update: ``manager.update(...)`` of one completed option per row.

The same seed draws the same registry and rows in any checkout, so two libraries compare side
by side. Prints the machine line and a Markdown table.
"""

from __future__ import annotations

import argparse

import torch
from machine_info import describe_machine
from run_adam import median_ms
from tensordict import TensorDict

from torchrl_hrl.options import OptionRegistry, TabularManager, option_state_primer

#: (label, runs, regions per run, option observations per run, rows per run): about the 17-22
#: options per run of a finished 8x8 run and the 77-90 of a 16x16 one (docs/RESULTS.md), and
#: their grids per run
CASES = (
    ("10 runs, 8x8-like", 10, 9, 12, 16),
    ("10 runs, 16x16-like", 10, 36, 50, 32),
    ("64 runs, 8x8-like", 64, 9, 12, 16),
)


def manager_of(runs: int, per_run: int, observed: int) -> TabularManager:
    """A manager over ``runs`` blocks of ``per_run`` regions, options observed in each."""
    regions = runs * per_run
    registry = OptionRegistry(num_regions=regions, capacity=regions * 8)
    start = torch.randint(0, regions, (runs * observed,))
    registry.observe(
        region=start,
        next_region=start // per_run * per_run + torch.randint(0, per_run, start.shape),
        stage=torch.randint(0, 3, start.shape),
        event=torch.randint(0, 4, start.shape),
    )
    return TabularManager(registry, runs=runs)


def rows_needing_options(stage: torch.Tensor, region: torch.Tensor) -> TensorDict:
    """Rows that each need an option, in the tensordict a manager reads."""
    flags = {"is_init": True, "option_end": False}
    states = option_state_primer(stage.shape).primers.zero()  # the option state, at reset
    states.update({key: torch.full((*stage.shape, 1), on) for key, on in flags.items()})
    return states.update({"stage": stage, "region": region})


def time_case(runs: int, per_run: int, observed: int, rows_per_run: int) -> tuple[int, ...]:
    """(rows, options, choice us, update us) of one case."""
    manager = manager_of(runs, per_run, observed)
    rows = runs * rows_per_run
    stage = torch.randint(0, 3, (rows,))
    region = torch.randint(0, runs * per_run, (rows,))
    states = rows_needing_options(stage, region)
    completed = {
        "stage": stage,
        "region": region,
        "option": manager(states.clone())["option"],
        "option_return": torch.rand(rows),
        "duration": torch.ones(rows, dtype=torch.long),
        "next_stage": stage,
        "next_region": region,
        "terminal": torch.zeros(rows, dtype=torch.bool),
    }
    choice = median_ms(lambda: manager(states.clone()), repeats=200)
    update = median_ms(lambda: manager.update(**completed), repeats=200)
    return rows, manager.registry.num_options, round(1e3 * choice), round(1e3 * update)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(describe_machine())
    print("\n| case | rows | options | choice us | update us |")
    print("|---|---|---|---|---|")
    for label, *case in CASES:
        torch.manual_seed(args.seed)
        print("| " + " | ".join(map(str, (label, *time_case(*case)))) + " |")


if __name__ == "__main__":
    main()
