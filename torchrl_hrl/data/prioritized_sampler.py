"""Proportional prioritised sampling in plain torch, for when torchrl's extension is missing."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.data.replay_buffers.storages import Storage


class TorchPrioritizedSampler(Sampler):
    """Prioritised experience replay (Schaul et al. 2016) over ``torch.multinomial``.

    torchrl's ``PrioritizedSampler`` keeps its priorities in C++ sum/min segment trees; when the
    compiled extension does not load (a wheel built for another torch) it cannot be built at
    all. This sampler behaves the same for a 1-D storage: it stores ``(p + eps) ** alpha``
    per slot, draws indices in proportion to it, gives new entries the largest priority seen
    so far (through ``mark_update``, which the buffer's writer calls), and writes the
    importance weights ``(N * P(i)) ** -beta / max_j (N * P(j)) ** -beta`` under
    ``"priority_weight"``, the key torchrl's sampler uses, so losses cannot tell them apart.
    One draw costs O(capacity) instead of O(log capacity), which is microseconds at the
    1e4-transition capacity of the SIL buffer.

    Args:
        max_capacity (int): number of slots of the storage.
        alpha (float): priority exponent, ``0`` is uniform sampling.
        beta (float): importance-correction exponent, ``0`` is no correction.

    Keyword Args:
        eps (float): added to every priority so none is exactly zero. Defaults to ``1e-8``.
        device (torch.device or str, optional): where the priorities live. Defaults to CPU.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> from torchrl_hrl.data import TorchPrioritizedSampler
        >>> rb = TensorDictReplayBuffer(
        ...     storage=LazyTensorStorage(8),
        ...     sampler=TorchPrioritizedSampler(8, alpha=1.0, beta=0.5),
        ...     batch_size=4)
        >>> _ = rb.extend(TensorDict({"x": torch.arange(4)}, [4]))
        >>> rb.update_priority(torch.arange(4), torch.tensor([0.0, 0.0, 0.0, 1.0]))
        >>> rb.sample()["x"].tolist()
        [3, 3, 3, 3]
    """

    def __init__(
        self,
        max_capacity: int,
        alpha: float,
        beta: float,
        *,
        eps: float = 1e-8,
        device: torch.device | str | None = None,
    ) -> None:
        if max_capacity < 1:
            raise ValueError(f"max_capacity must be >= 1, got {max_capacity}.")
        if alpha < 0:
            raise ValueError(f"alpha must be >= 0, got {alpha}.")
        if beta < 0:
            raise ValueError(f"beta must be >= 0, got {beta}.")
        if eps <= 0:
            raise ValueError(f"eps must be > 0, got {eps}.")
        self._max_capacity = max_capacity
        self._alpha = alpha
        self._beta = beta
        self._eps = eps
        self._device = torch.device(device) if device is not None else torch.device("cpu")
        self._empty()

    def __repr__(self) -> str:
        return f"{type(self).__name__}(alpha={self._alpha}, beta={self._beta}, eps={self._eps})"

    @property
    def alpha(self) -> float:
        return self._alpha

    @property
    def beta(self) -> float:
        """Importance-correction exponent; may be annealed between samples."""
        return self._beta

    @beta.setter
    def beta(self, value: float) -> None:
        if value < 0:
            raise ValueError(f"beta must be >= 0, got {value}.")
        self._beta = value

    @property
    def default_priority(self) -> float:
        """Priority given to new entries: the largest raw priority seen so far (1 at first)."""
        return self._max_priority

    def _empty(self) -> None:
        self._weights = torch.zeros(self._max_capacity, device=self._device)
        self._max_priority = 1.0

    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        if storage.ndim > 1:
            raise ValueError(
                f"{type(self).__name__} needs a 1-D storage, got {storage.ndim} dimensions; "
                "flatten the data before extending the buffer."
            )
        size = len(storage)
        if size == 0:
            raise RuntimeError("Cannot sample from an empty storage.")
        weights = self._weights[:size]
        index = torch.multinomial(weights, batch_size, replacement=True, generator=self._rng)
        # (N P(i))^-beta / max_j (N P(j))^-beta = (w_i / min_j w_j)^-beta
        importance = (weights[index] / weights.min()).pow(-self._beta)
        return index, {"priority_weight": importance}

    @torch.no_grad()
    def update_priority(
        self,
        index: int | torch.Tensor,
        priority: float | torch.Tensor,
        *,
        storage: Storage | None = None,
    ) -> None:
        """Sets the priorities of the entries at ``index`` (a scalar applies to all of them)."""
        index = torch.as_tensor(index, dtype=torch.long, device=self._device).reshape(-1)
        priority = torch.as_tensor(priority, dtype=torch.float, device=self._device).detach()
        priority = priority.reshape(-1).expand_as(index) if priority.numel() == 1 else priority
        if priority.shape != index.shape:
            raise ValueError(
                "priority must be a scalar or hold one value per index, got "
                f"{tuple(priority.shape)} priorities for {index.numel()} indices."
            )
        # writers mark entries they must not touch with -1 (rare: test before compacting)
        keep = index >= 0
        if not bool(keep.all()):
            index, priority = index[keep], priority[keep]
        if index.numel() == 0:
            return
        self._max_priority = max(self._max_priority, float(priority.max()))
        self._weights[index] = (priority + self._eps).pow(self._alpha)

    def mark_update(self, index: int | torch.Tensor, *, storage: Storage | None = None) -> None:
        self.update_priority(index, self.default_priority, storage=storage)

    def state_dict(self) -> dict[str, Any]:
        return {
            "alpha": self._alpha,
            "beta": self._beta,
            "eps": self._eps,
            "max_priority": self._max_priority,
            "weights": self._weights.clone(),
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        weights = state_dict["weights"]
        if weights.shape != self._weights.shape:
            raise ValueError(
                f"state_dict holds {weights.numel()} priorities, this sampler has "
                f"{self._max_capacity} slots."
            )
        self._alpha = state_dict["alpha"]
        self._beta = state_dict["beta"]
        self._eps = state_dict["eps"]
        self._max_priority = state_dict["max_priority"]
        self._weights = weights.to(self._device).clone()

    def dumps(self, path: str | Path) -> None:
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        torch.save(self.state_dict(), path / "prioritized_sampler.pt")

    def loads(self, path: str | Path) -> None:
        # weights_only passed explicitly: TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD cannot turn it off
        state = torch.load(Path(path) / "prioritized_sampler.pt", weights_only=True)
        self.load_state_dict(state)
