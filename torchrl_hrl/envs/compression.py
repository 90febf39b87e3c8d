"""State compression f: a transform that maps the agent's cell to a region and a cell inside it."""

from __future__ import annotations

import abc
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Categorical, Composite
from torchrl.envs import Transform

from torchrl_hrl import keys
from torchrl_hrl.keys import SetKeysMixin


class StateCompression(SetKeysMixin, Transform, abc.ABC):
    """Interface of a compression: ``position -> (region, local_cell)``.

    Subclasses implement :meth:`compress` and the two sizes; this base class turns that into a
    TorchRL transform. It writes ``region`` and ``local_cell`` next to ``position`` on env
    outputs (reset and step) and, called directly, on any tensordict holding ``position`` and
    optionally ``("next", "position")``, e.g. replay-buffer samples. ``set_keys`` renames the
    three keys.
    """

    @dataclass
    class _AcceptedKeys:
        """Keys of a compression (change with ``set_keys``): reads ``position``, writes
        ``region`` and ``local_cell``."""

        position: NestedKey = keys.POSITION
        region: NestedKey = keys.REGION
        local_cell: NestedKey = keys.LOCAL_CELL

    def __init__(self) -> None:
        super().__init__()
        self._keys_changed()

    def _keys_changed(self) -> None:
        k = self.tensor_keys
        self.in_keys = [k.position]
        self.out_keys = [k.region, k.local_cell]

    @property
    @abc.abstractmethod
    def num_regions(self) -> int:
        """Number of regions (manager states per task stage)."""

    @property
    @abc.abstractmethod
    def cells_per_region(self) -> int:
        """Number of distinct ``local_cell`` values (the worker's input size)."""

    @abc.abstractmethod
    def compress(self, position: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Map long ``[*, 2]`` positions ``(x, y)`` to long ``[*]`` region and local cell."""

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        k = self.tensor_keys
        region, local_cell = self.compress(next_tensordict.get(k.position))
        next_tensordict.set(k.region, region)
        next_tensordict.set(k.local_cell, local_cell)
        return next_tensordict

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        return self._call(tensordict_reset)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._call(tensordict)
        if ("next", self.tensor_keys.position) in tensordict.keys(include_nested=True):
            self._call(tensordict.get("next"))
        return tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        k = self.tensor_keys
        position = observation_spec[k.position]
        shape, device = position.shape[:-1], position.device
        observation_spec[k.region] = Categorical(self.num_regions, shape=shape, device=device)
        observation_spec[k.local_cell] = Categorical(
            self.cells_per_region, shape=shape, device=device
        )
        return observation_spec


class RegionCompression(StateCompression):
    """Tiling of the full ``size x size`` grid (walls included) into ``region_size`` square blocks.

    Regions and cells inside a region are numbered row-major. Key-Door-Treasure 8x8 with blocks
    of 4 gives 4 regions of 16 cells; 16x16 gives 16 regions of 16 cells (the thesis's setting).

    Args:
        size: grid side, walls included.
        region_size: block side; must divide ``size``.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_hrl.envs import KeyDoorTreasureEnv, RegionCompression
        >>> env = TransformedEnv(KeyDoorTreasureEnv(size=16, batch_size=(4,)),
        ...                      RegionCompression(size=16, region_size=4))
        >>> env.reset()["region"].shape
        torch.Size([4])
    """

    def __init__(self, size: int = 8, region_size: int = 4) -> None:
        if not isinstance(size, int) or size < 1:
            raise ValueError(f"size must be a positive integer, got {size!r}")
        if not isinstance(region_size, int) or region_size < 1 or size % region_size:
            divisors = [d for d in range(1, size + 1) if size % d == 0]
            raise ValueError(
                f"region_size must divide size={size} to tile the grid; allowed values "
                f"{divisors}, got {region_size!r}"
            )
        super().__init__()
        self.size = size
        self.region_size = region_size

    @property
    def regions_per_row(self) -> int:
        return self.size // self.region_size

    @property
    def num_regions(self) -> int:
        return self.regions_per_row**2

    @property
    def cells_per_region(self) -> int:
        return self.region_size**2

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        # a tiling smaller than the env's grid would write region ids outside the spec
        high = getattr(observation_spec[self.tensor_keys.position].space, "high", None)
        if high is not None and int(high.max()) >= self.size:
            raise ValueError(
                f"size must cover the env's grid (positions reach {int(high.max())}): "
                f"expected size >= {int(high.max()) + 1}, got {self.size}"
            )
        return super().transform_observation_spec(observation_spec)

    def compress(self, position: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x, y = position[..., 0], position[..., 1]
        k = self.region_size
        region = (y // k) * self.regions_per_row + x // k
        local_cell = (y % k) * k + x % k
        return region, local_cell

    def region_bounds(self, region: int) -> tuple[int, int, int, int]:
        """``(x0, y0, x1, y1)`` cell bounds (inclusive start, exclusive end) of ``region``."""
        if not 0 <= region < self.num_regions:
            raise ValueError(f"region must be in [0, {self.num_regions}), got {region}")
        k = self.region_size
        x0, y0 = (region % self.regions_per_row) * k, (region // self.regions_per_row) * k
        return x0, y0, x0 + k, y0 + k
