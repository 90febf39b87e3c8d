"""The Key-Door-Treasure family's config (``env=kdt8|kdt16|kdt24|kdt32``): the package's own grid
(:class:`~torchrl_hrl.envs.kdt.KeyDoorTreasureEnv`) and the compressions cut along its walls."""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass

import torch
from torchrl.envs import EnvBase

from torchrl_hrl import keys
from torchrl_hrl.compression import ConnectedRegionCompression, RegionCompression
from torchrl_hrl.compression.base import StateCompression
from torchrl_hrl.envs.family import (
    GridEnvConfig,
    TaskShape,
    check,
    register_env_family,
    stream_seed,
)
from torchrl_hrl.envs.kdt.codes import Stage
from torchrl_hrl.envs.kdt.dynamics import KeyDoorTreasureConfig
from torchrl_hrl.envs.kdt.env import KeyDoorTreasureEnv


@dataclass
class KDTEnvConfig(GridEnvConfig):
    """Key-Door-Treasure: ``size`` x ``size`` grids sharing the layout of the run's seed.

    Its tasks (``env.task``, transfer runs) are those of the seed's world: the wall column drawn
    from the seed, door, key and goal from the seed and K
    (:class:`~torchrl_hrl.envs.kdt.KeyDoorTreasureEnv`, "Tasks"). Its reward already pays +1 per
    sub-goal and at the goal (the progress reward of the other families).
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
        check(
            self.compression != "connected" or self.size % self.region_size == 0,
            "env.region_size",
            f"must divide env.size={self.size} with env.compression='connected' (allowed: "
            f"{[d for d in range(1, self.size + 1) if self.size % d == 0]})",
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
            world=seed if self.layout == "per_run" else None,
            seed=seed,
            task=self.task,
            keep_door=self.keep_door,
        )
        if stream > 0:
            base_env.set_seed(stream_seed(seed, stream))
        return base_env

    def drawn_compression(self, *, seed: int) -> StateCompression:
        compression_class = {"tiles": RegionCompression, "connected": ConnectedRegionCompression}
        return compression_class[self.compression](size=self.size, region_size=self.region_size)

    @classmethod
    def run_label(cls, choice: str, env: Mapping) -> str:
        """A ``kdt<N>`` choice names the grid's size as run (``env=kdt8 env.size=9``: ``kdt9``)."""
        return f"kdt{env['size']}" if re.fullmatch(r"kdt\d+", str(choice)) else str(choice)

    def task_shape(self, *, seed: int, device: torch.device | str = "cpu") -> TaskShape:
        rules = KeyDoorTreasureConfig(size=self.size, interaction=self.interaction)
        return TaskShape(num_stages=len(Stage), num_actions=rules.num_actions)

    def grid_size(self) -> tuple[int, int]:
        return self.size, self.size

    renders = True

    def table_key(self) -> tuple[int, str]:
        return self.size, f"{self.size}x{self.size}"

    def describe_size(self) -> str:
        return f"env.size={self.size} with env.region_size={self.region_size}"

    def layout_masks(self, base: EnvBase, *, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
        passable = ~base.dynamics.wall_grid()[0].cpu()
        return passable, torch.zeros_like(passable)


register_env_family(
    KDTEnvConfig,
    {
        "kdt8": KDTEnvConfig(size=8, region_size=4, num_envs=16),
        "kdt16": KDTEnvConfig(size=16, region_size=4, num_envs=32),
        "kdt24": KDTEnvConfig(size=24, region_size=4, num_envs=32),
        "kdt32": KDTEnvConfig(size=32, region_size=4, num_envs=32),
    },
)
