"""The collector-driven training loop, its configuration, checkpoints and evaluation."""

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
from torchrl_hrl.trainers.evaluation import evaluate, load_agent
from torchrl_hrl.trainers.factories import (
    Agent,
    Losses,
    make_agent,
    make_collector,
    make_compression,
    make_env,
    make_losses,
    make_optimizer,
    make_replay,
)
from torchrl_hrl.trainers.summary import episodes_to_solve, summarise
from torchrl_hrl.trainers.trainer import HRLTrainer, SingleCollectorState
from torchrl_hrl.trainers.updates import HRLUpdater

__all__ = [
    "Agent",
    "CheckpointError",
    "CollectorConfig",
    "EnvConfig",
    "EpisodeLog",
    "HRLTrainer",
    "HRLUpdater",
    "LoggerConfig",
    "LossConfig",
    "Losses",
    "ManagerConfig",
    "ReplayConfig",
    "SingleCollectorState",
    "TrainConfig",
    "episodes_to_solve",
    "evaluate",
    "load_agent",
    "load_checkpoint",
    "make_agent",
    "make_collector",
    "make_compression",
    "make_env",
    "make_losses",
    "make_optimizer",
    "make_replay",
    "save_checkpoint",
    "summarise",
]
