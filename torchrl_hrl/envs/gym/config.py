"""The gymnasium family's config (``env=gym``): any gymnasium env whose Dict observation holds the
compression's inputs and an integer ``stage`` (docs/ARCHITECTURE.md, "Your own environment")."""

from __future__ import annotations

import importlib
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from functools import partial

import gymnasium as gym
import torch
from torchrl.envs import EnvBase, Transform

from torchrl_hrl.compression.base import StateCompression
from torchrl_hrl.envs.family import (
    REWARDS,
    EnvConfig,
    TaskShape,
    check,
    id_label,
    register_env_family,
)
from torchrl_hrl.envs.gym.batch import batched_gym_env
from torchrl_hrl.envs.gym.task_transforms import stage_transforms


def gym_task_shape(base: EnvBase, env_id: str) -> TaskShape:
    """Stages and actions of a gymnasium env, read off its specs: ``stage`` and the action
    must be discrete."""
    specs = {"stage": base.observation_spec.get("stage", None), "action": base.action_spec}
    counts = {}
    for name, spec in specs.items():
        if spec is None:
            raise ValueError(
                f"env.id={env_id}: its observation has no 'stage' key (it has "
                f"{sorted(base.observation_spec.keys())}); observe the task stage as an integer "
                "(0 when the task has no sub-goals)"
            )
        counts[name] = getattr(getattr(spec, "space", None), "n", None)
        if not isinstance(counts[name], int):
            raise ValueError(f"env.id={env_id}: its {name} space must be Discrete, got {spec}")
    return TaskShape(num_stages=counts["stage"], num_actions=counts["action"])


@dataclass
class GymEnvConfig(EnvConfig):
    """Any gymnasium env ``env.id`` and the user's compression of its observation.

    Its tasks for a transfer run are gymnasium ids (``transfer.env_ids=[A,B,C]``, one per task),
    which must share the observation the compression reads.
    """

    name: str = "gym"  # the family
    id: str = "torchrl_hrl/KeyDoorTreasure-8x8-v0"  # the env id ("module:Id" imports module)
    # "module:function": a function of no arguments returning the env's
    # torchrl_hrl.compression.StateCompression
    compression: str = "torchrl_hrl.compression:RegionCompression"
    # "progress" pays +1 per new sub-goal and at the goal (torchrl_hrl.envs.gym.ProgressReward;
    # the env must observe `progress`); "native": the env's own reward
    reward: str = "progress"

    has_tasks = True

    def __post_init__(self) -> None:
        super().__post_init__()
        check(
            ":" in self.compression,
            "env.compression",
            "must be 'module:function' with env.name=gym (a function returning the env's "
            "StateCompression)",
            self.compression,
        )
        check(self.reward in REWARDS, "env.reward", f"must be one of {REWARDS}", self.reward)

    def make_base_env(
        self, *, num_envs: int, seed: int, device: torch.device | str, stream: int = 0
    ) -> EnvBase:
        """``num_envs`` of the env, seeded from the run's seed."""
        module_name, _, env_name = self.id.rpartition(":")
        try:  # what gym.make("module:Id") does, with one-line errors
            if module_name:
                importlib.import_module(module_name)
            gym.spec(env_name)
        except (ImportError, gym.error.Error) as error:
            raise ValueError(f"env.id={self.id}: {error}") from None
        base = batched_gym_env([partial(gym.make, self.id)] * num_envs, device=device)
        base.set_seed(seed)
        return base

    def make_compression(self, *, seed: int) -> StateCompression:
        """``env.compression`` "module:function", called."""
        module_name, _, function_name = self.compression.partition(":")
        try:
            function = getattr(importlib.import_module(module_name), function_name)
        except (ImportError, AttributeError) as error:
            raise ValueError(
                f"env.compression={self.compression}: cannot import it ({error})"
            ) from None
        compression = function()
        if not isinstance(compression, StateCompression):
            raise ValueError(
                f"env.compression={self.compression} returned {type(compression).__name__}, "
                "not a torchrl_hrl.compression.StateCompression"
            )
        return compression

    def task_transforms(self, base: EnvBase) -> list[Transform]:
        return stage_transforms(
            base,
            num_stages=gym_task_shape(base, self.id).num_stages,
            reward=self.reward,
            max_steps=self.max_steps,
            env_id=self.id,
        )

    def preflight(self, *, seed: int, device: torch.device | str) -> None:
        """A user's env: its id, its keys and spaces, before anything is written."""
        base = self.make_base_env(num_envs=1, seed=seed, device=device)
        try:
            self.task_transforms(base)
        finally:
            base.close()

    def task_shape(self, *, seed: int, device: torch.device | str = "cpu") -> TaskShape:
        base = self.make_base_env(num_envs=1, seed=seed, device=device)
        try:
            return gym_task_shape(base, self.id)
        finally:
            base.close()

    def table_key(self) -> tuple[int, str]:
        return sys.maxsize, self.id

    def describe_size(self) -> str:
        return f"env.compression={self.compression}"

    def task_envs(
        self, tasks: int, task_stride: int, env_ids: list[str], maps: Sequence[str] = ()
    ) -> list[EnvConfig]:
        """One task per id of ``transfer.env_ids`` (``task_stride`` is not read)."""
        check(
            not maps,
            "transfer.maps",
            "names the map files of a transfer run of env.name=kdt; env.name=gym's tasks are "
            "transfer.env_ids, so it must stay []",
            list(maps),
        )
        check(
            len(env_ids) == tasks,
            "transfer.env_ids",
            f"must name one gymnasium id per task of a transfer run of env.name=gym (tasks="
            f"{tasks})",
            env_ids,
        )
        return [replace(self, id=env_id) for env_id in env_ids]

    def task_label(self) -> str:
        return self.id

    @classmethod
    def run_label(cls, choice: str, env: Mapping) -> str:
        return id_label(choice, env["id"])


register_env_family(
    GymEnvConfig,
    # any gymnasium env (env.id=module:Id, env.compression=module:function); the default is the
    # package's own grid through gymnasium (README, "Your own environment")
    {"gym": GymEnvConfig(reward="native", num_envs=16)},
)
