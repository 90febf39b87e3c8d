"""Train the hierarchy, or a flat baseline, on any registered env family.

    python recipes/train.py                                   # 8x8, separate networks, seed 0
    python recipes/train.py env=kdt16 worker=multihead seed=3
    python recipes/train.py -m env=kdt8,kdt16 worker=separate,multihead seed=0,1,2,3,4
    python recipes/train.py resume=runs/kdt8-separate-seed0-1a2b3c4d   # continue a run
    python recipes/train.py agent=flat_ppo env=kdt16 episodes=null budget.env_steps=200000
    python recipes/train.py seeds=[0,1,2,3,4]                 # a seed group: five runs, one process
    python recipes/train.py seeds=[0,1,2,3,4] seed_group=batched   # the five through one learner

A run's directory is ``runs/<env>-<worker>-seed<seed>-<digest of the whole config>``: it gets
episodes.csv, summary.json, config.yaml, logs/ and checkpoint.pt. One that holds a run is
refused unless ``resume=<dir>`` continues it or ``overwrite=true`` replaces it; Ctrl-C or
SIGTERM stop at the next batch with a checkpoint. A seed group's directory holds one such run
directory per seed and group.json (torchrl_hrl/experiment/seed_group.py). Every config field is
documented where it is defined (torchrl_hrl/experiment/config.py,
torchrl_hrl/envs/<family>/config.py, torchrl_hrl/experiment/agents/); exit codes:
torchrl_hrl/experiment/cli/recipe.py.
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

from torchrl_hrl.experiment import RunDirectoryError, Trainer
from torchrl_hrl.experiment.cli import recipe
from torchrl_hrl.experiment.cli.command_line import CONFIG_DIR
from torchrl_hrl.experiment.cli.config_store import register_configs
from torchrl_hrl.experiment.config import TrainRunConfig
from torchrl_hrl.experiment.seed_group import run_group, started_batched, started_seeds

register_configs()


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="train")
def main(cfg: DictConfig) -> dict:
    with recipe.job(cfg) as job:  # one run, or one job of a sweep
        # validated once; a bad value is one line, exit 2
        config = recipe.accepted_config(cfg, TrainRunConfig)
        torch.set_num_threads(1)  # these networks are tiny: one thread is fastest
        recipe.refuse_a_batched_groups_run(config)
        if config.seeds is not None or recipe.resumes_a_group(config):
            return train_group(config, job)
        config = config.train_config()
        with recipe.run_directory(config) as run_dir, recipe.stops_in_one_line():
            # every part built once from the config, seeded in one place (Trainer.from_config)
            trainer = Trainer.from_config(config, run_dir)
            recipe.write_config(run_dir, config)
            job.watch(trainer)  # a sweep's Ctrl-C checkpoints this run too
            summary = trainer.train()
    print(json.dumps({k: v for k, v in summary.items() if k != "config"}, indent=2))
    print(f"run directory: {run_dir}")
    return summary


def train_group(config: TrainRunConfig, job) -> dict:
    """A seed group: one run per seed of ``config.seeds`` (on resume without ``seeds=``, the
    group's own), one after the other."""
    group_dir = Path(config.resume) if config.resume is not None else recipe.hydra_directory()
    if config.resume is not None:
        recipe.remove_if_empty(recipe.hydra_directory())
    with recipe.nested_stops_in_one_line(group_dir, "seed group"):
        if config.seeds is not None:
            seeds, batched = config.seeds, config.seed_group == "batched"
        else:  # resume=<group dir> alone: the group as it was started
            seeds, batched = started_seeds(group_dir), started_batched(group_dir)
            if config.seed_group == "batched" and not batched:
                raise RunDirectoryError(
                    f"{group_dir}: seed_group=batched, but this group was started in turn"
                )
        result = run_group(
            config.train_config(),
            seeds,
            group_dir,
            on_start=recipe.announce_seed(group_dir, job),
            batched=batched,
        )
    seeds = len(seeds)
    for name, figure in result["figures"].items():  # median [95% bootstrap interval]
        if figure["seeds"]:
            interval = f"[{figure['low']:.4g}, {figure['high']:.4g}]"
            print(f"{name}: {figure['median']:.4g} {interval}, {figure['seeds']} of {seeds} seeds")
        else:
            print(f"{name}: reached by none of {seeds} seeds")
    print(f"run directory: {group_dir}")
    return result


if __name__ == "__main__":
    recipe.start(main, sys.argv[1:], root=TrainRunConfig)
