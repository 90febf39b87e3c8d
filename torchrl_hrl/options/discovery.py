"""Option discovery on the learner: the options a collected batch reveals."""

from __future__ import annotations

from dataclasses import dataclass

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

    Args:
        registry (OptionRegistry): the options; grown in place.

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
        and ``"next"``), ``stage`` (root) and ``event`` (``"next"``)."""

        region: NestedKey = keys.REGION
        stage: NestedKey = keys.STAGE
        event: NestedKey = keys.EVENT

    def __init__(self, registry: OptionRegistry) -> None:
        super().__init__()
        self.registry = registry
        self._keys_changed()

    def _keys_changed(self) -> None:
        k = self.tensor_keys
        self.in_keys = [k.region, k.stage, ("next", k.region), ("next", k.event)]
        self.out_keys = []

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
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
