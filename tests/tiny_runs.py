"""Tiny runs shared by the tests: ``TINY``, overrides that make a recipe run tiny (2 grids,
20-step episodes, no checkpoints between batches) for the tests that start real sweeps, and
``tiny_config``, a small in-process run."""

from torchrl_hrl.experiment import (
    KDTEnvConfig,
    ReplayConfig,
    TrainConfig,
)

TINY = [
    "env.num_envs=2",
    "env.max_steps=20",
    "replay.batch_size=32",
    "logger.progress=false",
    "checkpoint_every=0",
]


def tiny_config(**overrides) -> TrainConfig:
    """16 episodes on four 8x8 grids, a checkpoint every 6, SIL batches of 64, no progress bar;
    ``overrides`` replace whole fields of the run."""
    settings = {
        "episodes": 16,
        "checkpoint_every": 6,
        "env": KDTEnvConfig(size=8, num_envs=4),
        "replay": ReplayConfig(batch_size=64),
    }
    config = TrainConfig(**(settings | overrides))
    config.logger.progress = False
    return config
