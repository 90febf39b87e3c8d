"""Transfer between tasks of one world, against the same tasks from scratch.

    python recipes/transfer.py env=kdt16 tasks=3 seed=0
    python recipes/transfer.py env=kdt16 tasks=3 seed=0 worker=multihead budget.env_steps=300000
    python recipes/transfer.py env=kdt8 env.task=0 env.keep_door=true  # only key and goal move
    python recipes/transfer.py env=kdt16 tasks=2 task_stride=0  # task 0 again: the ceiling
    python recipes/transfer.py env=minigrid env.id=MiniGrid-FourRooms-v0 tasks=3 seed=0
    python recipes/transfer.py env=gym tasks=2 \\
        transfer.env_ids=[torchrl_hrl/KeyDoorTreasure-8x8-v0,torchrl_hrl/KeyDoorTreasure-v0]
    python recipes/transfer.py transfer.keep_manager=true       # keep the Q-table and epsilon too
    python recipes/transfer.py transfer.keep_registry=false transfer.keep_networks=false \\
        transfer.keep_optimizer=false transfer.keep_buffer=false   # nothing kept: scratch twice

Tasks ``env.task, env.task + task_stride, ...`` (``tasks`` of them; ``env.task=null``: from 0) of
the world of ``seed`` (Key-Door-Treasure: the wall column, door, key and treasure moved; MiniGrid's
FourRooms: walls and start, the goal moved) are trained one after the other, each from the learner
of the one before: the option registry (its navigation and task options dormant until the new task
sees them again), the workers' networks, their optimiser and the SIL buffer are kept; the manager's
Q-table and epsilon start afresh (``transfer.keep_*``, torchrl_hrl/experiment/config.py,
TransferConfig). Every task gets the whole budget (``episodes``, ``budget.env_steps``), and every
task but the first is also trained from scratch. Every train recipe override applies to every run
(recipes/train.py). ``task_stride=0`` trains the first task again from its own learner: what is
left to learn is what the switches reset, so its speed-up is the most transfer can give.

The run directory, ``runs/transfer-<env>-<worker>-seed<seed>-<digest>``, gets ``task0/`` (the
first task, shared by both sequences), ``task<i>/transfer/`` and ``task<i>/scratch/`` for the
i-th task of the sequence (each a run directory of the train recipe's kind: episodes.csv,
summary.json, checkpoint.pt, logs/) and ``transfer.json``: per position, the figures of its
transfer and scratch runs, each defined in its "figures" entry, and the env task of each
position under "env_tasks" (torchrl_hrl/experiment/transfer.py). A directory that holds a
transfer run is refused unless ``overwrite=true`` (replace it). A stopped run continues with
``resume=<its directory>`` and otherwise the same command line (a changed setting is refused):
its runs with a checkpoint go on from it, the rest start as they would have.

Exit codes: 0 done; 2 refused before anything was written (one line on stderr: a bad value or
key, a config that cannot transfer, a locked or occupied directory); 1 a non-finite number
stopped a run; 3 the file system refused a write (read-only, full, a file too large, no
permission: one line naming the file); 128 + N stopped by signal N. After 1, 3 or 128 + N the
finished runs and the checkpoints written stay, transfer.json is not written, and
``resume=<dir>`` continues.
"""

from __future__ import annotations

import json
import signal
import sys
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from torchrl_hrl.experiment import HRLTrainer, RunDirectoryError
from torchrl_hrl.experiment.cli.command_line import (
    CONFIG_DIR,
    check_command_line,
    unwritable_directory,
    validated_config,
)
from torchrl_hrl.experiment.cli.config_store import register_configs
from torchrl_hrl.experiment.cli.recipe import (
    refuse,
    remove_if_empty,
    stop,
    stop_on_file_system_error,
)
from torchrl_hrl.experiment.cli.sweep_stop import SweepJob, run_sweep
from torchrl_hrl.experiment.config import TransferRunConfig
from torchrl_hrl.experiment.preflight import check_machine
from torchrl_hrl.experiment.trainer import TrainingInterrupted
from torchrl_hrl.experiment.transfer import run_transfer, task_configs
from torchrl_hrl.learner import NonFiniteUpdateError

register_configs()


def announce(run_dir: Path, env_tasks: list, job: SweepJob):
    """The ``on_start`` hook of :func:`run_transfer`: one line per run as it starts, and the
    run's trainer handed to the sweep's stop (torchrl_hrl/experiment/cli/sweep_stop.py)."""

    def on_start(position: int, variant: str, trainer: HRLTrainer) -> None:
        job.watch(trainer)
        where = trainer.run_dir.relative_to(run_dir)
        print(f"task {position} (env task {env_tasks[position]}, {variant}): {where}", flush=True)

    return on_start


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="transfer")
def main(cfg: DictConfig) -> dict:
    with SweepJob() as job:
        try:
            return transfer_run(cfg, job)
        except OSError as error:
            stop_on_file_system_error(error, cfg)


def transfer_run(cfg: DictConfig, job: SweepJob) -> dict:
    """One transfer run (or one job of a sweep): refused, trained, or stopped with its line."""
    hydra_dir = Path(HydraConfig.get().runtime.output_dir)
    run_dir = hydra_dir
    try:
        config: TransferRunConfig = validated_config(cfg, TransferRunConfig)
        train_config = config.train_config()
        configs = task_configs(
            train_config, config.tasks, config.task_stride, config.transfer.env_ids
        )
        check_machine(configs[0])  # sized for all the tasks
    except ValueError as error:  # a bad value: stop before anything is built, naming the key
        remove_if_empty(hydra_dir)
        refuse(f"config error: {error}")
    if config.resume is not None:
        run_dir = Path(config.resume)
        remove_if_empty(hydra_dir)
    torch.set_num_threads(1)
    try:
        result = run_transfer(
            train_config,
            config.tasks,
            run_dir,
            config.transfer,
            task_stride=config.task_stride,
            on_start=announce(run_dir, [c.env.task_label() for c in configs], job),
        )
    except RunDirectoryError as error:
        remove_if_empty(run_dir)
        refuse(f"run directory error: {error}")
    except TrainingInterrupted as interrupted:
        name = signal.Signals(interrupted.signal_number).name
        stopped = interrupted.checkpoint.parent
        stop(
            f"{name}: stopped in {stopped.relative_to(run_dir)} after {interrupted.episodes} "
            f"episodes; its checkpoint is written (resume={run_dir} continues the transfer run)",
            128 + interrupted.signal_number,
        )
    except NonFiniteUpdateError as error:
        stop(f"training error: {error}", 1)
    shown = ("env_steps_to_solve", "episodes_to_solve", "env_steps_to_reward90")
    table = {
        task: {variant: {key: figures[key] for key in shown} for variant, figures in runs.items()}
        for task, runs in result["tasks"].items()
    }
    print(json.dumps(table, indent=2))
    print(f"run directory: {run_dir}")
    return result


if __name__ == "__main__":
    refusal = check_command_line(sys.argv[1:], config_name="transfer", root=TransferRunConfig)
    if refusal is not None:
        refuse(refusal)
    unwritable = unwritable_directory(sys.argv[1:])
    if unwritable is not None:
        stop(unwritable, 3)
    run_sweep(main)
