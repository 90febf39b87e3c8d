"""Episode accounting, summary figures and config validation."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from torchrl_hrl.experiment import (
    EpisodeLog,
    KDTEnvConfig,
    LossConfig,
    ManagerConfig,
    MiniGridEnvConfig,
    TrainConfig,
    episodes_to_solve,
    summarise,
)


def fake_batch(done_at: dict[tuple[int, int], dict], shape=(3, 5)) -> TensorDict:
    """A [B, T] batch whose ("next", ...) entries end episodes at the given (grid, time) cells."""
    b, t = shape
    nxt = {
        "done": torch.zeros(b, t, 1, dtype=torch.bool),
        "terminated": torch.zeros(b, t, 1, dtype=torch.bool),
        "stage": torch.zeros(b, t, dtype=torch.long),
        "elapsed_steps": torch.zeros(b, t, dtype=torch.long),
        "optimal_steps": torch.zeros(b, t, dtype=torch.long),
    }
    for (grid, time), episode in done_at.items():
        nxt["done"][grid, time] = True
        nxt["terminated"][grid, time] = episode["solved"]
        # the Key-Door-Treasure stage: has_key + door_open
        nxt["stage"][grid, time] = int(episode["key"]) + int(episode["door"])
        nxt["elapsed_steps"][grid, time] = episode["steps"]
        nxt["optimal_steps"][grid, time] = episode["optimal"]
    return TensorDict({"next": nxt}, batch_size=shape)


SOLVED = {"solved": True, "key": True, "door": True, "steps": 20, "optimal": 10}
KEY_ONLY = {"solved": False, "key": True, "door": False, "steps": 300, "optimal": 12}


def test_episode_log_orders_by_time_then_grid_and_counts_task_reward():
    log = EpisodeLog(limit=10)
    rows = log.record(fake_batch({(2, 1): SOLVED, (0, 3): KEY_ONLY, (1, 1): KEY_ONLY}), 1.5)
    assert [r["episode"] for r in rows] == [1, 2, 3]
    # time 1 first (grids 1 then 2), then time 3
    assert [(r["task_reward"], r["steps"]) for r in rows] == [(1, 300), (3, 20), (1, 300)]
    assert [r["solved"] for r in rows] == [0, 1, 0]
    assert rows[1]["optimal_steps"] == 10 and rows[0]["wall_s"] == 1.5


def test_episode_log_stops_at_exactly_the_limit():
    log = EpisodeLog(limit=2)
    log.record(fake_batch({(0, 0): SOLVED}), 0.0)
    rows = log.record(fake_batch({(0, 1): SOLVED, (1, 1): SOLVED, (2, 4): SOLVED}), 0.0)
    assert len(rows) == 1 and log.count == 2 and log.full
    assert log.record(fake_batch({(0, 1): SOLVED}), 0.0) == []


def test_episodes_to_solve_golden_values():
    window = 20
    assert episodes_to_solve(torch.ones(19)) is None  # never a full window
    assert episodes_to_solve(torch.ones(30)) == window  # solved from the first full window
    solved = torch.ones(50)
    solved[29] = 0  # episode 30 fails: windows ending at 30..49 hold it, and 19/20 = 0.95 passes
    assert episodes_to_solve(solved) == window
    solved[25] = 0  # two failures: windows ending at episodes 30..45 hold both (18/20 < 0.95)
    assert episodes_to_solve(solved) == 46
    solved[-2:] = 0  # episodes 49, 50 fail: the last window (31..50) is at 0.9
    assert episodes_to_solve(solved) is None


def test_summarise_uses_the_last_hundred_episodes():
    log = EpisodeLog(limit=150)
    log.rows = [
        {
            "episode": i + 1,
            "task_reward": 1 if i < 50 else 3,
            "steps": 300 if i < 50 else 15,
            "optimal_steps": 10,
            "solved": int(i >= 50),
            "wall_s": 0.0,
            "env_steps": 10 * (i + 1),
        }
        for i in range(150)
    ]
    summary = summarise(log, env_steps=123, wall_s=4.5)
    assert summary["final100_reward"] == 3.0
    assert summary["final100_steps"] == 15.0
    assert summary["final100_steps_ratio"] == 1.5
    assert summary["final100_solve_rate"] == 1.0
    # the window ending at episode 69 (50..69) holds one failure: 19/20 = 0.95 already passes
    assert summary["episodes_to_solve"] == 69
    assert summary["env_steps"] == 123 and summary["episodes"] == 150
    # episodes 51..150 are the first 100 all solved; their mean ratio is 1.5, not above it
    assert summary["env_steps_to_solve"] == summary["env_steps_to_ratio"] == 1500


def test_env_steps_to_solve_and_to_ratio_golden_values():
    log = EpisodeLog(limit=None)
    solved = [0] * 10 + [1] * 130
    steps = [300] * 10 + [40] * 100 + [12] * 30  # optimal 10: ratio 4.0, then 1.2
    log.rows = [
        {"solved": s, "steps": n, "optimal_steps": 10, "task_reward": 3 * s, "env_steps": 7 * i}
        for i, (s, n) in enumerate(zip(solved, steps), start=1)
    ]
    summary = summarise(log, env_steps=7 * 140, wall_s=0.0)
    # episodes 11..110 are the first 100 solved in a row
    assert summary["env_steps_to_solve"] == 7 * 110
    # the trailing-100 mean ratio is (100 - j) * 4.0 + j * 1.2 over 100 <= 1.5 from j = 90 on:
    # the window ending at episode 110 + 90 = 200 is past the run, so never
    assert summary["env_steps_to_ratio"] is None
    log.rows += [dict(log.rows[-1], env_steps=7 * i) for i in range(141, 211)]
    summary = summarise(log, env_steps=7 * 210, wall_s=0.0)
    assert summary["env_steps_to_ratio"] == 7 * 200


def test_env_steps_to_reward90_is_the_papers_figure_golden_values():
    log = EpisodeLog(limit=None)
    # 20 episodes that reach only the key (reward 1 of 3), then episodes with all three events
    rewards = [1] * 20 + [3] * 120
    log.rows = [
        {
            "solved": int(r == 3),
            "steps": 50,
            "optimal_steps": 10,
            "task_reward": r,
            "env_steps": 50 * i,
        }
        for i, r in enumerate(rewards, start=1)
    ]
    # the trailing-100 mean reaches 2.7 when at most 15 of its episodes earned 1:
    # (15 * 1 + 85 * 3) / 100 = 2.7, the window ending at episode 105
    summary = summarise(log, env_steps=50 * 140, wall_s=0.0, most_task_reward=3)
    assert summary["env_steps_to_reward90"] == 50 * 105
    # all solved first at episode 120: the solve figure waits 15 episodes longer
    assert summary["env_steps_to_solve"] == 50 * 120
    assert "env_steps_to_reward90" not in summarise(log, env_steps=7000, wall_s=0.0)
    short = EpisodeLog(limit=None)
    short.rows = log.rows[:99]
    figures = summarise(short, env_steps=50 * 99, wall_s=0.0, most_task_reward=3)
    assert figures["env_steps_to_reward90"] is None


def test_episode_rows_count_the_env_steps_up_to_their_last_step():
    log = EpisodeLog(limit=None)
    rows = log.record(fake_batch({(2, 1): SOLVED, (0, 3): KEY_ONLY}), 0.0, env_steps=30)
    # 3 grids step together: time 1 ends after 30 + 2 * 3 frames, time 3 after 30 + 4 * 3
    assert [r["env_steps"] for r in rows] == [36, 42]


def test_rows_from_before_the_env_steps_column_give_no_env_step_figures():
    log = EpisodeLog(limit=None)
    log.rows = [
        {"solved": 1, "steps": 12, "optimal_steps": 10, "task_reward": 3} for _ in range(120)
    ]
    summary = summarise(log, env_steps=1000, wall_s=0.0)
    assert summary["env_steps_to_solve"] is None and summary["final100_solve_rate"] == 1.0


@pytest.mark.parametrize(
    ("build", "key"),
    [
        (lambda: KDTEnvConfig(size=8, region_size=3), "env.region_size"),
        (lambda: KDTEnvConfig(size=4), "env.size"),
        (lambda: KDTEnvConfig(slip=1.5), "env.slip"),
        (lambda: KDTEnvConfig(task=-1), "env.task"),
        (lambda: KDTEnvConfig(task=1, layout="per_episode"), "env.layout"),
        (lambda: KDTEnvConfig(keep_door=True), "env.keep_door"),
        (lambda: MiniGridEnvConfig(task=1), "env.task"),
        (lambda: LossConfig(lr=-1e-3), "loss.lr"),
        (lambda: ManagerConfig(alpha=2.0), "manager.alpha"),
        (lambda: TrainConfig(episodes=0), "episodes"),
    ],
)
def test_bad_config_values_name_their_key(build, key):
    with pytest.raises(ValueError, match="^" + re.escape(key) + " "):
        build()


def test_config_round_trips_through_a_dict():
    from dataclasses import asdict

    config = TrainConfig(seed=3, env=KDTEnvConfig(size=16, num_envs=4))
    assert TrainConfig.from_dict(asdict(config)) == config
    with pytest.raises(ValueError, match="unknown config keys"):
        TrainConfig.from_dict({**asdict(config), "sede": 1})
    assert math.isclose(config.loss.lr, 7e-4)


@pytest.mark.parametrize("backend", ["tensorboard", "wandb"])
def test_missing_logger_package_is_named(tmp_path: Path, backend: str, monkeypatch):
    from torchrl_hrl.experiment import LoggerConfig, scalar_logger

    monkeypatch.setattr(scalar_logger.importlib.util, "find_spec", lambda name: None)
    with pytest.raises(ImportError, match=f"logger.backend='{backend}' needs the '{backend}'"):
        scalar_logger.ScalarLogger(LoggerConfig(backend=backend), tmp_path)


def test_a_task_reaches_the_env_and_keeps_the_world_of_the_seed():
    from torchrl_hrl.experiment import make_env

    envs = [make_env(TrainConfig(env=KDTEnvConfig(task=k, num_envs=2))) for k in (0, 1)]
    first, second = (env.base_env.dynamics for env in envs)
    assert torch.equal(first.wall_col, second.wall_col)  # one world
    moved = [not torch.equal(getattr(first, n), getattr(second, n)) for n in ("key_x", "goal_x")]
    assert any(moved) or not torch.equal(first.goal_y, second.goal_y)
