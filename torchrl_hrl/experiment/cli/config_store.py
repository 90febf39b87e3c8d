"""Hydra config groups of the recipes, built from the library's structured configs: the env=
options of every registered env family (torchrl_hrl.envs.family), the agent= options of every
agent kind (torchrl_hrl.experiment.agents), and the run-level groups."""

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from torchrl_hrl.envs.family import EnvConfig, env_family, env_options
from torchrl_hrl.experiment import (
    CollectorConfig,
    LoggerConfig,
    LossConfig,
    ManagerConfig,
    ReplayConfig,
)
from torchrl_hrl.experiment.agents import AgentConfig, agent_options
from torchrl_hrl.experiment.config import TrainRunConfig, TransferRunConfig
from torchrl_hrl.experiment.run_directory import config_digest
from torchrl_hrl.options import WorkerConfig

#: The groups besides env= and agent= (whose options come from the registries of env families,
#: torchrl_hrl.envs.family, and agent kinds, torchrl_hrl.experiment.agents).
GROUPS = {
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


def groups() -> dict[str, dict[str, object]]:
    """Every config group's options: ``env=`` (each registered env family's options, those of
    the modules named in ``TORCHRL_HRL_ENV_FAMILIES`` included), ``agent=`` (each agent kind's)
    and :data:`GROUPS`."""
    return {"env": env_options(), "agent": agent_options(), **GROUPS}


def schema(root: type) -> DictConfig:
    """The structured config of ``root`` (a :class:`TrainConfig`) whose ``env`` and ``agent``
    nodes are typed by the base classes, so that Hydra's merge of the chosen ``env=`` /
    ``agent=`` option makes them that family's or kind's class (a node typed by the default's
    class, Key-Door-Treasure's, would refuse MiniGrid's)."""
    node = OmegaConf.structured(root)
    node.env = OmegaConf.structured(EnvConfig)
    node.agent = OmegaConf.structured(AgentConfig)
    return node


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
    """``${run_env:<env group choice>}``: the env family's label of the choice
    (:meth:`~torchrl_hrl.envs.family.EnvConfig.run_label`: the choice, and for a MiniGrid or
    gymnasium env its id, less a ``MiniGrid-`` prefix, ``/`` and ``:`` reading ``_``), so that a
    directory says which env it holds: ``kdt8``, ``minigrid-DoorKey-16x16-v0``,
    ``gym-two_rooms_TwoRooms-v0``."""
    env = _root_["env"]
    return env_family(str(env["name"])).run_label(str(choice), env)


def run_agent(agent: str, worker: str) -> str:
    """``${run_agent:<agent choice>,<worker choice>}``: the agent kind's label
    (:meth:`~torchrl_hrl.experiment.agents.AgentConfig.run_label`): the worker architecture for
    the hierarchy (``separate``, ``multihead``), else the flat agent (``flat_ppo``)."""
    return agent_options()[str(agent)].run_label(str(agent), str(worker))


def run_seed(seed: int, seeds) -> str:
    """``${run_seed:${seed},${seeds}}``: ``seed<seed>`` for one run; for a seed group
    (``seeds``) ``seeds<first>-<last>`` when they run consecutively, else ``seeds<a>_<b>_...``."""
    if seeds is None:
        return f"seed{seed}"
    seeds = [int(value) for value in seeds]
    consecutive = len(seeds) > 1 and seeds == list(range(seeds[0], seeds[0] + len(seeds)))
    return f"seeds{seeds[0]}-{seeds[-1]}" if consecutive else "seeds" + "_".join(map(str, seeds))


def register_resolvers() -> None:
    """The resolvers of the run directory's name. Called on import too: a job that a launcher
    starts in a fresh process (submitit, Ray) resolves ``hydra.sweep.subdir`` after unpickling
    the job function, which imports this module, and before any recipe code runs."""
    OmegaConf.register_new_resolver("run_digest", run_digest, replace=True)
    OmegaConf.register_new_resolver("run_env", run_env, replace=True)
    OmegaConf.register_new_resolver("run_agent", run_agent, replace=True)
    OmegaConf.register_new_resolver("run_seed", run_seed, replace=True)


def register_configs() -> None:
    register_resolvers()
    store = ConfigStore.instance()
    store.store(name="train_schema", node=schema(TrainRunConfig))  # recipes/train.py
    store.store(name="transfer_schema", node=schema(TransferRunConfig))  # recipes/transfer.py
    for group, options in groups().items():
        for name, node in options.items():
            store.store(group=group, name=name, node=node)


register_resolvers()
