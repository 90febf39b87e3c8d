"""The prioritised replay buffer that feeds the SIL and relabelled-critic updates."""

from __future__ import annotations

from functools import lru_cache

import torch
from torchrl.data import LazyTensorStorage, PrioritizedSampler, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import Sampler

from torchrl_hrl.data.prioritized_sampler import TorchPrioritizedSampler

_BACKENDS = ("auto", "torchrl", "torch")


@lru_cache(maxsize=1)
def prioritized_sampler_backend() -> str:
    """``"torchrl"`` when torchrl's compiled ``PrioritizedSampler`` loads here, else ``"torch"``.

    torchrl's sampler needs its C++ extension, which only loads against the torch it was
    built for; without it the constructor raises ``RuntimeError`` and the pure-torch
    :class:`TorchPrioritizedSampler` takes its place.
    """
    try:
        PrioritizedSampler(1, alpha=1.0, beta=1.0)
    except RuntimeError:
        return "torch"
    return "torchrl"


def make_prioritized_sampler(
    capacity: int,
    *,
    alpha: float,
    beta: float,
    backend: str = "auto",
    device: torch.device | str | None = None,
) -> Sampler:
    """torchrl's ``PrioritizedSampler`` or :class:`TorchPrioritizedSampler`, per ``backend``.

    ``backend`` is ``"auto"`` (whichever :func:`prioritized_sampler_backend` reports),
    ``"torchrl"`` or ``"torch"``.
    """
    if backend not in _BACKENDS:
        raise ValueError(f"backend must be one of {_BACKENDS}, got {backend!r}.")
    if backend == "auto":
        backend = prioritized_sampler_backend()
    if backend == "torchrl":
        return PrioritizedSampler(capacity, alpha=alpha, beta=beta, device=device)
    return TorchPrioritizedSampler(capacity, alpha=alpha, beta=beta, device=device)


class SILReplayBuffer(TensorDictReplayBuffer):
    """torchrl's ``TensorDictReplayBuffer`` whose :meth:`extend` also takes an empty batch: a
    lazy storage is sized by its first items and raises ``IndexError`` on an empty first batch,
    which is what :class:`~torchrl_hrl.data.OptionSegmentRelabeler` returns for a batch in
    which no option segment ended."""

    def extend(self, tensordicts, *args, **kwargs) -> torch.Tensor:
        """``TensorDictReplayBuffer.extend``; an empty batch adds nothing (no indices)."""
        if tensordicts.batch_size.numel() == 0:
            return torch.empty(0, dtype=torch.long, device=tensordicts.device)
        return super().extend(tensordicts, *args, **kwargs)


def make_sil_buffer(
    capacity: int = 10_000,
    batch_size: int = 512,
    *,
    alpha: float = 0.6,
    beta: float = 0.1,
    backend: str = "auto",
    device: torch.device | str = "cpu",
) -> TensorDictReplayBuffer:
    """A prioritised buffer of flat (1-D) transitions, with the SIL paper's defaults: a
    :class:`SILReplayBuffer`, so ``buffer.extend(relabeler(batch))`` needs no check for an
    empty batch.

    Priorities are ``max(R - V, 0)`` as :class:`~torchrl_hrl.objectives.SILLoss` reports them:
    after a loss call, ``buffer.update_priority(sample["index"], out["priority"])``. New
    transitions enter with the largest priority seen so far. Samples carry ``"index"`` and
    the importance weights ``"priority_weight"``.

    Args:
        capacity (int): transitions kept; the oldest are overwritten. Defaults to ``10_000``.
        batch_size (int): transitions per ``sample()``. Defaults to ``512``.

    Keyword Args:
        alpha (float): priority exponent. Defaults to ``0.6``.
        beta (float): importance-correction exponent. Defaults to ``0.1``.
        backend (str): ``"auto"``, ``"torchrl"`` or ``"torch"``, see
            :func:`make_prioritized_sampler`.
        device (torch.device or str): device of the storage and priorities. Defaults to CPU.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_hrl.data import make_sil_buffer
        >>> buffer = make_sil_buffer(capacity=100, batch_size=8)
        >>> _ = buffer.extend(TensorDict({"sil_return": torch.rand(20, 1)}, [20]))
        >>> sample = buffer.sample()
        >>> sample["priority_weight"].shape, sample["index"].shape
        (torch.Size([8]), torch.Size([8]))
    """
    if capacity < 1:
        raise ValueError(f"capacity must be >= 1, got {capacity}.")
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}.")
    return SILReplayBuffer(
        storage=LazyTensorStorage(capacity, device=device),
        sampler=make_prioritized_sampler(
            capacity, alpha=alpha, beta=beta, backend=backend, device=device
        ),
        batch_size=batch_size,
        priority_key="priority",
    )
