"""Prioritised replay with a buffer of its own per run, drawn from in one call."""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torch import Tensor


class RunReplayBuffer:
    """``runs`` prioritised replay buffers of ``capacity`` transitions each, held as one
    storage of ``runs * capacity`` slots (run ``r``: slots ``r * capacity ..``).

    Each run's buffer behaves as :class:`~torchrl_hrl.data.TorchPrioritizedSampler` over a
    ring storage: new transitions overwrite that run's oldest and enter with the largest
    priority that run has seen (1 at first), :meth:`sample` draws ``batch_size`` transitions
    of every non-empty run in proportion to ``(priority + eps) ** alpha`` and writes each run's
    importance weights ``(w_i / min_j w_j) ** -beta`` under ``"priority_weight"`` and the slot
    under ``"index"``. One ``torch.multinomial`` call draws for every run: ``runs`` buffers
    of torchrl would cost ``runs`` calls per sample (about 0.7 ms each on the 2-core machine,
    docs/BENCHMARKS.md "Where a run's time goes").

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_hrl.runs import RunReplayBuffer
        >>> buffer = RunReplayBuffer(runs=2, capacity=4, batch_size=3, alpha=0.6, beta=0.1)
        >>> buffer.extend(TensorDict({"x": torch.arange(3)}, [3]), run=torch.tensor([0, 0, 1]))
        >>> sample = buffer.sample()
        >>> sample.batch_size, buffer.run_of(sample["index"]).tolist()
        (torch.Size([6]), [0, 0, 0, 1, 1, 1])
    """

    def __init__(
        self,
        *,
        runs: int,
        capacity: int,
        batch_size: int,
        alpha: float,
        beta: float,
        eps: float = 1e-8,
        device: torch.device | str = "cpu",
    ) -> None:
        for name, value in (("runs", runs), ("capacity", capacity), ("batch_size", batch_size)):
            if value < 1:
                raise ValueError(f"{name} must be >= 1, got {value}.")
        if alpha < 0 or beta < 0 or eps <= 0:
            raise ValueError(
                f"alpha and beta must be >= 0 and eps > 0, got {alpha}, {beta}, {eps}."
            )
        self.runs, self.capacity, self.batch_size = runs, capacity, batch_size
        self.alpha, self.beta, self.eps = alpha, beta, eps
        self._storage: TensorDictBase | None = None  # allocated from the first transitions
        self.device = torch.device(device)
        self._weights = torch.zeros(runs, capacity, device=self.device)
        self._sizes = torch.zeros(runs, dtype=torch.long, device=self.device)
        self._cursors = torch.zeros(runs, dtype=torch.long, device=self.device)
        self._max_priority = torch.ones(runs, device=self.device)

    def __len__(self) -> int:
        return int(self._sizes.sum())

    def run_of(self, index: Tensor) -> Tensor:
        """The run of each slot."""
        return index // self.capacity

    def run_sizes(self) -> Tensor:
        """Transitions held per run, ``[runs]``."""
        return self._sizes.clone()

    def extend(self, data: TensorDictBase, run: Tensor) -> None:
        """Write the flat transitions ``data`` into the buffers of their runs (``run``, one per
        transition), each run's in order."""
        if data.batch_size.numel() == 0 or data.shape[0] == 0:
            return
        order = torch.sort(run, stable=True).indices
        data, run = data[order], run[order]
        added = torch.bincount(run, minlength=self.runs)
        first = torch.cumsum(added, 0) - added
        rank = torch.arange(run.numel(), device=self.device) - first[run]
        slot = run * self.capacity + (self._cursors[run] + rank) % self.capacity
        if self._storage is None:
            self._storage = data[:1].expand(self.runs * self.capacity).clone().zero_()
        self._storage[slot] = data
        self._weights.view(-1)[slot] = (self._max_priority[run] + self.eps).pow(self.alpha)
        self._sizes = (self._sizes + added).clamp_max(self.capacity)
        self._cursors = (self._cursors + added) % self.capacity

    def sample(self, runs: Tensor | None = None, keys: list | None = None) -> TensorDictBase:
        """``batch_size`` transitions of each run that holds any (of those where ``runs``, bool
        ``[runs]``, is set), run by run; with ``keys`` only those entries (a loss's ``in_keys``:
        the SIL loss reads 4 of the 19 a relabelled transition holds)."""
        drawn = self._sizes > 0 if runs is None else (self._sizes > 0) & runs.to(self.device)
        filled = drawn.nonzero().squeeze(-1)
        if filled.numel() == 0:
            raise RuntimeError("Cannot sample from an empty buffer.")
        weights = self._weights if filled.numel() == self.runs else self._weights[filled]
        index = torch.multinomial(weights, self.batch_size, replacement=True)
        # a slot not held yet has weight 0 and a held one more (eps > 0): a run whose smallest
        # weight is 0 is not full, and only then are its empty slots left out of the minimum
        smallest = weights.amin(-1, keepdim=True)
        if not bool(smallest.all()):
            held = torch.arange(self.capacity, device=self.device) < self._sizes[filled, None]
            smallest = weights.masked_fill(~held, float("inf")).amin(-1, keepdim=True)
        importance = (weights.gather(1, index) / smallest).pow(-self.beta)
        slot = (filled.unsqueeze(-1) * self.capacity + index).reshape(-1)
        # index_select per entry: a third of what indexing the tensordict costs (0.07 against
        # 0.16-0.19 ms for 5,120 rows of 4 entries on the 2-core machine)
        source = self._storage if keys is None else self._storage.select(*keys)
        entries = {name: source.get(name).index_select(0, slot) for name in source.keys(True, True)}
        entries |= {"index": slot, "priority_weight": importance.reshape(-1)}
        return TensorDict(entries, batch_size=[slot.numel()], device=self._storage.device)

    @torch.no_grad()
    def update_priority(self, index: Tensor, priority: Tensor) -> None:
        """New priorities of the slots ``index`` (each run's largest seen follows them)."""
        priority = priority.detach().reshape(-1).float()
        run = self.run_of(index)
        self._max_priority = self._max_priority.scatter_reduce(0, run, priority, reduce="amax")
        self._weights.view(-1)[index] = (priority + self.eps).pow(self.alpha)

    def state_dict(self) -> dict:
        return {
            "storage": self._storage,
            "weights": self._weights.clone(),
            "sizes": self._sizes.clone(),
            "cursors": self._cursors.clone(),
            "max_priority": self._max_priority.clone(),
        }

    def load_state_dict(self, state: dict) -> None:
        if state["weights"].shape != self._weights.shape:
            raise ValueError(
                f"the saved buffer holds {tuple(state['weights'].shape)} slots (runs, capacity), "
                f"this one {tuple(self._weights.shape)}."
            )
        storage = state["storage"]
        self._storage = None if storage is None else storage.to(self.device).clone()
        self._weights = state["weights"].to(self.device).clone()
        self._sizes = state["sizes"].to(self.device).clone()
        self._cursors = state["cursors"].to(self.device).clone()
        self._max_priority = state["max_priority"].to(self.device).clone()
