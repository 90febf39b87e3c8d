"""Replay for the workers: the prioritised SIL buffer and HER-style option relabelling."""

from torchrl_hrl.data.option_relabeling import OptionSegmentRelabeler
from torchrl_hrl.data.prioritized_sampler import TorchPrioritizedSampler
from torchrl_hrl.data.segments import segment_returns, steps_to_segment_end
from torchrl_hrl.data.sil_buffer import (
    make_prioritized_sampler,
    make_sil_buffer,
    prioritized_sampler_backend,
)

__all__ = [
    "OptionSegmentRelabeler",
    "TorchPrioritizedSampler",
    "make_prioritized_sampler",
    "make_sil_buffer",
    "prioritized_sampler_backend",
    "segment_returns",
    "steps_to_segment_end",
]
