"""The collector-driven training loop and its hooks, its configuration, checkpoints and
evaluation."""

from torchrl_hrl.envs.family import EnvConfig
from torchrl_hrl.envs.gym.config import GymEnvConfig
from torchrl_hrl.envs.kdt.config import KDTEnvConfig
from torchrl_hrl.envs.minigrid.config import MiniGridEnvConfig
from torchrl_hrl.experiment.acting_state import (
    MultiSyncCollectorState,
    SingleCollectorState,
    WorkerCollector,
)
from torchrl_hrl.experiment.agents import AgentConfig
from torchrl_hrl.experiment.agents.flat import FlatPPOConfig, FlatSILConfig
from torchrl_hrl.experiment.agents.hrl import HRLAgentConfig
from torchrl_hrl.experiment.build import (
    make_agent,
    make_collector,
    make_compression,
    make_env,
    make_losses,
    make_optimizer,
    make_replay,
)
from torchrl_hrl.experiment.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from torchrl_hrl.experiment.config import (
    BudgetConfig,
    CollectorConfig,
    LoggerConfig,
    LossConfig,
    ManagerConfig,
    ReplayConfig,
    TrainConfig,
)
from torchrl_hrl.experiment.episodes import EpisodeLog
from torchrl_hrl.experiment.evaluation import evaluate, load_agent
from torchrl_hrl.experiment.preflight import check_machine
from torchrl_hrl.experiment.resume_policy import ResumeRefusedError
from torchrl_hrl.experiment.run_directory import RunDirectoryError, open_run_directory
from torchrl_hrl.experiment.summary import episodes_to_solve, summarise
from torchrl_hrl.experiment.trainer import HRLTrainer, Trainer, TrainingInterrupted
from torchrl_hrl.learner import Agent, HRLUpdater, Losses, NonFiniteUpdateError

__all__ = [
    "Agent",
    "AgentConfig",
    "BudgetConfig",
    "CheckpointError",
    "CollectorConfig",
    "EnvConfig",
    "EpisodeLog",
    "FlatPPOConfig",
    "FlatSILConfig",
    "GymEnvConfig",
    "HRLAgentConfig",
    "HRLTrainer",
    "HRLUpdater",
    "KDTEnvConfig",
    "LoggerConfig",
    "LossConfig",
    "Losses",
    "ManagerConfig",
    "MiniGridEnvConfig",
    "MultiSyncCollectorState",
    "NonFiniteUpdateError",
    "ReplayConfig",
    "ResumeRefusedError",
    "RunDirectoryError",
    "SingleCollectorState",
    "TrainConfig",
    "Trainer",
    "TrainingInterrupted",
    "WorkerCollector",
    "check_machine",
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
    "open_run_directory",
    "save_checkpoint",
    "summarise",
]
