"""The env side in other processes: ParallelEnv sub-envs and multi-process collector workers.

Option discovery runs on the learner from the collected batches; the workers get the registry
and the Q-table with the policy weights. Each run here discovers the same kinds of options, and
the same navigation options, as one process on the same layout, and the workers act with them.
"""

from __future__ import annotations

from functools import partial

import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs import ParallelEnv
from torchrl.envs.utils import ExplorationType

from torchrl_hrl.experiment import (
    KDTEnvConfig,
    TrainConfig,
    make_agent,
    make_collector,
    make_env,
)
from torchrl_hrl.options import OptionKind

GRIDS = 8
STEPS = 25
BATCHES = 16  # 3,200 frames, as many as grids x steps x batches


def config(kind: str = "single") -> TrainConfig:
    run = TrainConfig(env=KDTEnvConfig(size=8, num_envs=GRIDS), seed=0)
    run.collector.kind = kind
    run.collector.steps_per_batch = STEPS
    run.collector.steps_per_discovery = STEPS  # the same parts from every collector
    return run


def learn(collector, agent) -> list:
    """Discovery and manager updates on every batch (the trainer's order); returns the batches."""
    batches = []
    for index, batch in enumerate(collector):
        agent.discovery(batch)
        agent.manager.episodes.fill_(index)
        agent.manager.update(**agent.manager.completed_options(batch))
        if not isinstance(collector, Collector):
            collector.update_policy_weights_()
        batches.append(batch.clone())
        if index + 1 == BATCHES:
            break
    collector.shutdown()
    return batches


def discovered(agent) -> tuple[set, set]:
    """The kinds of options registered, and the navigation options as (start, target)."""
    registry = agent.registry
    kinds = set(registry.kind[: registry.num_options].tolist())
    navigation = registry.kind == OptionKind.NAVIGATION
    moves = zip(registry.start_region[navigation].tolist(), registry.target[navigation].tolist())
    return kinds, set(moves)


def acted_kinds(agent, batches) -> set:
    """Kinds of the options the actors ran in the second half of the run."""
    options = torch.cat([batch["option"].reshape(-1) for batch in batches[BATCHES // 2 :]])
    return set(agent.registry.kind[options].tolist())


@pytest.fixture(scope="module")
def single_process():
    torch.manual_seed(0)
    agent = make_agent(config())
    batches = learn(make_collector(config(), agent.policy), agent)
    return agent, batches


def test_one_process_discovers_every_kind(single_process):
    agent, batches = single_process
    kinds, moves = discovered(agent)
    assert kinds == {OptionKind.EXPLORATION, OptionKind.NAVIGATION, OptionKind.TASK}
    assert len(moves) >= 4
    assert OptionKind.NAVIGATION in acted_kinds(agent, batches)


def test_parallel_env_sub_envs_discover_what_one_process_does(single_process):
    """Two ParallelEnv sub-envs (4 grids each, own random streams, the same layout)."""
    reference, _ = single_process
    torch.manual_seed(0)
    run = config()
    agent = make_agent(run)
    env = ParallelEnv(
        2, [partial(make_env, run, num_envs=GRIDS // 2, stream=index) for index in range(2)]
    )
    collector = Collector(
        env,
        agent.policy,
        frames_per_batch=GRIDS * STEPS,
        total_frames=-1,
        exploration_type=ExplorationType.RANDOM,
    )
    batches = learn(collector, agent)
    assert batches[0].batch_size == torch.Size([2, GRIDS // 2, STEPS])
    assert discovered(agent) == discovered(reference)
    assert OptionKind.NAVIGATION in acted_kinds(agent, batches)


@pytest.mark.parametrize("kind", ["multisync", "multiasync"])
def test_collector_workers_discover_and_act_with_the_learners_options(single_process, kind):
    """Two collector worker processes: the learner discovers, the weight sync carries the
    registry and the Q-table to the workers, which then run navigation and task options."""
    reference, _ = single_process
    torch.manual_seed(0)
    run = config(kind)
    agent = make_agent(run)
    batches = learn(make_collector(run, agent.policy), agent)
    rows = GRIDS if kind == "multisync" else GRIDS // 2
    assert batches[0].batch_size == torch.Size([rows, STEPS])
    kinds, moves = discovered(agent)
    if kind == "multisync":  # reproducible: the very options of one process
        assert (kinds, moves) == discovered(reference)
    else:  # batches in arrival order, one worker's at a time: the same kinds, not the same moves
        assert kinds == discovered(reference)[0] and len(moves) >= 4
    assert OptionKind.NAVIGATION in acted_kinds(agent, batches)
