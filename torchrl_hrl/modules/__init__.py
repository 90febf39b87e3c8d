"""Options, the tabular manager, the option workers and the hierarchical policy."""

from torchrl_hrl.modules.hierarchical_policy import HierarchicalPolicy, option_state_primer
from torchrl_hrl.modules.manager import TabularManager, completed_options
from torchrl_hrl.modules.option_networks import StackedLinear, StackedMLP
from torchrl_hrl.modules.option_rewards import OptionRewards, option_outcome
from torchrl_hrl.modules.option_termination import OptionTermination
from torchrl_hrl.modules.registry import OptionRegistry
from torchrl_hrl.modules.workers import OptionNetwork, OptionWorkers, WorkerConfig

__all__ = [
    "HierarchicalPolicy",
    "OptionNetwork",
    "OptionRegistry",
    "OptionRewards",
    "OptionTermination",
    "OptionWorkers",
    "StackedLinear",
    "StackedMLP",
    "TabularManager",
    "WorkerConfig",
    "completed_options",
    "option_outcome",
    "option_state_primer",
]
