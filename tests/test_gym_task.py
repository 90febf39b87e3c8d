"""Any gymnasium env through the recipe's trainer (env.name=gym): the README's example env, and
one-line errors for what such an env or its compression lacks."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest

from torchrl_hrl.experiment import (
    GymEnvConfig,
    HRLTrainer,
    ReplayConfig,
    TrainConfig,
)
from torchrl_hrl.experiment.build import make_agent, make_env, task_shape
from torchrl_hrl.experiment.preflight import check_machine

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
TWO_ROOMS = {"id": "two_rooms:TwoRooms-v0", "compression": "two_rooms:compression"}


@pytest.fixture(autouse=True)
def examples_on_path(monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))


def gym_config(resume: str | None = None, episodes: int = 12, **env) -> TrainConfig:
    settings = {"reward": "native", "num_envs": 4, "max_steps": 60}
    config = TrainConfig(
        env=GymEnvConfig(**(settings | TWO_ROOMS | env)),
        episodes=episodes,
        checkpoint_every=6,
        replay=ReplayConfig(batch_size=64),
        resume=resume,
    )
    config.logger.progress = False
    return config


def test_the_task_is_read_off_the_envs_spaces():
    config = gym_config()
    assert task_shape(config).num_stages == 1 and task_shape(config).num_actions == 4
    agent = make_agent(config)
    assert agent.registry.num_regions == 6  # 3 x 3 blocks of 9 x 5
    td = make_env(config).rollout(70, break_when_any_done=False)
    assert td["next", "elapsed_steps"].max() == 60  # StepCounter truncates at env.max_steps
    assert td["next", "truncated"].any()


def test_a_run_trains_resumes_and_logs_steps_without_a_yardstick(tmp_path: Path):
    summary = HRLTrainer.from_config(gym_config(), tmp_path).train()
    assert summary["episodes"] == 12 and summary["options"] > 6
    with open(tmp_path / "episodes.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert all(row["optimal_steps"] == "0" and 1 <= int(row["steps"]) <= 60 for row in rows)
    resumed = HRLTrainer.from_config(gym_config(resume=str(tmp_path), episodes=16), tmp_path)
    assert resumed.train()["episodes"] == 16  # fresh episodes, the same agent


@pytest.mark.parametrize(
    ("env", "message"),
    [
        ({"id": "two_rooms:NoSuchEnv-v0"}, "env.id=two_rooms:NoSuchEnv-v0: "),
        ({"id": "no_such_module:TwoRooms-v0"}, "env.id=no_such_module:TwoRooms-v0: "),
        ({"compression": "two_rooms:nothing"}, "env.compression=two_rooms:nothing: cannot"),
        ({"compression": "two_rooms:TwoRooms"}, "returned TwoRooms, not a torchrl_hrl"),
        ({"id": "CartPole-v1"}, "its observation has no 'stage' key"),
        ({"reward": "progress"}, "does not observe 'progress'"),
    ],
)
def test_what_the_env_lacks_is_refused_before_anything_is_built(env: dict, message: str):
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        check_machine(gym_config(**env))


def test_a_gym_compression_must_be_module_colon_function():
    with pytest.raises(ValueError, match="env.compression must be 'module:function'"):
        GymEnvConfig(compression="tiles")
    with pytest.raises(TypeError, match="slip"):  # a Key-Door-Treasure field, not a gym one
        GymEnvConfig(compression="m:f", slip=0.3)


def test_the_readme_command_runs(tmp_path: Path):
    result = subprocess.run(
        [
            sys.executable,
            str(ROOT / "recipes" / "train.py"),
            "env=gym",
            f"env.id={TWO_ROOMS['id']}",
            f"env.compression={TWO_ROOMS['compression']}",
            "episodes=4",
            "env.num_envs=2",
            "replay.batch_size=32",
            "logger.progress=false",
        ],
        cwd=tmp_path,
        env={"PYTHONPATH": str(EXAMPLES), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    (run,) = (tmp_path / "runs").iterdir()
    assert run.name.startswith("gym-two_rooms_TwoRooms-v0-separate-seed0-")


def test_the_readme_shows_the_example_as_it_is():
    """Every code line of the README's "Your own environment" snippet is in the example file."""
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Your own environment", 1)[1]
    snippet = section.split("```python", 1)[1].split("```", 1)[0]
    example = {line.strip() for line in (EXAMPLES / "two_rooms.py").read_text().splitlines()}
    shown = [line.strip() for line in snippet.splitlines() if line.strip()]
    missing = [line for line in shown if line not in example]
    assert len(shown) > 20 and not missing, missing
