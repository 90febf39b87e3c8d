"""Hydra config groups of the recipes, built from the library's structured configs."""

import re

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from torchrl_hrl.experiment import (
    CollectorConfig,
    EnvConfig,
    LoggerConfig,
    LossConfig,
    ManagerConfig,
    ReplayConfig,
    TrainConfig,
)
from torchrl_hrl.experiment.config import AGENT_KINDS, TransferRunConfig, agent_preset
from torchrl_hrl.experiment.run_directory import config_digest
from torchrl_hrl.options import WorkerConfig

GROUPS = {
    "env": {
        "kdt8": EnvConfig(size=8, region_size=4, num_envs=16),
        "kdt16": EnvConfig(size=16, region_size=4, num_envs=32),
        "kdt24": EnvConfig(size=24, region_size=4, num_envs=32),
        "kdt32": EnvConfig(size=32, region_size=4, num_envs=32),
        # a MiniGrid task (env.id=MiniGrid-DoorKey-16x16-v0, ...), one layout per run
        "minigrid": EnvConfig(name="minigrid", region_size=4, num_envs=16),
        # any gymnasium env (env.id=module:Id, env.compression=module:function); the default is
        # the package's own grid through gymnasium (README, "Your own environment")
        "gym": EnvConfig(
            name="gym",
            id="torchrl_hrl/KeyDoorTreasure-8x8-v0",
            compression="torchrl_hrl.compression:RegionCompression",
            reward="native",
            num_envs=16,
        ),
    },
    "worker": {
        "separate": WorkerConfig(architecture="separate"),
        "multihead": WorkerConfig(architecture="multihead"),
    },
    "agent": {kind: agent_preset(kind) for kind in AGENT_KINDS},
    "manager": {"default": ManagerConfig(), "reference": ManagerConfig(reference_update=True)},
    "loss": {"default": LossConfig()},
    "replay": {"default": ReplayConfig()},
    "collector": {"default": CollectorConfig()},
    "logger": {
        name: LoggerConfig(backend=name) for name in ("csv", "tensorboard", "wandb", "none")
    },
}


def run_digest(*, _root_: DictConfig) -> str:
    """``${run_digest:}``: the digest of the composed config (all but its ``hydra`` node)."""
    config = {}
    for key in _root_:
        if key != "hydra":
            node = _root_[key]
            config[key] = (
                OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else node
            )
    return config_digest(config)


def run_env(choice: str, *, _root_: DictConfig) -> str:
    """``${run_env:<env group choice>}``: the choice, and for a MiniGrid or gymnasium env its id
    (less a ``MiniGrid-`` prefix; ``/`` and ``:`` read ``_``), so that a directory says which
    env it holds: ``kdt8``, ``minigrid-DoorKey-16x16-v0``, ``gym-two_rooms_TwoRooms-v0``. A
    ``kdt<N>`` choice names the grid's size as run (``env=kdt8 env.size=9``: ``kdt9``)."""
    env = _root_["env"]
    if env["name"] == "kdt":
        return f"kdt{env['size']}" if re.fullmatch(r"kdt\d+", str(choice)) else str(choice)
    env_id = str(env["id"]).removeprefix("MiniGrid-")
    return f"{choice}-{re.sub(r'[^A-Za-z0-9._-]', '_', env_id)}"


def run_agent(agent: str, worker: str) -> str:
    """``${run_agent:<agent choice>,<worker choice>}``: the worker architecture for the
    hierarchy (``separate``, ``multihead``), else the flat agent (``flat_ppo``)."""
    return str(worker) if agent == "hrl" else str(agent)


def register_resolvers() -> None:
    """The resolvers of the run directory's name. Called on import too: a job that a launcher
    starts in a fresh process (submitit, Ray) resolves ``hydra.sweep.subdir`` after unpickling
    the job function, which imports this module, and before any recipe code runs."""
    OmegaConf.register_new_resolver("run_digest", run_digest, replace=True)
    OmegaConf.register_new_resolver("run_env", run_env, replace=True)
    OmegaConf.register_new_resolver("run_agent", run_agent, replace=True)


def register_configs() -> None:
    register_resolvers()
    store = ConfigStore.instance()
    store.store(name="train_schema", node=TrainConfig)
    store.store(name="transfer_schema", node=TransferRunConfig)  # recipes/transfer.py
    for group, options in GROUPS.items():
        for name, node in options.items():
            store.store(group=group, name=name, node=node)


register_resolvers()
