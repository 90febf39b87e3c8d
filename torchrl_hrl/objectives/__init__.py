"""Losses for the workers: SIL, the relabelled critic and A2C on the worker MDP."""

from torchrl_hrl.objectives.relabeled_value import RelabeledValueLoss
from torchrl_hrl.objectives.sil import SILLoss
from torchrl_hrl.objectives.worker_a2c import make_worker_a2c_loss

__all__ = ["RelabeledValueLoss", "SILLoss", "make_worker_a2c_loss"]
