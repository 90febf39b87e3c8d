"""Builds the environment stack and the hierarchical agent from a :class:`TrainConfig`."""

from __future__ import annotations

from dataclasses import dataclass

from torchrl.envs import Compose, InitTracker, TransformedEnv

from torchrl_hrl.envs import ConnectedRegionCompression, KeyDoorTreasureEnv, RegionCompression
from torchrl_hrl.modules import (
    HierarchicalPolicy,
    OptionRegistry,
    OptionRewards,
    OptionTermination,
    OptionWorkers,
    TabularManager,
)
from torchrl_hrl.trainers.config import TrainConfig


@dataclass
class Agent:
    """The pieces of one run; ``policy`` and ``env`` are what a Collector needs."""

    env: TransformedEnv
    base_env: KeyDoorTreasureEnv
    compression: RegionCompression
    registry: OptionRegistry
    manager: TabularManager
    workers: OptionWorkers
    policy: HierarchicalPolicy


def build_agent(config: TrainConfig, *, num_envs: int | None = None) -> Agent:
    """Env (all grids share the layout drawn from ``config.seed``) + compression + option
    termination, and the manager/worker policy over one option registry."""
    env_cfg, manager_cfg = config.env, config.manager
    batch = (num_envs or env_cfg.num_envs,)
    base_env = KeyDoorTreasureEnv(
        size=env_cfg.size,
        batch_size=batch,
        slip=env_cfg.slip,
        max_steps=env_cfg.max_steps,
        interaction=env_cfg.interaction,
        layout=env_cfg.layout,
        share_layout=True,
        fixed_start=env_cfg.fixed_start,
        bump_penalty=env_cfg.bump_penalty,
        device=config.device,
        seed=config.seed,
    )
    compression_class = {"tiles": RegionCompression, "connected": ConnectedRegionCompression}
    compression = compression_class[env_cfg.compression](
        size=env_cfg.size, region_size=env_cfg.region_size
    )
    registry = OptionRegistry(
        num_regions=compression.num_regions,
        capacity=manager_cfg.option_capacity(compression.num_regions),
    )
    rewards = OptionRewards(
        success=manager_cfg.success_reward,
        wrong_region=manager_cfg.wrong_region_reward,
        task_success=manager_cfg.task_reward,
    )
    termination = OptionTermination(
        registry, max_steps=manager_cfg.option_max_steps, gamma=manager_cfg.gamma, rewards=rewards
    )
    manager = TabularManager(
        registry,
        alpha=manager_cfg.alpha,
        gamma=manager_cfg.gamma,
        epsilon_init=manager_cfg.epsilon_init,
        epsilon_decay=manager_cfg.epsilon_decay,
        epsilon_min=manager_cfg.epsilon_min,
        reference_update=manager_cfg.reference_update,
    )
    workers = OptionWorkers(
        registry,
        config.worker,
        num_cells=compression.cells_per_region,
        num_actions=base_env.config.num_actions,
    )
    policy = HierarchicalPolicy(manager, workers.actor)
    env = TransformedEnv(
        base_env,
        Compose(compression, InitTracker(), policy.primer(batch_size=batch), termination),
    )
    return Agent(env, base_env, compression, registry, manager, workers.to(config.device), policy)
