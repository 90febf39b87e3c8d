"""The set of discovered options, as fixed-capacity tensors.

Options are never enumerated up front (Algorithm 2.1 of Steccanella et al. 2020): an option exists
once the transition it names has been observed. Every per-option tensor of the project (the
manager's Q-table columns, the workers' batched parameters) is indexed by the ids this registry
hands out, so its capacity is fixed at construction and a discovered option is *activated*, never
appended: shapes stay constant and checkpoints always load.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

EXPLORATION = 0
NAVIGATION = 1
TASK = 2
UNUSED = -1

NUM_STAGES = 3
NUM_EVENTS = 3


class OptionRegistry(nn.Module):
    """Discovers options from batches of transitions and maps them to ids.

    Three kinds of options exist: one exploration option per discovered region (kind 0), a
    navigation option ``z -> z'`` once a move from region ``z`` into ``z'`` was seen (kind 1), and a
    task option ``(z, event)`` once a task event (1 key, 2 door, 3 goal) happened in ``z`` (kind 2).
    Navigation and exploration options of region ``z`` are available in every stage of ``z``; a task
    option only in the stage it was observed in.

    All state lives in registered buffers, so ``state_dict()`` / ``load_state_dict()`` round-trip.
    Every method is vectorised: it takes tensors of any batch shape and returns ids of that shape.
    New options get consecutive ids in order of discovery; inside one call they are sorted by
    kind (exploration, navigation, task as in :meth:`observe`) and then by (region, target).
    Ids are never reused.

    Args:
        num_regions (int): number of regions of the compression.
        capacity (int): maximum number of options; exceeding it raises ``RuntimeError``.

    Examples:
        >>> import torch
        >>> registry = OptionRegistry(num_regions=4, capacity=16)
        >>> registry.observe(
        ...     region=torch.tensor([0, 0]), next_region=torch.tensor([1, 0]),
        ...     stage=torch.tensor([0, 0]), event=torch.tensor([0, 1]))
        >>> registry.num_options  # explore 0, explore 1, navigation 0 -> 1, task (0, key)
        4
        >>> registry.navigation_id(torch.tensor(0), torch.tensor(1))
        tensor(2)
    """

    kind: Tensor
    start_region: Tensor
    target: Tensor
    task_stage: Tensor
    active: Tensor
    navigation_ids: Tensor
    task_ids: Tensor
    explore_ids: Tensor
    available: Tensor
    count: Tensor

    def __init__(self, *, num_regions: int, capacity: int) -> None:
        super().__init__()
        if num_regions < 1:
            raise ValueError(f"num_regions must be >= 1, got {num_regions}.")
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}.")
        self.num_regions = num_regions
        self.capacity = capacity

        def unset(*shape: int) -> Tensor:
            return torch.full(shape, UNUSED, dtype=torch.long)

        self.register_buffer("kind", unset(capacity))
        self.register_buffer("start_region", unset(capacity))
        self.register_buffer("target", unset(capacity))
        self.register_buffer("task_stage", unset(capacity))
        self.register_buffer("active", torch.zeros(capacity, dtype=torch.bool))
        self.register_buffer("navigation_ids", unset(num_regions, num_regions))
        self.register_buffer("task_ids", unset(num_regions, NUM_EVENTS + 1))
        self.register_buffer("explore_ids", unset(num_regions))
        self.register_buffer(
            "available", torch.zeros(NUM_STAGES, num_regions, capacity, dtype=torch.bool)
        )
        self.register_buffer("count", torch.zeros((), dtype=torch.long))

    @property
    def num_options(self) -> int:
        """Number of options discovered so far."""
        return int(self.count)

    def register_exploration(self, region: Tensor) -> Tensor:
        """Registers the exploration option of every region in ``region``; returns their ids."""
        return self._register(
            EXPLORATION, self.explore_ids.unsqueeze(-1), region, torch.zeros_like(region)
        )

    def register_navigation(self, start: Tensor, target: Tensor) -> Tensor:
        """Registers navigation options ``start -> target``; returns their ids."""
        if (start == target).any():
            raise ValueError("register_navigation needs start != target for every entry.")
        return self._register(NAVIGATION, self.navigation_ids, start, target)

    def register_task(self, region: Tensor, stage: Tensor, event: Tensor) -> Tensor:
        """Registers task options ``(region, event)`` observed in ``stage``; returns their ids."""
        if ((event < 1) | (event > NUM_EVENTS)).any():
            raise ValueError(f"register_task needs events in 1..{NUM_EVENTS}.")
        return self._register(TASK, self.task_ids, region, event, stage=stage)

    def observe(self, region: Tensor, next_region: Tensor, stage: Tensor, event: Tensor) -> None:
        """Registers every option a batch of transitions ``region -> next_region`` reveals.

        ``stage`` is the task stage before the transition and ``event`` the task event it caused.
        """
        self.register_exploration(torch.cat([region.reshape(-1), next_region.reshape(-1)]))
        moved = region != next_region
        if moved.any():
            self.register_navigation(region[moved], next_region[moved])
        happened = event > 0
        if happened.any():
            self.register_task(region[happened], stage[happened], event[happened])

    def navigation_id(self, start: Tensor, target: Tensor) -> Tensor:
        """Id of the navigation option ``start -> target``, -1 where it is not discovered."""
        return self.navigation_ids[start, target]

    def task_id(self, region: Tensor, event: Tensor) -> Tensor:
        """Id of the task option ``(region, event)``, -1 where it is not discovered."""
        return self.task_ids[region, event]

    def exploration_id(self, region: Tensor) -> Tensor:
        """Id of the exploration option of ``region``, -1 where it is not discovered."""
        return self.explore_ids[region]

    def _register(
        self, kind: int, table: Tensor, start: Tensor, second: Tensor, stage: Tensor | None = None
    ) -> Tensor:
        """Gives ids to the missing ``table[start, second]`` entries, writing ``table`` in place."""
        ids = table[start, second]
        missing = ids < 0
        if not missing.any():
            return ids
        width = table.shape[1]
        keys, inverse = torch.unique(start[missing] * width + second[missing], return_inverse=True)
        first = int(self.count)
        if first + keys.numel() > self.capacity:
            raise RuntimeError(
                f"OptionRegistry is full: {first} options registered, {keys.numel()} new ones need "
                f"more than its capacity of {self.capacity}. Raise OptionRegistry(capacity=...), "
                f"the `manager.capacity` key of the recipe config."
            )
        new_ids = torch.arange(first, first + keys.numel(), device=keys.device)
        new_start, new_second = keys // width, keys % width
        table[new_start, new_second] = new_ids
        self.kind[new_ids] = kind
        self.start_region[new_ids] = new_start
        self.active[new_ids] = True
        if kind == EXPLORATION:
            self.available[:, new_start, new_ids] = True
        elif kind == NAVIGATION:
            self.target[new_ids] = new_second
            self.available[:, new_start, new_ids] = True
        else:
            # The stage of a task option is the one of its first observation in this batch.
            new_stage = torch.full_like(keys, NUM_STAGES).scatter_reduce(
                0, inverse, stage[missing], reduce="amin"
            )
            self.target[new_ids] = new_second
            self.task_stage[new_ids] = new_stage
            self.available[new_stage, new_start, new_ids] = True
        self.count += keys.numel()
        return table[start, second]
