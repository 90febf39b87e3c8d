"""MiniGrid through the whole pipeline: config, factories, trainer and the recipe's command line."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest

from torchrl_hrl.experiment import (
    HRLTrainer,
    KDTEnvConfig,
    MiniGridEnvConfig,
    ReplayConfig,
    TrainConfig,
)
from torchrl_hrl.experiment.build import make_agent, make_compression, make_env, task_shape
from torchrl_hrl.experiment.cli.command_line import check_command_line

ROOT = Path(__file__).resolve().parent.parent

DOORKEY_5 = "MiniGrid-DoorKey-5x5-v0"


def minigrid_config(**overrides) -> TrainConfig:
    env = MiniGridEnvConfig(id=DOORKEY_5, compression="tiles", num_envs=4, max_steps=60)
    settings = {"episodes": 12, "checkpoint_every": 6, "replay": ReplayConfig(batch_size=64)}
    config = TrainConfig(env=env, **(settings | overrides))
    config.logger.progress = False
    return config


@pytest.mark.parametrize(
    ("family", "settings", "error", "message"),
    [
        (KDTEnvConfig, {"name": "atari"}, ValueError, "env.name is 'kdt' for KDTEnvConfig"),
        (
            MiniGridEnvConfig,
            {"compression": "connected", "layout": "per_episode"},
            ValueError,
            "env.compression must be 'tiles' with env.layout=per_episode",
        ),
        (MiniGridEnvConfig, {"reward": "sparse"}, ValueError, "env.reward must be one of"),
        (
            MiniGridEnvConfig,
            {"actions": ["left", "jump"]},
            ValueError,
            "env.actions must be distinct names",
        ),
        # each family has its own fields only: another family's is no keyword of it (on the
        # command line: "env.slip is not a config key")
        (KDTEnvConfig, {"reward": "native"}, TypeError, "reward"),
        (KDTEnvConfig, {"actions": ["left"]}, TypeError, "actions"),
        (MiniGridEnvConfig, {"compression": "tiles", "slip": 0.3}, TypeError, "slip"),
    ],
)
def test_minigrid_settings_are_checked(family, settings: dict, error, message: str):
    with pytest.raises(error, match=message):
        family(**settings)


def test_the_learner_is_sized_by_the_minigrid_task():
    config = minigrid_config()
    compression = make_compression(config)
    assert compression.num_regions == 4  # a 5x5 grid in blocks of 4: 2 x 2, ragged
    assert compression.cells_per_region == 16 * 4  # cell in the block x facing
    shape = task_shape(config)
    assert shape.num_actions == 7
    subset = minigrid_config()
    subset.env.actions = ["left", "right", "forward", "pickup", "toggle"]
    assert task_shape(subset).num_actions == 5
    td = make_agent(subset).policy(make_env(subset).reset())
    assert td["logits"].shape[-1] == 5 and int(td["action"].max()) < 5
    agent = make_agent(config)
    assert agent.registry.num_stages == shape.num_stages
    assert agent.manager.q_table.shape[:2] == (shape.num_stages, 4)


def test_a_minigrid_run_trains_checkpoints_and_logs_its_episodes(tmp_path: Path):
    summary = HRLTrainer.from_config(minigrid_config(), tmp_path).train()
    assert summary["episodes"] == 12 and summary["options"] > 4  # it discovered options
    with open(tmp_path / "episodes.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 12
    for row in rows:
        assert 7 <= int(row["optimal_steps"]) <= int(row["steps"]) <= 60
        assert 0 <= int(row["task_reward"]) <= 3
    resumed = HRLTrainer.from_config(
        minigrid_config(resume=str(tmp_path), episodes=16), tmp_path
    ).train()
    assert resumed["episodes"] == 16


def test_the_issues_command_line_is_accepted_and_a_tiny_one_runs(tmp_path: Path):
    assert (
        check_command_line(["env=minigrid", "env.id=MiniGrid-DoorKey-16x16-v0", "seed=3"]) is None
    )
    line = check_command_line(["env=minigrid", "env.layout=per_episode"])
    assert line is not None and "env.compression must be 'tiles'" in line
    result = subprocess.run(
        [
            sys.executable,
            str(ROOT / "recipes" / "train.py"),
            "env=minigrid",
            f"env.id={DOORKEY_5}",
            "env.num_envs=2",
            "env.max_steps=40",
            "episodes=3",
            "replay.batch_size=32",
            "logger.progress=false",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    (run,) = (tmp_path / "runs").iterdir()
    assert run.name.startswith("minigrid-DoorKey-5x5-v0-separate-seed0-")


def test_greedy_evaluation_of_a_minigrid_run(tmp_path: Path):
    from torchrl_hrl.experiment import evaluate

    HRLTrainer.from_config(minigrid_config(episodes=4), tmp_path).train()
    rows = evaluate(tmp_path, episodes=3)
    assert len(rows) == 3 and all(int(r["optimal_steps"]) >= 7 for r in rows)
    result = subprocess.run(
        [sys.executable, str(ROOT / "recipes" / "evaluate.py"), str(tmp_path), "--episodes", "2"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert "greedy: " in result.stdout
