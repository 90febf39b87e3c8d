"""``examples/compose_by_hand.py``: the hierarchy composed from the front door learns, and is
the recipe's own run (the same episodes as the recipe's golden run)."""

from __future__ import annotations

import csv
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "golden" / "kdt8-separate" / "episodes.csv"  # recipe, seed 0, 60 eps


def load_example():
    spec = importlib.util.spec_from_file_location(
        "compose_by_hand", ROOT / "examples" / "compose_by_hand.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def outcomes() -> list[dict]:
    # seed 0, 80 episodes: about 4,800 env steps, 10 s on one core
    return load_example().main(episodes=80, seed=0)


def test_it_runs_the_episode_budget(outcomes):
    assert len(outcomes) == 80
    assert all(0 <= row["task_reward"] <= 3 for row in outcomes)
    assert [row["env_steps"] for row in outcomes] == sorted(row["env_steps"] for row in outcomes)


def test_it_learns(outcomes):
    # Measured at 80 episodes, seeds 0-4: the first 20 episodes take 89-243 steps on average,
    # the last 20 take 25-30 and all of them are solved (the layout's fewest is 11-16 steps)
    first = [row["steps"] for row in outcomes[:20]]
    last = [row["steps"] for row in outcomes[-20:]]
    assert all(row["solved"] and row["task_reward"] == 3 for row in outcomes[-20:])
    assert sum(last) / 20 < 45
    assert sum(last) < 0.5 * sum(first)


def test_it_gives_the_recipes_episodes(outcomes):
    # tests/golden_runs.py: recipes/train.py env=kdt8 worker=separate seed=0 episodes=60; every
    # value of the example is the recipe's, and so is the order of the random draws
    golden = list(csv.DictReader(GOLDEN.open()))
    assert len(golden) == 60
    for row, want in zip(outcomes, golden, strict=False):
        assert (row["task_reward"], row["steps"], int(row["solved"]), row["env_steps"]) == (
            int(want["task_reward"]),
            int(want["steps"]),
            int(want["solved"]),
            int(want["env_steps"]),
        ), want["episode"]
