"""Transfer between tasks of one world, against the same tasks from scratch.

    python recipes/transfer.py env=kdt16 tasks=3 seed=0
    python recipes/transfer.py env=kdt16 tasks=2 task_stride=0  # task 0 again: the ceiling
    python recipes/transfer.py env=minigrid env.id=MiniGrid-FourRooms-v0 tasks=3 seed=0
    python recipes/transfer.py env=kdt tasks=3 \\
        transfer.maps=[maps/wide.txt,maps/wide_b.txt,maps/wide_c.txt]
    python recipes/transfer.py env=gym tasks=2 \\
        transfer.env_ids=[torchrl_hrl/KeyDoorTreasure-8x8-v0,torchrl_hrl/KeyDoorTreasure-v0]

Each task starts from the learner of the one before (what is kept: ``transfer.keep_*``,
torchrl_hrl/experiment/config.py), and every task but the first is trained from scratch too;
every train override applies to every run. Directory layout, figures and ``resume=``:
torchrl_hrl/experiment/transfer.py and docs/USAGE.md; exit codes: experiment/cli/recipe.py.
"""

from __future__ import annotations

import signal

if __name__ == "__main__":  # Ctrl-C or SIGTERM while torch imports waits for the run's handlers
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})

import json
import sys
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig

from torchrl_hrl.experiment.cli import recipe
from torchrl_hrl.experiment.cli.command_line import CONFIG_DIR
from torchrl_hrl.experiment.cli.config_store import register_configs
from torchrl_hrl.experiment.config import TransferRunConfig
from torchrl_hrl.experiment.preflight import check_machine
from torchrl_hrl.experiment.transfer import run_transfer, task_configs

register_configs()
SHOWN = ("env_steps_to_solve", "episodes_to_solve", "env_steps_to_reward90")


def tasks_of(config: TransferRunConfig) -> list:
    """The train config of every task (each validated; a bad one raises naming its key)."""
    switches = config.transfer
    return task_configs(
        config.train_config(), config.tasks, config.task_stride, switches.env_ids, switches.maps
    )


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="transfer")
def main(cfg: DictConfig) -> dict:
    with recipe.job(cfg) as job:  # one transfer run, or one job of a sweep
        # validated once; the machine is checked for the first task, sized for all of them
        check = lambda config: check_machine(tasks_of(config)[0])  # noqa: E731
        config = recipe.accepted_config(cfg, TransferRunConfig, check=check)
        labels = [task.env.task_label() for task in tasks_of(config)]
        run_dir = Path(config.resume) if config.resume is not None else recipe.hydra_directory()
        if config.resume is not None:
            recipe.remove_if_empty(recipe.hydra_directory())
        torch.set_num_threads(1)  # these networks are tiny: one thread is fastest
        with recipe.nested_stops_in_one_line(run_dir, "transfer run"):
            result = run_transfer(
                config.train_config(),
                config.tasks,
                run_dir,
                config.transfer,
                task_stride=config.task_stride,
                on_start=recipe.announce(run_dir, labels, job),
            )
    tasks = result["tasks"].items()
    table = {task: {v: {k: f[k] for k in SHOWN} for v, f in runs.items()} for task, runs in tasks}
    print(json.dumps(table, indent=2))
    print(f"run directory: {run_dir}")
    return result


if __name__ == "__main__":
    recipe.start(main, sys.argv[1:], config_name="transfer", root=TransferRunConfig)
