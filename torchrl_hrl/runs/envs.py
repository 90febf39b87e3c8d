"""Several runs' envs as one batch of rows, and their regions apart."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase

from torchrl_hrl.compression.base import StateCompression
from torchrl_hrl.runs.layout import RunLayout


class RunStackEnv(EnvBase):
    """The envs of ``runs`` independent runs side by side: ``envs[r]``'s ``G`` rows are rows ``r *
    G .. (r + 1) * G - 1`` of this env's batch ``[runs * G]``. Each keeps its own world and random
    stream (built with its run's seed), so a run's grids are those it would step alone; every
    ``envs[r]`` has the batch ``[G]`` and the specs of ``envs[0]``.

    It saves and restores the running episodes of every env (``running_state``), as
    :class:`~torchrl_hrl.envs.kdt.KeyDoorTreasureEnv` does, when they all can. ``exclude``:
    observation keys left out (a batched group drops Key-Door-Treasure's ``world`` digest,
    which tells worlds apart under one registry: the runs' worlds are apart by their regions).
    """

    def __init__(self, envs: Sequence[EnvBase], *, exclude: Sequence[str] = ()) -> None:
        if not envs:
            raise ValueError("RunStackEnv needs at least one env.")
        first = envs[0]
        if len(first.batch_size) != 1:
            raise ValueError(f"each env needs one batch dim [G], got {tuple(first.batch_size)}.")
        for index, env in enumerate(envs):
            if env.batch_size != first.batch_size:
                raise ValueError(
                    f"env {index} has batch {tuple(env.batch_size)}, env 0 "
                    f"{tuple(first.batch_size)}: every run steps as many grids."
                )
        rows = len(envs) * first.batch_size[0]
        super().__init__(device=first.device, batch_size=torch.Size([rows]))
        self.envs = list(envs)
        self.grids_per_run = first.batch_size[0]
        output, inputs = first.output_spec[0].expand(rows), first.input_spec[0].expand(rows)
        self.exclude = tuple(exclude)
        observation_spec = output["full_observation_spec"].clone()
        for key in self.exclude:
            del observation_spec[key]
        self.observation_spec = observation_spec
        self.reward_spec = output["full_reward_spec"].clone()
        self.done_spec = output["full_done_spec"].clone()
        self.action_spec = inputs["full_action_spec"].clone()
        if "full_state_spec" in inputs.keys():
            self.state_spec = inputs["full_state_spec"].clone()

    def _split(self, tensordict: TensorDictBase) -> list[TensorDictBase]:
        return list(tensordict.split(self.grids_per_run, 0))

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        parts = [None] * len(self.envs) if tensordict is None else self._split(tensordict)
        out = torch.cat([env._reset(part) for env, part in zip(self.envs, parts)])
        return out.exclude(*self.exclude) if self.exclude else out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        parts = self._split(tensordict)
        out = torch.cat([env._step(part) for env, part in zip(self.envs, parts)])
        return out.exclude(*self.exclude) if self.exclude else out

    def _set_seed(self, seed: int | None) -> None:
        """Each env keeps the stream its run's seed gave it; a seed for the whole stack would
        give every run the same one."""
        raise RuntimeError(
            "RunStackEnv: seed each run's env when building it (set_seed would give every run "
            "one stream)."
        )

    def passable_cells(self) -> torch.Tensor:
        """Every env's ``passable_cells()`` in row order (a layout-aware compression reads the
        walls of each run's world)."""
        return torch.cat([env.passable_cells() for env in self.envs])

    def running_state(self) -> list:
        return [env.running_state() for env in self.envs]

    def load_running_state(self, state: list) -> None:
        if len(state) != len(self.envs):
            raise ValueError(f"the saved state holds {len(state)} envs, this stack {len(self.envs)}.")
        for env, env_state in zip(self.envs, state):
            env.load_running_state(env_state)


class RunCompression(StateCompression):
    """``compression`` with each run's regions apart: a row of run ``r`` (read off the first
    batch dim, the env's rows of :class:`RunStackEnv`) gets region ``r * R + region``, so
    the registry, the manager's table and the workers hold every run's options apart
    (:class:`RunLayout`). The local cell is the compression's own.
    """

    def __init__(self, compression: StateCompression, layout: RunLayout) -> None:
        if compression.num_regions != layout.regions_per_run:
            raise ValueError(
                f"the layout has {layout.regions_per_run} regions per run, the compression "
                f"{compression.num_regions}."
            )
        super().__init__()
        self.compression = compression
        self.layout = layout
        self.in_keys = list(compression.in_keys)
        self.set_keys(
            position=compression.tensor_keys.position,
            region=compression.tensor_keys.region,
            local_cell=compression.tensor_keys.local_cell,
        )
        self.register_buffer("offsets", layout.region_offsets(), persistent=False)

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        # the wrapped compression's own reset first: a layout-aware one reads the walls there
        self.compression._reset(tensordict, tensordict_reset)
        return self._call(tensordict_reset)

    def _keys_changed(self) -> None:
        super()._keys_changed()
        if hasattr(self, "compression"):  # the wrapped compression's inputs, whatever they are
            self.in_keys = list(self.compression.in_keys)

    @property
    def num_regions(self) -> int:
        return self.layout.num_regions

    @property
    def cells_per_region(self) -> int:
        return self.compression.cells_per_region

    def compress(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self._apart(*self.compression.compress(*inputs))

    def _compress_tensordict(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, ...]:
        return self._apart(*self.compression._compress_tensordict(tensordict))

    def _apart(self, region: torch.Tensor, local_cell: torch.Tensor):
        if region.shape[:1] != self.offsets.shape:
            raise ValueError(
                f"RunCompression reads the run from the first batch dim, which must be the "
                f"{self.offsets.numel()} env rows, got {tuple(region.shape)}."
            )
        offsets = self.offsets.view(-1, *([1] * (region.ndim - 1)))
        return region + offsets, local_cell
