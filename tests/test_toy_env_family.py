"""Adding an env family is one module plus one registration (issue 24, item 2).

This file is the module: a toy corridor family, registered here and not in the package, which
``recipes/train.py`` trains when the environment variable ``TORCHRL_HRL_ENV_FAMILIES`` names it
(torchrl_hrl.envs.family):

    TORCHRL_HRL_ENV_FAMILIES=test_toy_env_family PYTHONPATH=tests \\
        python recipes/train.py env=corridor episodes=8

The corridor is a row of ``length`` cells; the agent starts at the left end, picks up a key at
the middle cell (the ``stage`` goes from 0 to 1) and ends the episode at the right end with the
key (reward 1). Its compression tiles the row into blocks of ``region_size`` cells.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from torchrl.envs import EnvBase, Transform

from torchrl_hrl.compression import RegionCompression
from torchrl_hrl.compression.base import StateCompression
from torchrl_hrl.envs.family import EnvConfig, TaskShape, check, register_env_family
from torchrl_hrl.envs.gym import batched_gym_env, stage_transforms

ROOT = Path(__file__).resolve().parent.parent


class Corridor(gym.Env):
    """``length`` cells in a row: the key in the middle, the exit at the right end."""

    action_space = spaces.Discrete(2)  # 0: left, 1: right

    def __init__(self, length: int) -> None:
        self.length = length
        self.observation_space = spaces.Dict(
            position=spaces.Box(0, np.array([length - 1, 0]), dtype=np.int64),
            stage=spaces.Discrete(2),
        )

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.stage = 0, 0
        return self._observation(), {}

    def step(self, action):
        self.x = int(np.clip(self.x + (1 if action == 1 else -1), 0, self.length - 1))
        if self.x == self.length // 2:
            self.stage = 1
        done = self.stage == 1 and self.x == self.length - 1
        return self._observation(), float(done), done, False, {}

    def _observation(self):
        return {"position": np.array([self.x, 0]), "stage": self.stage}


@dataclass
class CorridorEnvConfig(EnvConfig):
    """The toy corridor family (``env=corridor``)."""

    name: str = "corridor"  # the family
    length: int = 7  # cells of the corridor
    region_size: int = 2  # cells of a region (the last one may be shorter)
    compression: str = "tiles"  # the one compression of the family
    num_envs: int = 4  # corridors stepped in parallel
    max_steps: int = 30  # episode truncation

    def __post_init__(self) -> None:
        super().__post_init__()
        check(self.length >= 3, "env.length", "must be >= 3", self.length)
        check(self.compression == "tiles", "env.compression", "must be 'tiles'", self.compression)

    def make_base_env(
        self, *, num_envs: int, seed: int, device: torch.device | str, stream: int = 0
    ) -> EnvBase:
        base = batched_gym_env([partial(Corridor, self.length)] * num_envs, device=device)
        base.set_seed(seed)
        return base

    def make_compression(self, *, seed: int) -> StateCompression:
        return RegionCompression(size=(self.length, 1), region_size=self.region_size)

    def task_transforms(self, base: EnvBase) -> list[Transform]:
        return stage_transforms(
            base, num_stages=2, reward="native", max_steps=self.max_steps, env_id="corridor"
        )

    def task_shape(self, *, seed: int, device: torch.device | str = "cpu") -> TaskShape:
        return TaskShape(num_stages=2, num_actions=2)


register_env_family(CorridorEnvConfig, {"corridor": CorridorEnvConfig()})


def test_the_toy_family_trains_through_the_train_recipe(tmp_path: Path):
    run_dir = tmp_path / "run"
    environment = os.environ | {
        "TORCHRL_HRL_ENV_FAMILIES": Path(__file__).stem,
        "PYTHONPATH": os.pathsep.join(
            [str(ROOT), str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")]
        ),
    }
    result = subprocess.run(
        [
            sys.executable,
            str(ROOT / "recipes" / "train.py"),
            "env=corridor",
            "env.length=9",
            "episodes=8",
            "replay.batch_size=32",
            "logger.progress=false",
            "checkpoint_every=0",
            f"hydra.run.dir={run_dir}",
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=environment,
        check=False,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    with open(run_dir / "episodes.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 8 and all(1 <= int(row["steps"]) <= 30 for row in rows)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["config"]["env"] == {
        "name": "corridor",
        "num_envs": 4,
        "max_steps": 30,
        "compression": "tiles",
        "length": 9,
        "region_size": 2,
    }
    assert summary["episodes"] == 8


def test_a_saved_toy_config_rebuilds_its_family():
    from dataclasses import asdict

    from torchrl_hrl.experiment import TrainConfig

    config = TrainConfig(env=CorridorEnvConfig(length=5))
    assert TrainConfig.from_dict(asdict(config)).env == CorridorEnvConfig(length=5)
