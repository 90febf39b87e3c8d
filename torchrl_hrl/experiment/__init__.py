"""The collector-driven training loop, its configuration, checkpoints and evaluation."""

from torchrl_hrl.envs.family import EnvConfig
from torchrl_hrl.envs.gym.config import GymEnvConfig
from torchrl_hrl.envs.kdt.config import KDTEnvConfig
from torchrl_hrl.envs.minigrid.config import MiniGridEnvConfig
from torchrl_hrl.experiment.agents import AgentConfig
from torchrl_hrl.experiment.agents.flat import FlatPPOConfig, FlatSILConfig
from torchrl_hrl.experiment.agents.hrl import HRLAgentConfig
from torchrl_hrl.experiment.build import (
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
from torchrl_hrl.experiment.checkpoint import (
    CheckpointError,
    load_checkpoint,
    remove_stale_temp_files,
    save_checkpoint,
)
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
from torchrl_hrl.experiment.preflight import check_machine, estimate_memory
from torchrl_hrl.experiment.resume_policy import ResumeRefusedError, ResumeRule, resume_changes
from torchrl_hrl.experiment.run_directory import (
    RunDirectoryError,
    RunLock,
    config_digest,
    open_run_directory,
)
from torchrl_hrl.experiment.summary import episodes_to_solve, summarise
from torchrl_hrl.experiment.trainer import HRLTrainer, SingleCollectorState, TrainingInterrupted
from torchrl_hrl.learner import HRLUpdater, NonFiniteUpdateError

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
    "NonFiniteUpdateError",
    "ReplayConfig",
    "ResumeRefusedError",
    "ResumeRule",
    "RunDirectoryError",
    "RunLock",
    "SingleCollectorState",
    "TrainConfig",
    "TrainingInterrupted",
    "check_machine",
    "config_digest",
    "episodes_to_solve",
    "estimate_memory",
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
    "remove_stale_temp_files",
    "resume_changes",
    "save_checkpoint",
    "summarise",
]
