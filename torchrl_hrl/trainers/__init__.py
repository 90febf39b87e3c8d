"""The collector-driven training loop, its configuration, checkpoints and evaluation."""

from torchrl_hrl.trainers.agent import Agent, build_agent
from torchrl_hrl.trainers.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from torchrl_hrl.trainers.config import (
    CollectorConfig,
    EnvConfig,
    LoggerConfig,
    LossConfig,
    ManagerConfig,
    ReplayConfig,
    TrainConfig,
)
from torchrl_hrl.trainers.episodes import EpisodeLog
from torchrl_hrl.trainers.summary import episodes_to_solve, summarise
from torchrl_hrl.trainers.trainer import HRLTrainer, evaluate, load_agent

__all__ = [
    "Agent",
    "CheckpointError",
    "CollectorConfig",
    "EnvConfig",
    "EpisodeLog",
    "HRLTrainer",
    "LoggerConfig",
    "LossConfig",
    "ManagerConfig",
    "ReplayConfig",
    "TrainConfig",
    "build_agent",
    "episodes_to_solve",
    "evaluate",
    "load_agent",
    "load_checkpoint",
    "save_checkpoint",
    "summarise",
]
