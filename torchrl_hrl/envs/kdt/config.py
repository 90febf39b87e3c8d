"""The Key-Door-Treasure family's config (``env=kdt|kdt8|kdt16|kdt24|kdt32``): the package's own
grid (:class:`~torchrl_hrl.envs.kdt.KeyDoorTreasureEnv`), drawn from the seed or typed in as a map
(``env.map``), and the compressions cut along its walls."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import torch
from torchrl.envs import EnvBase

from torchrl_hrl import keys
from torchrl_hrl.compression import ConnectedRegionCompression, RegionCompression
from torchrl_hrl.compression.base import StateCompression
from torchrl_hrl.compression.connected import block_parts
from torchrl_hrl.envs.family import (
    GridEnvConfig,
    TaskShape,
    check,
    register_env_family,
    stream_seed,
)
from torchrl_hrl.envs.kdt.codes import Cell, Stage
from torchrl_hrl.envs.kdt.dynamics import KeyDoorTreasureConfig
from torchrl_hrl.envs.kdt.env import KeyDoorTreasureEnv
from torchrl_hrl.envs.kdt.maps import GridMap


@dataclass
class KDTEnvConfig(GridEnvConfig):
    """Key-Door-Treasure: ``size`` x ``size`` grids sharing the layout of the run's seed, or the
    layout of the map ``env.map`` (any rectangle).

    Its tasks (``env.task``, transfer runs) are those of the seed's world: the wall column drawn
    from the seed, door, key and goal from the seed and K
    (:class:`~torchrl_hrl.envs.kdt.KeyDoorTreasureEnv`, "Tasks"); a map's are the maps of
    ``transfer.maps``. Its reward already pays +1 per sub-goal and at the goal (the progress
    reward of the other families).
    """

    name: str = "kdt"  # the family
    size: int = 8  # grid side, outer wall included (8 and 16 in the thesis)
    # "tiles", "connected" (torchrl_hrl.compression.ConnectedRegionCompression: region_size must
    # divide size), "kmeans" or "graph" (GridEnvConfig)
    compression: str = "connected"
    num_envs: int = 16  # grids stepped in parallel, all sharing one layout (thesis: one grid)
    slip: float = 0.2  # probability of a uniformly random executed action
    interaction: str = "contact"  # "contact" or "explicit" (pickup / toggle actions)
    fixed_start: bool = False  # keep the start cell of the layout for every episode
    bump_penalty: float = 0.0  # reward subtracted for a blocked move
    keep_door: bool = False  # with an env.task: every task keeps task 0's door row
    # a map file (torchrl_hrl/envs/kdt/maps.py: "#" wall, "." floor, "S" start, "K" key,
    # "D" door, "G" treasure; any rectangle): its layout replaces the seed's, env.size is not
    # read, the seed still seeds the stream of slips and starts; null: the drawn layout
    map: str | None = None

    flat_input_keys = (keys.POSITION, keys.STAGE)

    def __post_init__(self) -> None:
        super().__post_init__()
        check(
            self.task is not None or not self.keep_door,
            "env.keep_door",
            "needs an env.task (it keeps task 0's door row for every task)",
            self.keep_door,
        )
        check(self.size >= 5, "env.size", "must be >= 5", self.size)
        if self.map is not None:
            self._check_map()
        width, height = self.grid_size()
        check(
            self.compression != "connected"
            or (width % self.region_size == 0 and height % self.region_size == 0),
            "env.region_size",
            f"must divide {self.describe_grid()} with env.compression='connected' (allowed: "
            f"{[d for d in range(1, min(width, height) + 1) if width % d == height % d == 0]})",
            self.region_size,
        )
        check(0.0 <= self.slip <= 1.0, "env.slip", "must be in [0, 1]", self.slip)
        check(
            self.interaction in ("contact", "explicit"),
            "env.interaction",
            "must be 'contact' or 'explicit'",
            self.interaction,
        )
        check(self.bump_penalty >= 0, "env.bump_penalty", "must be >= 0", self.bump_penalty)

    def _check_map(self) -> None:
        """The map's file, legend and play, and the settings a map takes; the path is kept
        absolute, so the run's saved config finds it from anywhere."""
        self.map = str(Path(self.map).expanduser().resolve())
        for key, value, allowed in (
            ("env.task", self.task, None),
            ("env.keep_door", self.keep_door, False),
            ("env.fixed_start", self.fixed_start, False),
            ("env.layout", self.layout, "per_run"),
        ):
            check(
                value == allowed,
                key,
                f"must be {allowed!r} with env.map (a map is one layout, its 'S' cells the starts; "
                "transfer.maps=[...] is a sequence of maps)",
                value,
            )
        grid_map = self.grid_map()
        KeyDoorTreasureConfig(map=grid_map, interaction=self.interaction)  # can it be played?

    def grid_map(self) -> GridMap | None:
        """``env.map``'s map (read once), or ``None`` for the drawn layout."""
        if self.map is None:
            return None
        loaded = self.__dict__.get("_grid_map")
        if loaded is None or loaded[0] != self.map:
            loaded = (self.map, GridMap.load(self.map, source=f"env.map={self.map}"))
            self.__dict__["_grid_map"] = loaded
        return loaded[1]

    def describe_grid(self) -> str:
        """``env.size=N``, or the map and its sides."""
        if self.map is None:
            return f"env.size={self.size}"
        width, height = self.grid_size()
        return f"the {width} x {height} map env.map={self.map}"

    def make_base_env(
        self, *, num_envs: int, seed: int, device: torch.device | str, stream: int = 0
    ) -> KeyDoorTreasureEnv:
        """World ``seed`` (its layout; ``per_episode``: none), stream ``seed``; stream ``k > 0``
        is then set as TorchRL sets a worker's (``set_seed(stream_seed(seed, k))``)."""
        base_env = KeyDoorTreasureEnv(
            size=self.size,
            batch_size=(num_envs,),
            slip=self.slip,
            max_steps=self.max_steps,
            interaction=self.interaction,
            layout=self.layout,
            fixed_start=self.fixed_start,
            bump_penalty=self.bump_penalty,
            device=device,
            world=seed if self.layout == "per_run" and self.map is None else None,
            map=self.grid_map(),
            seed=seed,
            task=self.task,
            keep_door=self.keep_door,
        )
        if stream > 0:
            base_env.set_seed(stream_seed(seed, stream))
        return base_env

    def drawn_compression(self, *, seed: int) -> StateCompression:
        grid_map = self.grid_map()
        if grid_map is None:
            compression_class = {
                "tiles": RegionCompression,
                "connected": ConnectedRegionCompression,
            }
            return compression_class[self.compression](size=self.size, region_size=self.region_size)
        sides = (grid_map.width, grid_map.height)
        if self.compression == "tiles":
            return RegionCompression(size=sides, region_size=self.region_size)
        # a map's block may fall into more parts than a drawn layout's two
        parts = block_parts((grid_map.codes() != Cell.WALL).unsqueeze(0), self.region_size)
        return ConnectedRegionCompression(
            size=sides, region_size=self.region_size, max_parts=max(2, int(parts.max()) + 1)
        )

    @classmethod
    def run_label(cls, choice: str, env: Mapping) -> str:
        """A ``kdt<N>`` choice names the grid's size as run (``env=kdt8 env.size=9``: ``kdt9``);
        a map names its file (``env=kdt env.map=maps/wide.txt``: ``kdt-wide``)."""
        if env.get("map"):
            return f"kdt-{Path(str(env['map'])).stem}"
        return f"kdt{env['size']}" if re.fullmatch(r"kdt\d+", str(choice)) else str(choice)

    def task_shape(self, *, seed: int, device: torch.device | str = "cpu") -> TaskShape:
        rules = KeyDoorTreasureConfig(size=self.size, interaction=self.interaction)
        return TaskShape(num_stages=len(Stage), num_actions=rules.num_actions)

    def grid_size(self) -> tuple[int, int]:
        grid_map = self.grid_map()
        return (self.size, self.size) if grid_map is None else (grid_map.width, grid_map.height)

    renders = True

    def table_key(self) -> tuple[int, str]:
        width, height = self.grid_size()
        name = f"{width}x{height}" if self.map is None else Path(self.map).name
        return max(width, height), name

    def describe_size(self) -> str:
        return f"{self.describe_grid()} with env.region_size={self.region_size}"

    def task_envs(
        self, tasks: int, task_stride: int, env_ids: list[str], maps: Sequence[str] = ()
    ) -> list[KDTEnvConfig]:
        """The drawn tasks of the seed's world, or one task per map of ``transfer.maps``: every
        map must have the first one's walls (a door may move along them: its cell may be a
        wall in another map) and its number of regions, since the options, their ids and the
        manager's table are those of one world's regions."""
        if not maps:
            return super().task_envs(tasks, task_stride, env_ids)
        check(
            len(maps) == tasks,
            "transfer.maps",
            f"must name one map per task of the transfer run (tasks={tasks})",
            list(maps),
        )
        for key, value in (("env.map", self.map), ("env.task", self.task)):
            check(
                value is None,
                key,
                "must be null with transfer.maps (the maps are the tasks, the first the first)",
                value,
            )
        check(not env_ids, "transfer.env_ids", "must stay [] with transfer.maps", env_ids)
        envs = [replace(self, map=path) for path in maps]
        first = envs[0]
        for env in envs[1:]:
            where = first.grid_map().walls_differ(env.grid_map())
            check(
                where is None,
                "transfer.maps",
                f"must share the walls of the first map: {env.map}: {where}",
                list(maps),
            )
            regions = (
                env.drawn_compression(seed=0).num_regions,
                first.drawn_compression(seed=0).num_regions,
            )
            check(
                regions[0] == regions[1],
                "transfer.maps",
                f"must cut into as many regions as the first map: {env.map} has {regions[0]}, "
                f"{first.map} {regions[1]} (its door splits a block into more parts)",
                list(maps),
            )
        return envs

    def task_label(self) -> Any:
        """The task (``env.task``), or the map's file name."""
        return self.task if self.map is None else Path(self.map).name

    def layout_masks(self, base: EnvBase, *, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
        passable = ~base.dynamics.wall_grid()[0].cpu()
        return passable, torch.zeros_like(passable)


register_env_family(
    KDTEnvConfig,
    {
        # the family's defaults: 8x8, or the map of env.map (env=kdt env.map=maps/wide.txt)
        "kdt": KDTEnvConfig(size=8, region_size=4, num_envs=16),
        "kdt8": KDTEnvConfig(size=8, region_size=4, num_envs=16),
        "kdt16": KDTEnvConfig(size=16, region_size=4, num_envs=32),
        "kdt24": KDTEnvConfig(size=24, region_size=4, num_envs=32),
        "kdt32": KDTEnvConfig(size=32, region_size=4, num_envs=32),
    },
)
