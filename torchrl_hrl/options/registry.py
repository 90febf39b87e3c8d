"""The set of discovered options, as fixed-capacity tensors.

Options are never enumerated up front (Algorithm 2.1 of Steccanella et al. 2020): an option exists
once the transition it names has been observed. Every per-option tensor of the project (the
manager's Q-table columns, the workers' batched parameters) is indexed by the ids this registry
hands out, so its capacity is fixed at construction and a discovered option is *activated*, never
appended: shapes stay constant and checkpoints always load.

The registry has one owner, the learner: options are discovered from collected batches
(:class:`~torchrl_hrl.options.OptionDiscovery`, the relabeller) in the process that built it,
and reach the acting side (a collector's workers) as state, through the policy's weights. A copy
in another process, or one whose buffers sit on the ``meta`` device (the stateless policy a
multi-process collector ships to its workers), refuses to register anything.
"""

from __future__ import annotations

import enum
import os
from collections.abc import Callable, Iterable

import torch
from torch import Tensor, nn


class OptionKind(enum.IntEnum):
    """What an option does; ``UNUSED`` marks a free id."""

    UNUSED = -1
    EXPLORATION = 0  # acts at random in its region; one per region, never trained
    NAVIGATION = 1  # z -> z': reach the neighbouring region z'
    TASK = 2  # (z, event): cause a task event inside z


EXPLORATION = OptionKind.EXPLORATION
NAVIGATION = OptionKind.NAVIGATION
TASK = OptionKind.TASK
UNUSED = OptionKind.UNUSED


def capacity_bound(num_regions: int, num_events: int = 3) -> int:
    """The most options a grid's rules can reveal: per region one exploration option and four
    navigation options (one per neighbouring region), plus each task event seen from at most
    three regions. :class:`OptionRegistry`'s default capacity, and the recipe's
    (``manager.capacity=null``)."""
    return 5 * num_regions + 3 * num_events


class RegistryOwnershipError(RuntimeError):
    """An option was registered outside the process that owns the registry."""


class OptionRegistry(nn.Module):
    """Discovers options from batches of transitions and maps them to ids.

    Three kinds of options (:class:`OptionKind`) exist: one exploration option per region,
    registered at construction with ids ``0 .. num_regions - 1`` so that the acting side always
    has an option to run in a region it has not been seen in; a navigation option ``z -> z'`` once
    a move from region ``z`` into ``z'`` was seen; and a task option ``(z, event)`` once a task
    event (``1 .. num_events``) happened in ``z``. Navigation and exploration options of region
    ``z`` are available in every stage of ``z``; a task option only in the stage it was observed
    in.

    For transfer to a new task of the same world, :meth:`make_dormant` makes every navigation
    and task option *dormant*: unavailable everywhere, so the manager never offers it, with its
    id, kind and table entries kept. Observing the same ``(start, target)`` or
    ``(region, event)`` again wakes it (same id, so its trained network is reused) at the
    availability registration gives; options never seen before are registered as usual.

    All state lives in registered buffers, so ``state_dict()`` / ``load_state_dict()`` round-trip
    (dormant options included: they are the active options available nowhere).
    Every method is vectorised: it takes tensors of any batch shape and returns ids of that shape.
    New options get consecutive ids in order of discovery; inside one call they are sorted by
    kind (navigation, task as in :meth:`observe`) and then by (region, target).
    Ids are never reused.

    Args:
        num_regions (int): number of regions of the compression.
        capacity (int, optional): maximum number of options, at least ``num_regions``; exceeding
            it raises ``RuntimeError``. Defaults to :func:`capacity_bound` of the regions and
            events.

    Keyword Args:
        num_stages (int): task stages of the manager's state. Defaults to ``3``.
        num_events (int): task events (ids ``1 .. num_events``; 0 is none). Defaults to ``3``.

    Examples:
        >>> import torch
        >>> from torchrl_hrl.options import OptionRegistry
        >>> registry = OptionRegistry(num_regions=4, capacity=16)
        >>> registry.num_options  # the four exploration options
        4
        >>> registry.observe(
        ...     region=torch.tensor([0, 0]), next_region=torch.tensor([1, 0]),
        ...     stage=torch.tensor([0, 0]), event=torch.tensor([0, 1]))
        >>> registry.num_options  # and navigation 0 -> 1, task (0, key)
        6
        >>> registry.navigation_id(torch.tensor(0), torch.tensor(1))
        tensor(4)
    """

    kind: Tensor
    start_region: Tensor
    target: Tensor
    task_stage: Tensor
    active: Tensor
    navigation_ids: Tensor
    task_ids: Tensor
    available: Tensor
    count: Tensor

    def __init__(
        self,
        *,
        num_regions: int,
        capacity: int | None = None,
        num_stages: int = 3,
        num_events: int = 3,
    ) -> None:
        super().__init__()
        if num_regions < 1:
            raise ValueError(f"num_regions must be >= 1, got {num_regions}.")
        if capacity is None:
            capacity = capacity_bound(num_regions, num_events)
        if capacity < num_regions:
            raise ValueError(
                f"capacity must be >= num_regions={num_regions} (one exploration option per "
                f"region), got {capacity}."
            )
        if num_stages < 1 or num_events < 0:
            raise ValueError(
                f"num_stages must be >= 1 and num_events >= 0, got {num_stages}, {num_events}."
            )
        self.num_regions = num_regions
        self.capacity = capacity
        self.num_stages = num_stages
        self.num_events = num_events
        self._owner_pid = os.getpid()

        def unset(*shape: int) -> Tensor:
            return torch.full(shape, UNUSED, dtype=torch.long)

        self.register_buffer("kind", unset(capacity))
        self.register_buffer("start_region", unset(capacity))
        self.register_buffer("target", unset(capacity))
        self.register_buffer("task_stage", unset(capacity))
        self.register_buffer("active", torch.zeros(capacity, dtype=torch.bool))
        self.register_buffer("navigation_ids", unset(num_regions, num_regions))
        self.register_buffer("task_ids", unset(num_regions, num_events + 1))
        self.register_buffer(
            "available", torch.zeros(num_stages, num_regions, capacity, dtype=torch.bool)
        )
        self.register_buffer("count", torch.zeros((), dtype=torch.long))
        # the exploration options, ids 0 .. num_regions - 1, written directly (no owner check:
        # a registry may be built under torch.device("meta"))
        regions = torch.arange(num_regions, device=self.count.device)
        self.kind[:num_regions] = EXPLORATION
        self.start_region[:num_regions] = regions
        self.active[:num_regions] = True
        self.available[:, regions, regions] = True
        self.count.fill_(num_regions)
        # whether any option is dormant (a Python flag, recounted on load): while none is, the
        # only cost make_dormant adds to registration is reading it
        self._has_dormant = False
        self._listeners: list[Callable[[int], object]] = []

    def on_register(self, listener: Callable[[int], object]) -> None:
        """Calls ``listener(num_options)`` after every registration of new options and every
        load, so that what is stored per option (the workers' layers,
        :meth:`~torchrl_hrl.options.workers.OptionNetwork.hold_options`) follows the registry
        whoever registers. The registry keeps ``listener`` (and what it is bound to) alive."""
        self._listeners.append(listener)

    def _notify(self) -> None:
        for listener in self._listeners:
            listener(self.num_options)

    @property
    def num_options(self) -> int:
        """Number of options discovered so far."""
        return int(self.count)

    @property
    def dormant(self) -> Tensor:
        """Bool ``[capacity]``: the discovered navigation and task options available in no
        ``(stage, region)`` (see :meth:`make_dormant`)."""
        unavailable = ~self.available.flatten(0, 1).any(0)
        return self.active & (self.kind != EXPLORATION) & unavailable

    def make_dormant(self, kinds: Iterable[OptionKind] = (NAVIGATION, TASK)) -> Tensor:
        """Makes every registered option of ``kinds`` (navigation and task options by default)
        unavailable until it is observed again.

        For a new task of the same world: ids, kinds, targets, task stages and the id tables
        stay, so observing an option's transition again (:meth:`observe`, or registering it)
        makes the same id available where its registration did (a navigation option in every
        stage of its start region, a task option in its recorded ``task_stage``). Exploration
        options stay available whatever ``kinds`` says. ``kinds=(TASK,)`` keeps the navigation
        options available: the walls a new task keeps leave their moves as they were, while a
        task option names a sub-goal cell that the new task may have moved. Returns the ids
        made dormant.

        Examples:
            >>> import torch
            >>> from torchrl_hrl.options import OptionRegistry
            >>> registry = OptionRegistry(num_regions=4, capacity=16)
            >>> nav = registry.register_navigation(torch.tensor([0]), torch.tensor([1]))
            >>> registry.make_dormant().tolist()
            [4]
            >>> bool(registry.available[:, 0, 4].any())
            False
            >>> registry.register_navigation(torch.tensor([0]), torch.tensor([1])).tolist()
            [4]
            >>> bool(registry.available[:, 0, 4].all())
            True
        """
        self._check_owner()
        kinds = {OptionKind(kind) for kind in kinds} - {EXPLORATION}
        named = torch.tensor(sorted(kinds), dtype=self.kind.dtype, device=self.kind.device)
        trained = self.active & torch.isin(self.kind, named)
        self.available[..., trained] = False
        # recounted, not set from this call: options an earlier call put to sleep may still be
        self._has_dormant = bool(self.dormant.any())
        return trained.nonzero().squeeze(-1)

    def _wake(self, kind: OptionKind, ids: Tensor) -> None:
        """Makes registered ``ids`` of ``kind`` available where their registration did."""
        if ids.numel() == 0:
            return
        start = self.start_region[ids]
        if kind is NAVIGATION:
            self.available[:, start, ids] = True
        else:
            self.available[self.task_stage[ids], start, ids] = True
        self._has_dormant = bool(self.dormant.any())

    def _load_from_state_dict(self, *args, **kwargs) -> None:
        super()._load_from_state_dict(*args, **kwargs)
        # a stateless (meta) copy never registers, so it needs no count
        self._has_dormant = not self.count.is_meta and bool(self.dormant.any())
        if not self.count.is_meta:
            self._notify()

    def register_navigation(self, start: Tensor, target: Tensor) -> Tensor:
        """Registers navigation options ``start -> target``; returns their ids."""
        if (start == target).any():
            raise ValueError("register_navigation needs start != target for every entry.")
        return self._register(NAVIGATION, self.navigation_ids, start, target)

    def register_task(self, region: Tensor, stage: Tensor, event: Tensor) -> Tensor:
        """Registers task options ``(region, event)`` observed in ``stage``; returns their ids."""
        if ((event < 1) | (event > self.num_events)).any():
            raise ValueError(f"register_task needs events in 1..{self.num_events}.")
        return self._register(TASK, self.task_ids, region, event, stage=stage)

    def observe(self, region: Tensor, next_region: Tensor, stage: Tensor, event: Tensor) -> None:
        """Registers every option a batch of transitions ``region -> next_region`` reveals.

        ``stage`` is the task stage before the transition and ``event`` the task event it caused.
        """
        moved = region != next_region
        if moved.any():
            self.register_navigation(region[moved], next_region[moved])
        happened = event > 0
        if happened.any():
            self.register_task(region[happened], stage[happened], event[happened])

    def _check_owner(self) -> None:
        if self.count.is_meta:
            raise RegistryOwnershipError(
                "OptionRegistry has its buffers on the meta device: this is the stateless copy "
                "of the policy that a multi-process collector ships to its workers. Options are "
                "discovered on the learner from collected batches (OptionDiscovery); workers "
                "receive them with the policy weights (collector.update_policy_weights_())."
            )
        if os.getpid() != self._owner_pid:
            raise RegistryOwnershipError(
                f"OptionRegistry was built in process {self._owner_pid} (the learner, which owns "
                f"option discovery) and cannot register options in process {os.getpid()}. Keep "
                "OptionTermination and the compression on the env side and run OptionDiscovery "
                "on collected batches in the learner; collector workers receive the registry "
                "with the policy weights (collector.update_policy_weights_())."
            )

    def navigation_id(self, start: Tensor, target: Tensor) -> Tensor:
        """Id of the navigation option ``start -> target``, -1 where it is not discovered."""
        return self.navigation_ids[start, target]

    def task_id(self, region: Tensor, event: Tensor) -> Tensor:
        """Id of the task option ``(region, event)``, -1 where it is not discovered."""
        return self.task_ids[region, event]

    @staticmethod
    def exploration_id(region: Tensor) -> Tensor:
        """Id of the exploration option of ``region``: the region's own id (all are registered
        at construction)."""
        return region

    def _register(
        self,
        kind: OptionKind,
        table: Tensor,
        start: Tensor,
        second: Tensor,
        stage: Tensor | None = None,
    ) -> Tensor:
        """Gives ids to the missing ``table[start, second]`` entries, writing ``table`` in place;
        wakes the dormant ones among the present entries."""
        self._check_owner()
        ids = table[start, second]
        missing = ids < 0
        if self._has_dormant:
            self._wake(kind, ids[~missing])
        if not missing.any():
            return ids
        width = table.shape[1]
        keys, inverse = torch.unique(start[missing] * width + second[missing], return_inverse=True)
        first = int(self.count)
        if first + keys.numel() > self.capacity:
            raise RuntimeError(
                f"OptionRegistry is full: {first} options registered, {keys.numel()} new ones need "
                f"more than its capacity of {self.capacity}. Raise OptionRegistry(capacity=...), "
                "the `manager.capacity` key of the recipe config."
            )
        new_ids = torch.arange(first, first + keys.numel(), device=keys.device)
        new_start, new_second = keys // width, keys % width
        table[new_start, new_second] = new_ids
        self.kind[new_ids] = kind
        self.start_region[new_ids] = new_start
        self.active[new_ids] = True
        self.target[new_ids] = new_second
        if kind is NAVIGATION:
            self.available[:, new_start, new_ids] = True
        else:
            # The stage of a task option is the one of its first observation in this batch.
            new_stage = torch.full_like(keys, self.num_stages).scatter_reduce(
                0, inverse, stage[missing], reduce="amin"
            )
            self.task_stage[new_ids] = new_stage
            self.available[new_stage, new_start, new_ids] = True
        self.count += keys.numel()
        self._notify()
        return table[start, second]
