"""The flat baselines: an actor-critic over one-hot observations, and its PPO and SIL learners
(the SIL one replays whole episodes' returns)."""

from torchrl_hrl.baselines.episode_returns import EpisodeReturns
from torchrl_hrl.baselines.flat_agent import (
    DiscreteInput,
    FlatActorCritic,
    OneHotEncoder,
    discrete_input,
)
from torchrl_hrl.baselines.flat_learners import FlatSILUpdater, PPOUpdater

__all__ = [
    "DiscreteInput",
    "EpisodeReturns",
    "FlatActorCritic",
    "FlatSILUpdater",
    "OneHotEncoder",
    "PPOUpdater",
    "discrete_input",
]
