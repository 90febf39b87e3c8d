"""The acting side's state in a checkpoint: a multisync worker's collector saves its running
episodes and its process's torch stream, and continues them when they are loaded. (The runs
that resume through it: tests/test_trainer.py and tests/test_kill_resume.py.)"""

from __future__ import annotations

import torch
from torchrl.envs.utils import ExplorationType

from torchrl_hrl.experiment import (
    GymEnvConfig,
    KDTEnvConfig,
    TrainConfig,
    WorkerCollector,
    make_agent,
    make_env,
)

STEPS = 8


def worker_collector(config: TrainConfig) -> WorkerCollector:
    """The collector a multisync worker runs, here in this process."""
    return WorkerCollector(
        make_env(config),
        make_agent(config).policy,
        frames_per_batch=config.env.num_envs * STEPS,
        total_frames=-1,
        exploration_type=ExplorationType.RANDOM,
        auto_register_policy_transforms=False,
    )


def test_a_worker_collector_continues_its_episodes_from_its_state():
    """The batch after the saved state comes again once it is loaded, though the grids, the
    env's stream and torch's (the sampled actions) moved on in between."""
    torch.manual_seed(0)
    collector = worker_collector(TrainConfig(env=KDTEnvConfig(size=8, num_envs=4)))
    batches = iter(collector)
    next(batches)
    state = collector.state_dict()
    assert set(state) == {"carrier", "dynamics", "torch_rng"}
    expected = next(batches).exclude("collector").clone()
    moved_on = next(batches).exclude("collector")
    assert not (moved_on == expected).all()
    collector.load_state_dict(state)
    again = next(batches).exclude("collector")
    collector.shutdown()
    assert (again == expected).all()


def test_a_worker_collector_over_an_env_that_cannot_save_its_episodes_holds_nothing():
    """A gymnasium env has no running state: the resumed run starts fresh episodes."""
    collector = worker_collector(TrainConfig(env=GymEnvConfig(num_envs=2, reward="native")))
    assert collector.state_dict() == {}
    collector.load_state_dict({})  # nothing to continue, nothing changed
    collector.shutdown()
