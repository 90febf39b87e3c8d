"""TorchRL components for hierarchical RL with options over a state compression.

The front door: the building blocks a user composes, from the env to the losses.
``examples/compose_by_hand.py`` assembles all of them, top to bottom::

    from torchrl_hrl import (KeyDoorTreasureEnv, RegionCompression, OptionRegistry,
        TabularManager, OptionWorkers, WorkerConfig, HierarchicalPolicy, OptionTermination,
        option_state_primer, OptionDiscovery, WorkerReward, OptionSegmentRelabeler,
        make_sil_buffer, SILLoss, RelabeledValueLoss, make_worker_a2c_loss, keys)

The method's parts are imported here. The application's (``Trainer``, ``TrainConfig`` and the
hierarchy's learner ``HRLUpdater``, from :mod:`torchrl_hrl.experiment` and
:mod:`torchrl_hrl.learner`) are imported on first use, so that ``import torchrl_hrl`` stays
cheap: it imports neither MiniGrid, matplotlib, networkx nor the run machinery. More parts
live in the subpackages: other compressions in :mod:`torchrl_hrl.compression`, the env
families in :mod:`torchrl_hrl.envs`, the flat baselines in :mod:`torchrl_hrl.baselines`.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from torchrl_hrl import keys
from torchrl_hrl.compression import ConnectedRegionCompression, RegionCompression
from torchrl_hrl.data import OptionSegmentRelabeler, make_sil_buffer
from torchrl_hrl.envs.kdt import KeyDoorTreasureEnv  # also registers the gymnasium ids
from torchrl_hrl.objectives import RelabeledValueLoss, SILLoss, make_worker_a2c_loss
from torchrl_hrl.options import (
    HierarchicalPolicy,
    OptionDiscovery,
    OptionKind,
    OptionRegistry,
    OptionRewards,
    OptionTermination,
    OptionWorkers,
    TabularManager,
    WorkerConfig,
    WorkerReward,
    option_state_primer,
)

if TYPE_CHECKING:
    from torchrl_hrl.experiment.config import TrainConfig
    from torchrl_hrl.experiment.trainer import Trainer
    from torchrl_hrl.learner import HRLUpdater

__version__ = "0.1.0"

# The application's names, imported on first access (PEP 562): name -> defining module.
_LAZY = {
    "HRLUpdater": "torchrl_hrl.learner",
    "Trainer": "torchrl_hrl.experiment.trainer",
    "TrainConfig": "torchrl_hrl.experiment.config",
}

__all__ = [
    "ConnectedRegionCompression",
    "HRLUpdater",
    "HierarchicalPolicy",
    "KeyDoorTreasureEnv",
    "OptionDiscovery",
    "OptionKind",
    "OptionRegistry",
    "OptionRewards",
    "OptionSegmentRelabeler",
    "OptionTermination",
    "OptionWorkers",
    "RegionCompression",
    "RelabeledValueLoss",
    "SILLoss",
    "TabularManager",
    "TrainConfig",
    "Trainer",
    "WorkerConfig",
    "WorkerReward",
    "keys",
    "make_sil_buffer",
    "make_worker_a2c_loss",
    "option_state_primer",
]


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module 'torchrl_hrl' has no attribute {name!r}")
    value = getattr(importlib.import_module(_LAZY[name]), name)
    globals()[name] = value  # later accesses skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
