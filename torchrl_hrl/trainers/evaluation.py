"""Greedy evaluation of a run's checkpoint."""

from __future__ import annotations

from pathlib import Path

import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_hrl import keys
from torchrl_hrl.trainers.checkpoint import CHECKPOINT_NAME, load_checkpoint
from torchrl_hrl.trainers.config import TrainConfig
from torchrl_hrl.trainers.episodes import EpisodeLog
from torchrl_hrl.trainers.factories import Agent, make_agent, make_env


def load_agent(run_dir: str | Path, *, num_envs: int) -> tuple[TrainConfig, Agent, TransformedEnv]:
    """The trained agent of a run's checkpoint, and a fresh env of ``num_envs`` grids with the
    run's layout (it is drawn from the run's seed)."""
    state = load_checkpoint(Path(run_dir) / CHECKPOINT_NAME)
    config = TrainConfig.from_dict(state["config"])
    agent = make_agent(config)
    learner = state["learner"]
    agent.registry.load_state_dict(learner["registry"])
    agent.manager.load_state_dict(learner["manager"])
    agent.workers.load_state_dict(learner["workers"])
    return config, agent, make_env(config, num_envs=num_envs)


def evaluate(run_dir: str | Path, *, episodes: int = 10) -> list[dict]:
    """Greedy episodes (no epsilon, no exploration option, the most likely action) of a run's
    checkpoint, one per grid; returns their episode rows (as in ``episodes.csv``)."""
    config, agent, env = load_agent(run_dir, num_envs=episodes)
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        rollout = env.rollout(
            config.env.max_steps,
            agent.policy,
            break_when_any_done=False,
            break_when_all_done=True,
        )
    done = rollout.get(("next", keys.DONE))
    first_done = done & (done.cumsum(-2) == 1)  # each grid's first episode only
    rollout.set(("next", keys.DONE), first_done)
    log = EpisodeLog(limit=episodes)
    log.record(rollout, wall_s=0.0)
    return log.rows
