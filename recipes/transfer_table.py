"""The table of transfer runs: per grid, architecture and task, transfer against scratch.

    python recipes/transfer_table.py runs/            # every transfer.json under runs/
    python recipes/transfer_table.py runs/ --figures episodes_to_solve episodes_to_reward90

Each argument is a transfer directory (holding transfer.json, written by recipes/transfer.py) or
a directory of them. Runs are grouped by grid (a Key-Door-Treasure size, or a MiniGrid id),
worker architecture, manager exploration (``manager.exploration``), grids stepped together
(``env.num_envs``, whose first round of episodes floors every figure) and the ``transfer.keep_*``
switches that differ from today's defaults (an ablation's, or those of a run made before a
default changed). For each task after the first and each figure (by default env steps until the
trailing 100 episodes are first all solved, and until their mean task reward first reaches 90%
of the most an episode can collect: 3 on Key-Door-Treasure, 1 on FourRooms; ``--figures`` picks
others of transfer.json's, e.g. the episodes of those two) it prints the median over worlds
(seeds) of the transfer and of the scratch runs, with 95% bootstrap intervals over the worlds
that got there ("k/n"), and the per-world speed-up scratch / transfer (median, and the worst
world), a world where one of the two never got there left out of the speed-up. The last column
bounds that speed-up from above, per world: scratch over the transfer run's floor (its
``env_steps_floor``, the optimal steps of its first 100 episodes summed, for an env-step figure;
100 for an episode figure), which no transfer run can beat, since a trailing-100 figure needs
100 finished episodes and an episode takes at least its optimal steps.
Prints a Markdown table; writes nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from torchrl_hrl.envs.family import env_config_from_dict
from torchrl_hrl.experiment.bootstrap import bootstrap_interval
from torchrl_hrl.experiment.cli.arguments import OneLineParser  # noqa: E402
from torchrl_hrl.experiment.cli.process_exit import leave_after  # noqa: E402
from torchrl_hrl.experiment.config import TransferConfig
from torchrl_hrl.experiment.summary import WINDOW
from torchrl_hrl.experiment.transfer import SWITCHES_BEFORE_THEY_EXISTED

TRANSFER_JSON = "transfer.json"  # torchrl_hrl.experiment.transfer.TRANSFER_JSON
FIGURES = ("env_steps_to_solve", "env_steps_to_reward90")
#: The figures of transfer.json a table may show: the counts of torchrl_hrl.experiment.transfer.
CHOICES = (*FIGURES, "episodes_to_solve", "episodes_to_reward90")


def fail(message: str):
    print(f"transfer_table.py: error: {message}", file=sys.stderr)
    sys.exit(2)


def load(paths: list[Path]) -> list[dict]:
    """Every transfer.json under ``paths``, each once; a file that is not one is refused."""
    found = {}
    for path in paths:
        if not path.is_dir():
            fail(
                f"{path}: no such directory (allowed: a transfer directory or a directory of them)"
            )
        for file in path.rglob(TRANSFER_JSON):
            found.setdefault(file.resolve(), file)
    if not found:
        fail(f"no {TRANSFER_JSON} under {', '.join(map(str, paths))}")
    results = []
    for file in sorted(found.values()):
        try:
            data = json.loads(file.read_text())
            config = data["config"]
            env, worker = config["env"], config["worker"]["architecture"]
            # a transfer.json from before manager.exploration explored by epsilon
            exploration = config["manager"].get("exploration", "epsilon")
            switches = switches_named(data.get("switches", {}))
            results.append(
                {
                    "group": (grid(env), worker, exploration, env["num_envs"], switches),
                    "tasks": data["tasks"],
                }
            )
        except (json.JSONDecodeError, KeyError, TypeError) as error:
            fail(f"{file}: not a transfer.json of recipes/transfer.py ({type(error).__name__})")
    return results


def grid(env: dict) -> tuple[int, str]:
    """The sort key and name of a run's grid (its env family's ``table_key``): ``(size,
    "16x16")`` on Key-Door-Treasure, after every size ``(sys.maxsize, id)`` on an env named by
    its id."""
    try:
        return env_config_from_dict(env).table_key()
    except ValueError as error:
        raise KeyError(str(error)) from None


def switches_named(saved: dict) -> str:
    """The on/off switches (``transfer.keep_*``) a run had that differ from today's defaults,
    as overrides (``keep_navigation=false``), or ``default``; a switch added after the run was
    made counts as what the code did before it."""
    defaults = dataclasses.asdict(TransferConfig())
    switches = SWITCHES_BEFORE_THEY_EXISTED | saved
    changed = [
        f"{name}={json.dumps(switches[name])}"
        for name, default in defaults.items()
        if isinstance(default, bool) and name in switches and switches[name] != default
    ]
    return " ".join(changed) or "default"


def cell(values: list) -> str:
    """Median [95% CI] (k/n reached) of the values that are not None."""
    reached = [v for v in values if v is not None]
    if not reached:
        return f"never (0/{len(values)})"
    low, high = bootstrap_interval(reached, np.median)
    return f"{np.median(reached):,.0f} [{low:,.0f}, {high:,.0f}] ({len(reached)}/{len(values)})"


def median_and_worst(ratios: list[float]) -> str:
    """Per-world speed-ups as the table shows them: median, the smallest, and how many worlds."""
    if not ratios:
        return "n/a"
    return f"{np.median(ratios):.2f} (worst {min(ratios):.2f}, {len(ratios)} worlds)"


def speed_up(transfer: list, scratch: list) -> str:
    """Per world scratch / transfer: median and the smallest (the worst world for transfer)."""
    return median_and_worst(
        [s / t for t, s in zip(transfer, scratch) if t is not None and s is not None]
    )


def floor(run: dict, figure: str) -> float | None:
    """The fewest units of ``figure`` any run of these episodes can take: the run's
    ``env_steps_floor`` for an env-step figure (None where transfer.json lacks it), the window's
    100 episodes for an episode figure."""
    return run.get("env_steps_floor") if figure.startswith("env_steps") else WINDOW


def bound(transfer_runs: list[dict], scratch: list, figure: str) -> str:
    """Per world scratch / the transfer run's floor: the most the speed-up could be had every
    transfer episode been optimal (median, and the smallest)."""
    floors = [floor(run, figure) for run in transfer_runs]
    return median_and_worst([s / f for f, s in zip(floors, scratch) if f and s is not None])


def table(results: list[dict], figures: tuple[str, ...] = FIGURES) -> str:
    groups = defaultdict(list)
    for result in results:
        groups[result["group"]].append(result["tasks"])
    lines = [
        "| grid | architecture | exploration | grids | switches | task | figure "
        "| transfer: median [95% CI] | scratch | speed-up scratch / transfer: median (worst) "
        "| at most: scratch / transfer's floor, median (worst) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for ((_, name), worker, exploration, num_envs, switches), worlds in sorted(groups.items()):
        for task in sorted({t for tasks in worlds for t in tasks if t != "0"}, key=int):
            for figure in figures:
                runs = [tasks[task] for tasks in worlds if task in tasks]
                transfer = [run["transfer"][figure] for run in runs]
                scratch = [run["scratch"][figure] for run in runs]
                lines.append(
                    f"| {name} | {worker} | {exploration} | {num_envs} | {switches} | {task} "
                    f"| {figure} | "
                    f"{cell(transfer)} | "
                    f"{cell(scratch)} | {speed_up(transfer, scratch)} | "
                    f"{bound([run['transfer'] for run in runs], scratch, figure)} |"
                )
    return "\n".join(lines)


def main() -> None:
    parser = OneLineParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    parser.add_argument("paths", nargs="+", type=Path, help="transfer directories or their parents")
    parser.add_argument(
        "--figures", nargs="+", choices=CHOICES, default=FIGURES, help="the figures to show"
    )
    arguments = parser.parse_args()
    print(table(load(arguments.paths), tuple(arguments.figures)))


if __name__ == "__main__":
    leave_after(main)  # without the interpreter's second of clean-up
