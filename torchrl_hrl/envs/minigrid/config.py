"""The MiniGrid family's config (``env=minigrid``): a MiniGrid task through
:mod:`torchrl_hrl.envs.minigrid.env`, one layout per run. ``minigrid`` itself is imported only by
the methods that build (it costs a quarter second to import)."""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import torch
from torchrl.envs import EnvBase, Transform

from torchrl_hrl import keys
from torchrl_hrl.compression.base import StateCompression
from torchrl_hrl.envs.family import (
    REWARDS,
    GridEnvConfig,
    TaskShape,
    check,
    id_label,
    register_env_family,
)

# MiniGrid's Actions by name, in its order (tests check them against minigrid; not imported here)
MINIGRID_ACTION_NAMES = ("left", "right", "forward", "pickup", "drop", "toggle", "done")
# The MiniGrid ids with tasks (the envs of torchrl_hrl.envs.minigrid.env.TASK_ENVS; tests check
# them against minigrid's registry)
MINIGRID_TASK_IDS = ("MiniGrid-FourRooms-v0",)


@dataclass
class MiniGridEnvConfig(GridEnvConfig):
    """A MiniGrid task (``env.id``), its own grid size, one layout per run drawn from the seed.

    Its tasks (the ids of :data:`MINIGRID_TASK_IDS`) keep walls and start of the seed and draw
    the goal from the seed and K (:func:`~torchrl_hrl.envs.minigrid.env.task_goal`). Its
    compressions give the worker the agent's facing
    (:func:`~torchrl_hrl.envs.minigrid.compression.oriented_tiling`; "connected":
    ``connected_oriented_tiling``, which needs ``layout=per_run``).
    """

    name: str = "minigrid"  # the family
    id: str = "MiniGrid-DoorKey-8x8-v0"  # the MiniGrid env id
    num_envs: int = 16  # grids stepped in parallel, all sharing one layout
    # "progress" pays +1 per new sub-goal and at the goal (torchrl_hrl.envs.gym.ProgressReward),
    # as Key-Door-Treasure does; "native": MiniGrid's 1 - 0.9 * steps / max_steps at the goal
    reward: str = "progress"
    # the actions the agent may take, by name (torchrl_hrl.envs.minigrid.env.
    # MiniGridActionSubset); empty: all seven of MINIGRID_ACTION_NAMES
    actions: list[str] = field(default_factory=list)

    flat_input_keys = (keys.POSITION, "direction", keys.STAGE)
    with_direction = True

    def __post_init__(self) -> None:
        super().__post_init__()
        check(
            all(a in MINIGRID_ACTION_NAMES for a in self.actions)
            and len(set(self.actions)) == len(self.actions),
            "env.actions",
            f"must be distinct names out of {MINIGRID_ACTION_NAMES}",
            self.actions,
        )
        check(
            self.compression == "tiles" or self.layout == "per_run",
            "env.compression",
            "must be 'tiles' with env.layout=per_episode (the connected parts are cut along "
            "the walls of the run's one layout)",
            self.compression,
        )
        check(
            self.task is None or self.id in MINIGRID_TASK_IDS,
            "env.task",
            f"is not supported by env.id={self.id}: it has no tasks (its walls and goal are drawn "
            f"together; MiniGrid ids with tasks: {', '.join(MINIGRID_TASK_IDS)})",
            self.task,
        )
        check(self.reward in REWARDS, "env.reward", f"must be one of {REWARDS}", self.reward)

    def env_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``gym.make`` for the task."""
        return {"max_steps": self.max_steps}

    def make_base_env(
        self, *, num_envs: int, seed: int, device: torch.device | str, stream: int = 0
    ) -> EnvBase:
        """The batched MiniGrid env (one layout per run, drawn from the seed; with ``env.task``
        that task of the seed's world). MiniGrid's per-run layout fixes the start too, so every
        stream is the same grid."""
        from torchrl_hrl.envs.minigrid.env import make_minigrid_env

        return make_minigrid_env(
            self.id,
            num_envs=num_envs,
            seed=seed,
            layout=self.layout,
            device=device,
            actions=list(self.actions) or None,
            task=self.task,
            env_kwargs=self.env_kwargs(),
        )

    def drawn_compression(self, *, seed: int) -> StateCompression:
        from torchrl_hrl.envs.minigrid import compression as minigrid_compression
        from torchrl_hrl.envs.minigrid import env as minigrid_env

        if self.compression == "connected":
            passable, doors = minigrid_env.layout_cells(
                self.id, seed=seed, env_kwargs=self.env_kwargs()
            )
            return minigrid_compression.connected_oriented_tiling(
                passable, self.region_size, doorways=doors
            )
        width, height = minigrid_env.grid_shape(self.id)
        return minigrid_compression.oriented_tiling(width, height, self.region_size)

    def task_transforms(self, base: EnvBase) -> list[Transform]:
        from torchrl_hrl.envs.gym.task_transforms import stage_transforms

        return stage_transforms(
            base,
            num_stages=self.task_shape(seed=0).num_stages,
            reward=self.reward,
            max_steps=self.max_steps,
            env_id=self.id,
        )

    def task_shape(self, *, seed: int, device: torch.device | str = "cpu") -> TaskShape:
        """The same for every layout: the stage counts doors opened, their keys and a useful
        key in hand, at most ``2 * max_doors``."""
        from torchrl_hrl.envs.minigrid.env import DEFAULT_MAX_DOORS, MINIGRID_ACTIONS

        return TaskShape(
            num_stages=2 * DEFAULT_MAX_DOORS + 1,
            num_actions=len(self.actions) or MINIGRID_ACTIONS,
        )

    def most_task_reward(self, *, seed: int, device: torch.device | str = "cpu") -> int:
        """The layout's (:func:`~torchrl_hrl.envs.minigrid.env.most_task_reward`: 1 on
        FourRooms), where :meth:`task_shape` bounds every layout."""
        from torchrl_hrl.envs.minigrid.env import most_task_reward

        return most_task_reward(self.id, seed=seed, env_kwargs=self.env_kwargs())

    def grid_size(self) -> tuple[int, int]:
        from torchrl_hrl.envs.minigrid.env import grid_shape

        return grid_shape(self.id)

    def table_key(self) -> tuple[int, str]:
        return sys.maxsize, self.id

    def describe_size(self) -> str:
        return f"env.id={self.id} with env.region_size={self.region_size}"

    def layout_masks(self, base: EnvBase, *, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
        from torchrl_hrl.envs.minigrid.env import layout_cells

        return layout_cells(self.id, seed=seed, env_kwargs=self.env_kwargs())

    def task_envs(
        self, tasks: int, task_stride: int, env_ids: list[str], maps: Sequence[str] = ()
    ) -> list[GridEnvConfig]:
        check(
            self.id in MINIGRID_TASK_IDS,
            "env.id",
            f"has no tasks, so no transfer run (MiniGrid ids with tasks: "
            f"{', '.join(MINIGRID_TASK_IDS)})",
            self.id,
        )
        return super().task_envs(tasks, task_stride, env_ids, maps)

    @classmethod
    def run_label(cls, choice: str, env: Mapping) -> str:
        return id_label(choice, env["id"])


register_env_family(
    MiniGridEnvConfig,
    # a MiniGrid task (env.id=MiniGrid-DoorKey-16x16-v0, ...), one layout per run
    {"minigrid": MiniGridEnvConfig(region_size=4, num_envs=16)},
)
