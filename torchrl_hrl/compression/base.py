"""State compression f: a transform that maps an observation to a region and a cell inside it."""

from __future__ import annotations

import abc
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Categorical, Composite
from torchrl.envs import Transform

from torchrl_hrl import keys
from torchrl_hrl.keys import SetKeysMixin


def _next_key(key: NestedKey) -> tuple[str, ...]:
    """``key`` under ``"next"``, flat (``("next", "a", "b")`` for ``("a", "b")``)."""
    return ("next", *key) if isinstance(key, tuple) else ("next", key)


#: Facings of an oriented observation (MiniGrid's ``agent_dir``: 0 east, 1 south, 2 west,
#: 3 north); an oriented compression's local cell is ``cell * DIRECTIONS + direction``.
DIRECTIONS = 4


class StateCompression(SetKeysMixin, Transform, abc.ABC):
    """Interface of a compression: ``in_keys -> (region, local_cell)``.

    Subclasses implement :meth:`compress` and the two sizes; this base class turns that into a
    TorchRL transform. It writes ``region`` and ``local_cell`` next to its inputs (by default
    ``position``) on env outputs (reset and step) and, called directly, on any tensordict
    holding them and optionally their ``"next"`` copies, e.g. replay-buffer samples.
    ``set_keys`` renames the three keys.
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
    def compress(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Map the tensors of ``in_keys`` (by default long ``[*, 2]`` positions ``(x, y)``) to
        long ``[*]`` region and local cell."""

    def _compress_tensordict(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, ...]:
        return self.compress(*(tensordict.get(key) for key in self.in_keys))

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        k = self.tensor_keys
        region, local_cell = self._compress_tensordict(next_tensordict)
        next_tensordict.set(k.region, region)
        next_tensordict.set(k.local_cell, local_cell)
        return next_tensordict

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        return self._call(tensordict_reset)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._call(tensordict)
        if _next_key(self.in_keys[0]) in tensordict.keys(include_nested=True):
            self._call(tensordict.get("next"))
        return tensordict

    def _write_specs(
        self, observation_spec: Composite, shape: torch.Size, device: torch.device | None
    ) -> Composite:
        k = self.tensor_keys
        observation_spec[k.region] = Categorical(self.num_regions, shape=shape, device=device)
        observation_spec[k.local_cell] = Categorical(
            self.cells_per_region, shape=shape, device=device
        )
        return observation_spec

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        position = observation_spec[self.tensor_keys.position]
        return self._write_specs(observation_spec, position.shape[:-1], position.device)


class RegionCompression(StateCompression):
    """Tiling of a ``width x height`` grid (walls included) into square blocks of side
    ``region_size``.

    Blocks and the cells inside a block are numbered row-major:
    ``region = (y // k) * ceil(width / k) + x // k`` and ``local_cell = (y % k) * k + x % k``
    for ``k = region_size``. A side that ``k`` does not divide ends in a ragged row or column
    of smaller blocks: they are regions of their own (ids stay dense, ``0 .. num_regions - 1``)
    and keep the numbering of a full block, so their local cells are a subset of
    ``0 .. k * k - 1`` and ``cells_per_region`` is ``k * k`` everywhere. Key-Door-Treasure 8x8
    with blocks of 4 gives 4 regions of 16 cells; 16x16 gives 16 (the thesis's setting); 10x10
    gives 9, the last row and column of blocks 2 cells thick.

    Positions are read from ``position`` (rename it with ``set_keys``), any integer dtype,
    ``[*, 2]`` as ``(x, y)``; region and local cell are int64.

    Args:
        size: grid side, walls included, or ``(width, height)`` for a rectangular grid.
        region_size: block side.

    Examples:
        >>> import torch
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_hrl import KeyDoorTreasureEnv, RegionCompression
        >>> env = TransformedEnv(KeyDoorTreasureEnv(size=16, batch_size=(4,)),
        ...                      RegionCompression(size=16, region_size=4))
        >>> env.reset()["region"].shape
        torch.Size([4])
        >>> ragged = RegionCompression(size=10, region_size=4)
        >>> ragged.num_regions, ragged.cells_per_region
        (9, 16)
        >>> ragged.compress(torch.tensor([[9, 9]]))
        (tensor([8]), tensor([5]))
    """

    #: Whether the class tiles grids that ``region_size`` does not divide, and rectangular
    #: ones. A subclass inherits ``False`` unless its own body sets it: subclasses may build
    #: per-block views that assume full blocks on a square grid (as
    #: :class:`~torchrl_hrl.compression.ConnectedRegionCompression` does), so they keep the old
    #: argument checks until they say otherwise.
    any_grid: ClassVar[bool] = True

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls.any_grid = cls.__dict__.get("any_grid", False)

    def __init__(self, size: int | tuple[int, int] = 8, region_size: int = 4) -> None:
        if not self.any_grid:
            self._check_full_blocks(size, region_size)
        sides = (size, size) if isinstance(size, int) else size
        if not (
            isinstance(sides, (tuple, list))
            and len(sides) == 2
            and all(isinstance(s, int) and s >= 1 for s in sides)
        ):
            raise ValueError(
                f"size must be a positive integer or a pair (width, height) of them, got {size!r}"
            )
        if not isinstance(region_size, int) or region_size < 1:
            raise ValueError(f"region_size must be a positive integer, got {region_size!r}")
        super().__init__()
        self.size = size
        self.width, self.height = sides
        self.region_size = region_size

    @staticmethod
    def _check_full_blocks(size: Any, region_size: Any) -> None:
        """The arguments of a square grid that blocks of ``region_size`` tile exactly."""
        if not isinstance(size, int) or size < 1:
            raise ValueError(f"size must be a positive integer, got {size!r}")
        if not isinstance(region_size, int) or region_size < 1 or size % region_size:
            divisors = [d for d in range(1, size + 1) if size % d == 0]
            raise ValueError(
                f"region_size must divide size={size} to tile the grid; allowed values "
                f"{divisors}, got {region_size!r}"
            )

    @property
    def regions_per_row(self) -> int:
        return -(-self.width // self.region_size)

    @property
    def regions_per_column(self) -> int:
        return -(-self.height // self.region_size)

    @property
    def num_regions(self) -> int:
        return self.regions_per_row * self.regions_per_column

    @property
    def cells_per_region(self) -> int:
        return self.region_size**2

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        # a tiling smaller than the env's grid would write region ids outside the spec
        high = getattr(observation_spec[self.tensor_keys.position].space, "high", None)
        if high is not None:
            reach = (int(high[..., 0].max()), int(high[..., 1].max()))
            if reach[0] >= self.width or reach[1] >= self.height:
                if isinstance(self.size, int):
                    reached, needed = max(reach), max(reach) + 1
                else:
                    reached, needed = reach, (reach[0] + 1, reach[1] + 1)
                raise ValueError(
                    f"size must cover the env's grid (positions reach {reached}): "
                    f"expected size >= {needed}, got {self.size}"
                )
        return super().transform_observation_spec(observation_spec)

    def compress(self, position: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if (
            position.dtype.is_floating_point
            or position.dtype.is_complex
            or (position.dtype == torch.bool)
        ):
            raise TypeError(
                f"{type(self).__name__} reads integer cells; {self.tensor_keys.position!r} has "
                f"dtype {position.dtype}"
            )
        if position.dim() == 0 or position.shape[-1] != 2:
            raise ValueError(
                f"{type(self).__name__} reads cells (x, y) in the last dimension; "
                f"{self.tensor_keys.position!r} has shape {tuple(position.shape)}"
            )
        position = position.long()
        x, y = position[..., 0], position[..., 1]
        k = self.region_size
        region = (y // k) * self.regions_per_row + x // k
        local_cell = (y % k) * k + x % k
        return region, local_cell

    def region_bounds(self, region: int) -> tuple[int, int, int, int]:
        """``(x0, y0, x1, y1)`` cell bounds (inclusive start, exclusive end) of ``region``;
        a ragged block ends at the grid's edge."""
        if not 0 <= region < self.num_regions:
            raise ValueError(f"region must be in [0, {self.num_regions}), got {region}")
        k = self.region_size
        x0, y0 = (region % self.regions_per_row) * k, (region // self.regions_per_row) * k
        return x0, y0, min(x0 + k, self.width), min(y0 + k, self.height)


def _function_name(fn: Callable[..., Any]) -> str:
    qualname = getattr(fn, "__qualname__", None)
    module = getattr(fn, "__module__", None)
    if qualname is None:
        return repr(fn)
    return f"{module}.{qualname}" if module else qualname


class CallableCompression(StateCompression):
    """A compression given as a function, for an env's own observation (no subclass needed).

    ``fn`` receives the tensors of ``in_keys``, in order, from one level of a tensordict (the
    root or ``"next"``), batch shape ``[*B]``, and returns ``(region, local_cell)``: int64
    tensors of shape ``[*B]`` with values in ``[0, num_regions)`` and
    ``[0, cells_per_region)``. E.g. on MiniGrid the agent's position picks a block and the
    cell inside it together with the direction makes the local cell. Outputs are checked on
    every call and a violation raises naming ``fn``: type and shape checks cost nothing, the
    range check one device synchronisation (``check_range=False`` skips it once ``fn`` is
    trusted). ``set_keys`` renames ``region`` and ``local_cell``; the inputs are ``in_keys``.

    Args:
        fn: ``fn(*tensors) -> (region, local_cell)``; an ``nn.Module`` becomes a submodule.
        num_regions: number of regions.
        cells_per_region: number of local cells.
        in_keys: the keys whose tensors ``fn`` gets (default ``("position",)``).
        check_range: check that the outputs lie in range.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_hrl.compression import CallableCompression
        >>> def halves(position, direction):  # left or right half of a 6x6 grid, and a heading
        ...     x, y = position[..., 0], position[..., 1]
        ...     return x // 3, ((y * 3 + x % 3) * 4 + direction).long()
        >>> compression = CallableCompression(
        ...     halves, num_regions=2, cells_per_region=6 * 3 * 4,
        ...     in_keys=["agent_pos", "direction"])
        >>> td = TensorDict({"agent_pos": torch.tensor([[4, 1]]),
        ...                  "direction": torch.tensor([2])}, batch_size=[1])
        >>> compression(td)["region"], td["local_cell"]
        (tensor([1]), tensor([18]))
    """

    @dataclass
    class _AcceptedKeys:
        """Keys written by :class:`CallableCompression` (change with ``set_keys``); its inputs
        are its ``in_keys``."""

        region: NestedKey = keys.REGION
        local_cell: NestedKey = keys.LOCAL_CELL

    def __init__(
        self,
        fn: Callable[..., tuple[torch.Tensor, torch.Tensor]],
        *,
        num_regions: int,
        cells_per_region: int,
        in_keys: Sequence[NestedKey] = (keys.POSITION,),
        check_range: bool = True,
    ) -> None:
        if not callable(fn):
            raise TypeError(f"fn must be callable, got {fn!r}")
        for name, value in (("num_regions", num_regions), ("cells_per_region", cells_per_region)):
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        in_keys = [in_keys] if isinstance(in_keys, (str, tuple)) else list(in_keys)
        if not in_keys:
            raise ValueError("in_keys must name at least one key for fn to read")
        self._input_keys = in_keys  # read by _keys_changed during super().__init__()
        super().__init__()
        self.fn = fn
        self._num_regions = num_regions
        self._cells_per_region = cells_per_region
        self.check_range = check_range

    def _keys_changed(self) -> None:
        k = self.tensor_keys
        self.in_keys = self._input_keys
        self.out_keys = [k.region, k.local_cell]

    @property
    def num_regions(self) -> int:
        return self._num_regions

    @property
    def cells_per_region(self) -> int:
        return self._cells_per_region

    def _error(self, problem: str) -> str:
        return f"CallableCompression: {_function_name(self.fn)} {problem}"

    def compress(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.fn(*inputs)
        if not (
            isinstance(out, (tuple, list))
            and len(out) == 2
            and all(isinstance(t, torch.Tensor) for t in out)
        ):
            raise TypeError(
                self._error(f"must return two tensors (region, local_cell), returned {out!r}")
            )
        region, local_cell = out
        for name, tensor in (("region", region), ("local_cell", local_cell)):
            if tensor.dtype != torch.long:
                raise TypeError(
                    self._error(f"returned {name} of dtype {tensor.dtype}; expected torch.int64")
                )
        if region.shape != local_cell.shape:
            raise ValueError(
                self._error(
                    f"returned region of shape {tuple(region.shape)} and local_cell of shape "
                    f"{tuple(local_cell.shape)}; expected one shape"
                )
            )
        if self.check_range:
            for name, tensor, n in (
                ("region", region, self.num_regions),
                ("local_cell", local_cell, self.cells_per_region),
            ):
                if bool(((tensor < 0) | (tensor >= n)).any()):
                    raise ValueError(
                        self._error(
                            f"returned {name} values outside [0, {n}): min "
                            f"{int(tensor.min())}, max {int(tensor.max())}"
                        )
                    )
        return region, local_cell

    def _compress_tensordict(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, ...]:
        region, local_cell = super()._compress_tensordict(tensordict)
        if region.shape != tensordict.batch_size:
            raise ValueError(
                self._error(
                    f"returned region and local_cell of shape {tuple(region.shape)}; expected "
                    f"the batch shape {tuple(tensordict.batch_size)}"
                )
            )
        return region, local_cell

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        return self._write_specs(observation_spec, observation_spec.shape, observation_spec.device)
