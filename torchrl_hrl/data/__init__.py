"""Replay for the workers: the prioritised SIL buffer and HER-style option relabelling."""

from torchrl_hrl.data.option_relabeling import OptionSegmentRelabeler
from torchrl_hrl.data.prioritized_sampler import TorchPrioritizedSampler
from torchrl_hrl.data.sil_buffer import SILReplayBuffer, make_sil_buffer

__all__ = [
    "OptionSegmentRelabeler",
    "SILReplayBuffer",
    "TorchPrioritizedSampler",
    "make_sil_buffer",
]
