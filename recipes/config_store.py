"""Hydra config groups of the recipes, built from the library's structured configs."""

from hydra.core.config_store import ConfigStore

from torchrl_hrl.modules import WorkerConfig
from torchrl_hrl.trainers import (
    CollectorConfig,
    EnvConfig,
    LoggerConfig,
    LossConfig,
    ManagerConfig,
    ReplayConfig,
    TrainConfig,
)

GROUPS = {
    "env": {
        "kdt8": EnvConfig(size=8, region_size=4, num_envs=16),
        "kdt16": EnvConfig(size=16, region_size=4, num_envs=32),
    },
    "worker": {
        "separate": WorkerConfig(architecture="separate"),
        "multihead": WorkerConfig(architecture="multihead"),
    },
    "manager": {"default": ManagerConfig(), "reference": ManagerConfig(reference_update=True)},
    "loss": {"default": LossConfig()},
    "replay": {"default": ReplayConfig()},
    "collector": {"default": CollectorConfig()},
    "logger": {
        name: LoggerConfig(backend=name) for name in ("csv", "tensorboard", "wandb", "none")
    },
}


def register_configs() -> None:
    store = ConfigStore.instance()
    store.store(name="train_schema", node=TrainConfig)
    for group, options in GROUPS.items():
        for name, node in options.items():
            store.store(group=group, name=name, node=node)
