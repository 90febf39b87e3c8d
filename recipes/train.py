"""Train the hierarchical agent on Key-Door-Treasure.

    python recipes/train.py                                   # 8x8, separate networks, seed 0
    python recipes/train.py env=kdt16 worker=multihead seed=3
    python recipes/train.py -m env=kdt8,kdt16 worker=separate,multihead seed=0,1,2,3,4
    python recipes/train.py resume=runs/kdt8-separate-seed0-1a2b3c4d   # continue a run
    python recipes/train.py collector.kind=multisync collector.workers=2  # two env processes

A run directory is ``runs/<env>-<worker>-seed<seed>-<digest>``, the digest being eight hex
digits of the whole config, so runs that differ in any value never share one (sweeps too, under
``multirun/<time>/``). It gets episodes.csv (one row per episode), summary.json, config.yaml,
logs/ and checkpoint.pt, and a .lock while a process writes it. A directory that holds a run is
refused unless ``resume=<dir>`` (continue it; see torchrl_hrl/experiment/resume_policy.py for
what may change) or ``overwrite=true`` (replace it). Ctrl-C or SIGTERM stop the run at the
next batch with a checkpoint. Config groups: env, agent, worker, manager, loss, replay, collector,
logger (see torchrl_hrl/experiment/cli/config_store.py; every field is documented where it is
defined: torchrl_hrl/experiment/config.py, each env family's torchrl_hrl/envs/<family>/config.py,
torchrl_hrl/experiment/agents/).

Exit codes: 0 done; 2 refused before anything was written (one line on stderr: a bad value or
key, a missing package, a machine too small, a locked or occupied directory, a checkpoint that
cannot be resumed); 1 a non-finite number stopped the run (its last checkpoint, if it wrote one,
resumes); 3 the file system refused a write (read-only, full, a file too large, no permission:
one line naming the file; a checkpoint already written stays whole); 128 + N stopped by signal
N after writing a checkpoint. A sweep (``-m``) runs its jobs in parallel, one per core (the
joblib launcher; ``hydra/launcher=basic``: one after the other, ``=slurm``, ``=ray_cluster``: on
a cluster, torchrl_hrl/experiment/cli/config/hydra/launcher/) and writes
``sweep.json`` (its wall time) into the sweep directory; a job refused or stopped by a
non-finite update prints its line, prefixed ``job #<n> (<overrides>):``, the others run to the
end, and the sweep exits 1 with that line again. Ctrl-C or SIGTERM of a joblib or basic sweep
checkpoints its running jobs, starts no other, and exits 128 + N
(torchrl_hrl/experiment/cli/sweep_stop.py).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from torchrl_hrl.experiment import CheckpointError, HRLTrainer, TrainConfig
from torchrl_hrl.experiment.cli.command_line import (
    CONFIG_DIR,
    check_command_line,
    check_machine_once,
    unwritable_directory,
    validated_config,
)
from torchrl_hrl.experiment.cli.config_store import register_configs
from torchrl_hrl.experiment.cli.recipe import (
    refuse,
    remove_if_empty,
    stop,
    stop_on_file_system_error,
    write_config,
)
from torchrl_hrl.experiment.cli.sweep_stop import SweepJob, run_sweep
from torchrl_hrl.experiment.resume_policy import ResumeRefusedError
from torchrl_hrl.experiment.run_directory import (
    RunDirectoryError,
    open_run_directory,
)
from torchrl_hrl.experiment.trainer import TrainingInterrupted
from torchrl_hrl.learner import NonFiniteUpdateError

register_configs()


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="train")
def main(cfg: DictConfig) -> dict:
    with SweepJob() as job:
        try:
            return train_run(cfg, job)
        except OSError as error:
            stop_on_file_system_error(error, cfg)


def train_run(cfg: DictConfig, job: SweepJob) -> dict:
    """One run (or one job of a sweep): refused, trained, or stopped with its line."""
    hydra_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        config: TrainConfig = validated_config(cfg)
        check_machine_once(config)  # not again when the command line's check ran it
    except ValueError as error:  # a bad value: stop before anything is built, naming the key
        remove_if_empty(hydra_dir)
        refuse(f"config error: {error}")
    torch.set_num_threads(1)
    run_dir = Path(config.resume) if config.resume else hydra_dir
    try:
        lock = open_run_directory(
            run_dir, resume=config.resume is not None, overwrite=config.overwrite
        )
    except RunDirectoryError as error:
        remove_if_empty(hydra_dir)
        remove_if_empty(run_dir)
        refuse(f"run directory error: {error}")
    if hydra_dir != run_dir:
        remove_if_empty(hydra_dir)
    try:
        try:
            trainer = HRLTrainer.from_config(config, run_dir)
        except CheckpointError as error:  # missing, corrupt or damaged checkpoint
            refuse(f"checkpoint error: {error}")
        except ResumeRefusedError as error:
            refuse(f"config error: {error}")
        write_config(run_dir, config)
        job.watch(trainer)
        try:
            summary = trainer.train()
        except TrainingInterrupted as interrupted:
            stop(str(interrupted), 128 + interrupted.signal_number)
        except NonFiniteUpdateError as error:
            stop(f"training error: {error}", 1)
    finally:
        lock.release()
    printed = {k: v for k, v in summary.items() if k != "config"}
    print(json.dumps(printed, indent=2))
    print(f"run directory: {run_dir}")
    return summary


if __name__ == "__main__":
    refusal = check_command_line(sys.argv[1:])
    if refusal is not None:
        refuse(refusal)
    unwritable = unwritable_directory(sys.argv[1:])
    if unwritable is not None:
        stop(unwritable, 3)
    run_sweep(main)
