"""The method, env-agnostic: options and their registry, discovery, termination and rewards, the
tabular manager, the option workers and the hierarchical policy."""

from torchrl_hrl.options.discovery import OptionDiscovery
from torchrl_hrl.options.manager import (
    EpsilonSchedule,
    Exploration,
    MissingOptionStateError,
    TabularManager,
)
from torchrl_hrl.options.policy import HierarchicalPolicy, option_state_primer
from torchrl_hrl.options.registry import OptionKind, OptionRegistry, RegistryOwnershipError
from torchrl_hrl.options.rewards import OptionRewards, WorkerReward, option_outcome
from torchrl_hrl.options.stacked import StackedLinear, StackedMLP
from torchrl_hrl.options.termination import OptionTermination
from torchrl_hrl.options.workers import OptionWorkers, WorkerConfig

__all__ = [
    "EpsilonSchedule",
    "Exploration",
    "HierarchicalPolicy",
    "MissingOptionStateError",
    "OptionDiscovery",
    "OptionKind",
    "OptionRegistry",
    "OptionRewards",
    "OptionTermination",
    "OptionWorkers",
    "RegistryOwnershipError",
    "StackedLinear",
    "StackedMLP",
    "TabularManager",
    "WorkerConfig",
    "WorkerReward",
    "option_outcome",
    "option_state_primer",
]
