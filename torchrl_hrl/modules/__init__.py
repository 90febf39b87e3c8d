"""Options, the tabular manager, the option workers and the hierarchical policy."""

from torchrl_hrl.modules.flat_agent import (
    DiscreteInput,
    FlatActorCritic,
    OneHotEncoder,
    discrete_input,
)
from torchrl_hrl.modules.hierarchical_policy import HierarchicalPolicy, option_state_primer
from torchrl_hrl.modules.manager import (
    MissingOptionStateError,
    OptionStateKeys,
    TabularManager,
)
from torchrl_hrl.modules.option_discovery import OptionDiscovery
from torchrl_hrl.modules.option_networks import StackedLinear, StackedMLP
from torchrl_hrl.modules.option_rewards import OptionRewards, WorkerReward, option_outcome
from torchrl_hrl.modules.option_termination import OptionTermination
from torchrl_hrl.modules.registry import OptionKind, OptionRegistry, RegistryOwnershipError
from torchrl_hrl.modules.workers import OptionNetwork, OptionWorkers, WorkerConfig

__all__ = [
    "DiscreteInput",
    "FlatActorCritic",
    "OneHotEncoder",
    "discrete_input",
    "HierarchicalPolicy",
    "MissingOptionStateError",
    "OptionDiscovery",
    "OptionKind",
    "OptionNetwork",
    "OptionRegistry",
    "OptionRewards",
    "OptionStateKeys",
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
