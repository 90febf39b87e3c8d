"""Renamed tensordict keys are honoured end to end: env stack, policy, collection and updates."""

from __future__ import annotations

import math

import torch
from torchrl.collectors import Collector
from torchrl.envs import Compose, InitTracker, TransformedEnv

from torchrl_hrl.compression import RegionCompression
from torchrl_hrl.data import OptionSegmentRelabeler, make_sil_buffer
from torchrl_hrl.envs.kdt import KeyDoorTreasureEnv
from torchrl_hrl.experiment import Agent, HRLUpdater, Losses
from torchrl_hrl.objectives import RelabeledValueLoss, SILLoss, make_worker_a2c_loss
from torchrl_hrl.options import (
    HierarchicalPolicy,
    OptionDiscovery,
    OptionRegistry,
    OptionTermination,
    OptionWorkers,
    TabularManager,
    WorkerConfig,
    WorkerReward,
)

REGION, CELL, OPTION = "abstract_state", "cell_in_region", "skill"
OPTION_END, WORKER_REWARD = "skill_end", "skill_reward"
DEFAULT_NAMES = ("region", "local_cell", "option", "option_end", "worker_reward")
GRIDS, STEPS = 16, 8


def build():
    """Every keyed part of the pipeline, with five of the package's keys renamed."""
    compression = RegionCompression(size=8, region_size=4).set_keys(region=REGION, local_cell=CELL)
    registry = OptionRegistry(num_regions=compression.num_regions, capacity=64)
    manager = TabularManager(registry).set_keys(region=REGION, option=OPTION, option_end=OPTION_END)
    workers = OptionWorkers(
        registry, WorkerConfig(), num_cells=compression.cells_per_region, num_actions=4
    ).set_keys(local_cell=CELL, option=OPTION)
    policy = HierarchicalPolicy(manager, workers.actor)
    env = TransformedEnv(
        KeyDoorTreasureEnv(size=8, batch_size=(GRIDS,), seed=0),
        Compose(
            compression,
            InitTracker(),
            policy.primer(batch_size=(GRIDS,)),
            OptionTermination().set_keys(region=REGION, option=OPTION, option_end=OPTION_END),
        ),
    )
    agent = Agent(
        registry=registry,
        manager=manager,
        workers=workers,
        policy=policy,
        discovery=OptionDiscovery(registry).set_keys(region=REGION),
        worker_reward=WorkerReward(registry).set_keys(
            option=OPTION, region=REGION, option_end=OPTION_END, worker_reward=WORKER_REWARD
        ),
    )
    a2c = make_worker_a2c_loss(workers.actor, workers.value)
    a2c.set_keys(reward=WORKER_REWARD, done=OPTION_END)
    critic = RelabeledValueLoss(workers.value)
    critic.set_keys(reward=WORKER_REWARD, done=OPTION_END)
    losses = Losses(a2c=a2c, sil=SILLoss(workers.actor, workers.value), critic=critic)
    relabeler = OptionSegmentRelabeler(registry).set_keys(
        local_cell=CELL,
        option=OPTION,
        region=REGION,
        option_end=OPTION_END,
        worker_reward=WORKER_REWARD,
    )
    updater = HRLUpdater(
        agent,
        losses,
        torch.optim.Adam(workers.parameters(), lr=1e-3),
        make_sil_buffer(capacity=4096, batch_size=64),
        relabeler,
    )
    return env, updater


def test_renamed_keys_flow_through_collection_and_updates():
    torch.manual_seed(0)
    env, updater = build()
    collector = Collector(
        env, updater.agent.policy, frames_per_batch=GRIDS * STEPS, total_frames=GRIDS * STEPS * 8
    )
    figures = []
    for index, batch in enumerate(collector):
        if index == 0:
            names = set(batch.keys(include_nested=True, leaves_only=True))
            for key in (REGION, CELL, OPTION, ("next", OPTION_END), ("next", REGION)):
                assert key in names, key
            for key in DEFAULT_NAMES:
                assert key not in names and ("next", key) not in names, key
        figures.append(updater.update(batch, episodes=index))
        assert ("next", WORKER_REWARD) in batch.keys(include_nested=True)
    collector.shutdown()
    registry = updater.agent.registry
    assert registry.num_options > registry.num_regions  # options were discovered
    assert len(updater.buffer) > 0
    sample = updater.buffer.sample()
    assert OPTION in sample.keys() and "option" not in sample.keys()
    last = figures[-1]
    for name in ("a2c_loss", "sil_loss", "critic_loss"):
        assert math.isfinite(last[name]), name
    assert updater.agent.manager.q_table.count_nonzero() > 0
