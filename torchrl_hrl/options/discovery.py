"""Option discovery on the learner: the options a collected batch reveals."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from torchrl_hrl import keys
from torchrl_hrl.errors import require_keys
from torchrl_hrl.keys import SetKeysMixin
from torchrl_hrl.options.registry import OptionRegistry


class OptionDiscovery(SetKeysMixin, TensorDictModuleBase):
    """Registers every option the transitions of a batch reveal (:meth:`OptionRegistry.observe`).

    A move from region ``z`` into ``z'`` reveals the navigation option ``z -> z'``; a task event
    in ``z`` the task option ``(z, event)``. It runs where the registry lives, on the learner,
    once per collected batch of any shape; the acting side sees the new options after the next
    weight sync (at once with a single-process ``Collector``, which runs the very policy object).
    Transitions never straddle a reset (``"next"`` is the step's outcome, before any reset), so
    the batch can be fed as it comes. A batch without one of its keys raises
    :class:`~torchrl_hrl.errors.MissingKeysError` naming the missing ones.

    **One world.** Options are moves between the regions of one layout, so a batch whose steps
    carry a ``world`` key (the env's digest of its layout, as
    :class:`~torchrl_hrl.envs.kdt.KeyDoorTreasureEnv` observes it) must hold one value, the
    same as every batch before: a ``ValueError`` in one line refuses grids, sub-envs or
    collector workers built on different worlds (``world=`` differs) under one registry. A
    batch without the key is not checked. With ``runs > 1`` (a batched seed group, whose runs'
    regions are numbered apart, :mod:`torchrl_hrl.runs`) the batch's rows are ``runs`` equal
    blocks and each block holds one world, the same as before.

    Args:
        registry (OptionRegistry): the options; grown in place.

    Keyword Args:
        runs (int): independent runs, each owning an equal block of the batch's rows.
            Defaults to 1.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_hrl.options import OptionDiscovery, OptionRegistry
        >>> registry = OptionRegistry(num_regions=4, capacity=16)
        >>> batch = TensorDict({"region": torch.tensor([[0, 1]]), "stage": torch.tensor([[0, 0]]),
        ...     "next": {"region": torch.tensor([[1, 1]]), "event": torch.tensor([[0, 1]])}},
        ...     [1, 2])
        >>> _ = OptionDiscovery(registry)(batch)
        >>> registry.navigation_id(torch.tensor(0), torch.tensor(1)).item(), registry.num_options
        (4, 6)
    """

    @dataclass
    class _AcceptedKeys:
        """Keys read by :class:`OptionDiscovery` (change with ``set_keys``): ``region`` (root
        and ``"next"``), ``stage`` (root), ``event`` (``"next"``) and, where present,
        ``world`` (root)."""

        region: NestedKey = keys.REGION
        stage: NestedKey = keys.STAGE
        event: NestedKey = keys.EVENT
        world: NestedKey = keys.WORLD

    def __init__(self, registry: OptionRegistry, *, runs: int = 1) -> None:
        super().__init__()
        self.registry = registry
        self.runs = runs
        #: The world digest of the first batch that had one (``None`` before it); with
        #: ``runs > 1`` a tensor of one digest per run.
        self.world: int | torch.Tensor | None = None
        self._keys_changed()

    def _keys_changed(self) -> None:
        k = self.tensor_keys
        self.in_keys = [k.region, k.stage, ("next", k.region), ("next", k.event)]
        self.out_keys = []

    def check_world(self, tensordict: TensorDictBase) -> None:
        """``ValueError`` unless every step of ``tensordict`` that carries a world digest is in
        the world of the first such batch (see **One world**)."""
        world = tensordict.get(self.tensor_keys.world, None)
        if world is None:
            return
        if self.runs > 1:
            self._check_run_worlds(world)
            return
        world = world.reshape(-1)
        if self.world is None and world.numel():
            self.world = int(world[0])
        if bool((world != self.world).any()):  # one read-back when all is well
            others = sorted(set(world.tolist()) - {self.world})
            raise ValueError(
                f"{self.tensor_keys.world}: this batch holds steps of world(s) {others} besides "
                f"world {self.world}, under one option registry; build every sub-env and "
                "collector worker with the same world= (set_seed and the collectors' "
                "per-worker seeds move only the stream)"
            )

    def _check_run_worlds(self, world: torch.Tensor) -> None:
        per_run = world.reshape(self.runs, -1)
        if not per_run.shape[1]:
            return
        if self.world is None:
            self.world = per_run[:, 0].clone()
        mixed = (per_run != self.world.unsqueeze(-1)).any(-1)
        if bool(mixed.any()):
            run = int(mixed.nonzero()[0])
            raise ValueError(
                f"{self.tensor_keys.world}: run {run}'s rows hold steps of more than its world "
                f"{int(self.world[run])}; each run's grids must share one world"
            )

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        self.check_world(tensordict)
        return self.observe(tensordict)

    def observe(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Registers the options of ``tensordict``'s transitions, of any rows: :meth:`forward`
        without the world check, for a learner that checks the whole batch and observes some
        of its rows (a batched group's runs that still learn)."""
        region, stage, next_region, event = require_keys(
            tensordict, self.in_keys, "OptionDiscovery", keys.WHERE_KEYS_COME_FROM
        )
        self.registry.observe(
            region=region.reshape(-1),
            next_region=next_region.reshape(-1),
            stage=stage.reshape(-1),
            event=event.reshape(-1),
        )
        return tensordict
