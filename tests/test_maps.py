"""Key-Door-Treasure maps typed in ASCII (issue 25, item 2): the legend and its refusals, a drawn
layout written as a map plays its episodes bit for bit (env and recipe), rectangles through
both front ends and the compressions, and a sequence of maps as a transfer run."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import subprocess
from pathlib import Path

import forked_recipes
import gymnasium as gym
import pytest
import torch
from tiny_runs import tiny_config
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

import torchrl_hrl  # noqa: F401  (registers the gymnasium ids)
from torchrl_hrl import ConnectedRegionCompression, RegionCompression, keys
from torchrl_hrl.envs.kdt import KeyDoorTreasureEnv
from torchrl_hrl.envs.kdt.maps import GridMap
from torchrl_hrl.envs.kdt.rendering import layout_map
from torchrl_hrl.experiment import KDTEnvConfig, TrainConfig, Trainer
from torchrl_hrl.experiment.config import TransferConfig, check_transfer
from torchrl_hrl.experiment.transfer import run_transfer

ROOT = Path(__file__).resolve().parent.parent
MAPS = ROOT / "maps"
WIDE = [str(MAPS / name) for name in ("wide.txt", "wide_b.txt", "wide_c.txt")]
TINY = [
    "env.num_envs=2",
    "env.max_steps=20",
    "replay.batch_size=32",
    "logger.progress=false",
    "checkpoint_every=0",
]

SMALL = """\
##########
#S..#....#
#SK.D..G.#
#S..#....#
##########
"""


def rollout(env, steps: int = 120) -> torch.Tensor:
    """Positions, rewards, dones and yardsticks of random actions (auto-reset)."""
    generator = torch.Generator().manual_seed(0)
    td, out = env.reset(), []
    for _ in range(steps):
        td["action"] = torch.randint(env.action_spec.space.n, env.batch_size, generator=generator)
        transition, td = env.step_and_maybe_reset(td)
        nxt = transition["next"]
        out.append(
            torch.cat(
                [
                    nxt[keys.POSITION].flatten(1),
                    nxt["reward"].long(),
                    nxt["done"].long(),
                    nxt[keys.OPTIMAL_STEPS].view(-1, 1),
                ],
                -1,
            )
        )
    return torch.stack(out)


# ------------------------------------------------------------------------------- the legend
@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("#####\n#SKx#\n#####\n", r"row 1, col 3: unknown character 'x'"),
        ("#####\n#SK#\n#####\n", r"row 1 has 4 cells, row 0 has 5: a map is a rectangle"),
        ("#####\n#.KDG\n#####\n", r"row 1, col 4: 'G' on the border"),
        ("######\n#.KDG#\n######\n", r"no 'S' \(start\) cell"),
        ("#######\n#SKKDG#\n#######\n", r"2 'K' \(key\) cells \(row 1 col 2, row 1 col 3\)"),
        ("######\n#SK.G#\n######\n", r"0 'D' \(door\) cells"),
        ("#######\n#SKG.D#\n#######\n", r"the treasure is reached from the start at row 1, col 1"),
        (
            "#######\n#S#KDG#\n#######\n",
            r"the key cannot be reached from the start at row 1, col 1",
        ),
        ("########\n#SK.D#G#\n########\n", r"the treasure cannot be reached through the door"),
        ("", r"the map is empty"),
    ],
)
def test_bad_maps_are_refused_in_one_line_naming_the_map(text, problem):
    with pytest.raises(ValueError, match=rf"^bad\.txt: (the map has )?{problem}") as error:
        KeyDoorTreasureEnv(map=GridMap.from_text(text, source="bad.txt"))
    assert "\n" not in str(error.value)


def test_a_map_takes_no_task_seeded_world_or_fixed_start():
    grid_map = GridMap.from_text(SMALL, "small")
    for kwargs, named in (({"task": 0}, "task=None"), ({"fixed_start": True}, "fixed_start")):
        with pytest.raises(ValueError, match=f"^small: a map is one layout.*{named}"):
            KeyDoorTreasureEnv(map=grid_map, **kwargs)
    with pytest.raises(ValueError, match="^world=1: small is the world"):
        KeyDoorTreasureEnv(map=grid_map, world=1)


# ------------------------------------------------------------------------------- play
def test_a_drawn_layout_written_as_a_map_plays_its_episodes():
    for world, interaction in ((3, "contact"), (11, "explicit")):
        drawn = KeyDoorTreasureEnv(
            size=8, batch_size=(4,), world=world, seed=world, interaction=interaction
        )
        grid_map = GridMap.from_text(layout_map(drawn.dynamics).text)
        typed = KeyDoorTreasureEnv(
            batch_size=(4,), map=grid_map, seed=world, interaction=interaction
        )
        assert torch.equal(typed.dynamics.start_cost, drawn.dynamics.start_cost)
        assert torch.equal(typed.reset()[keys.WORLD], drawn.reset()[keys.WORLD])
        assert torch.equal(rollout(typed), rollout(drawn))


def test_a_rectangle_plays_through_both_front_ends():
    grid_map = GridMap.from_text(SMALL)
    env = KeyDoorTreasureEnv(batch_size=(3,), map=grid_map, seed=0, slip=0.0)
    check_env_specs(env)
    td = env.reset()
    assert env.render().splitlines()[2][2:] == "K.D..G.#"
    # every start cell of the map, the yardstick counted by hand: to the key, the bump that
    # opens the door, the door cell, then three steps to the treasure
    assert {tuple(p) for p in td[keys.POSITION].tolist()} <= {(1, 1), (1, 2), (1, 3)}
    by_start = {(1, 1): 8, (1, 2): 7, (1, 3): 8}
    assert td[keys.OPTIMAL_STEPS].tolist() == [
        by_start[tuple(p)] for p in td[keys.POSITION].tolist()
    ]
    gym_env = gym.make("torchrl_hrl/KeyDoorTreasure-v0", map=grid_map)
    obs, info = gym_env.reset(seed=4)
    assert gym_env.observation_space["position"].contains(obs["position"])
    twin = KeyDoorTreasureEnv(batch_size=(), map=grid_map)
    twin.dynamics.restart(4)
    twin.dynamics.reset(torch.ones(1, dtype=torch.bool))
    assert tuple(obs["position"]) == tuple(twin.dynamics.position[0].tolist())
    assert info["optimal_steps"] == by_start[tuple(obs["position"])]


def test_tiles_and_connected_regions_cover_a_rectangle():
    grid_map = GridMap.load(WIDE[0])
    for compression in (
        RegionCompression(size=(16, 8), region_size=4),
        ConnectedRegionCompression(size=(16, 8), region_size=4),
    ):
        env = TransformedEnv(KeyDoorTreasureEnv(batch_size=(2,), map=grid_map, seed=0), compression)
        regions = env.rollout(50, break_when_any_done=False)["region"]
        assert 0 <= regions.min() and regions.max() < compression.num_regions
    # the connected tiling cuts the block holding the wall below the door in two
    left, right = compression.compress(torch.tensor([[5, 5], [7, 5]]))[0].tolist()
    assert left != right
    with pytest.raises(ValueError, match=r"divide both sides of the 16 x 8 grid.*\[1, 2, 4, 8\]"):
        ConnectedRegionCompression(size=(16, 8), region_size=3)
    with pytest.raises(ValueError, match=r"^env.region_size must divide the 16 x 8 map"):
        KDTEnvConfig(map=WIDE[0], region_size=3)


# ------------------------------------------------------------------------------- recipes
def recipe(name: str, *overrides: str, cwd: Path) -> subprocess.CompletedProcess:
    return forked_recipes.run(name, *overrides, *TINY, cwd=cwd, timeout=300)


def episodes(run_dir: Path) -> str:
    """``episodes.csv`` of a run less its ``wall_s`` column."""
    rows = list(csv.reader((run_dir / "episodes.csv").read_text().splitlines()))
    keep = [i for i, name in enumerate(rows[0]) if name != "wall_s"]
    out = io.StringIO()
    csv.writer(out).writerows([[row[i] for i in keep] for row in rows])
    return out.getvalue()


def test_a_map_of_the_drawn_layout_trains_its_episodes(tmp_path: Path):
    """What the recipe runs (``Trainer.from_config``), in this process."""
    drawn = tiny_config(seed=2, episodes=10, env=KDTEnvConfig(num_envs=2, max_steps=20))
    base = drawn.env.make_base_env(num_envs=1, seed=2, device="cpu")
    (tmp_path / "drawn.txt").write_text(layout_map(base.dynamics).text)
    typed = dataclasses.replace(
        drawn, env=dataclasses.replace(drawn.env, map=f"{tmp_path}/drawn.txt")
    )
    for name, config in (("drawn", drawn), ("typed", typed)):
        config.checkpoint_every = 0
        Trainer.from_config(config, tmp_path / name).train()
    assert episodes(tmp_path / "drawn") == episodes(tmp_path / "typed")


@pytest.mark.slow
def test_a_map_of_the_drawn_layout_trains_its_episodes_through_the_recipe(tmp_path: Path):
    seed = 4
    drawn = TrainConfig(seed=seed, env=KDTEnvConfig(size=8, num_envs=3)).env
    base = drawn.make_base_env(num_envs=1, seed=seed, device="cpu")
    (tmp_path / "drawn.txt").write_text(layout_map(base.dynamics).text)
    tiny = ["episodes=8", f"seed={seed}"]
    first = recipe("train.py", "env=kdt8", *tiny, f"hydra.run.dir={tmp_path}/drawn", cwd=tmp_path)
    second = recipe(
        "train.py",
        "env=kdt",
        "env.map=drawn.txt",
        *tiny,
        f"hydra.run.dir={tmp_path}/typed",
        cwd=tmp_path,
    )
    assert first.returncode == 0 and second.returncode == 0, second.stderr[-2000:]
    assert episodes(tmp_path / "drawn") == episodes(tmp_path / "typed")
    summary = json.loads((tmp_path / "typed" / "summary.json").read_text())
    assert summary["config"]["env"]["map"] == str(tmp_path / "drawn.txt")


def test_a_bad_map_stops_the_recipe_in_one_line_writing_nothing(tmp_path: Path):
    (tmp_path / "bad.txt").write_text("#####\n#SKx#\n#####\n")
    result = recipe(
        "train.py", "env=kdt", "env.map=bad.txt", f"hydra.run.dir={tmp_path}/run", cwd=tmp_path
    )
    assert result.returncode == 2
    assert result.stderr.strip().endswith(
        f"env.map={tmp_path}/bad.txt: row 1, col 3: unknown character 'x' (# wall, . floor, "
        "S start, K key, D door, G treasure)"
    )
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_a_sequence_of_maps_is_a_transfer_run_of_the_recipe(tmp_path: Path):
    maps = f"transfer.maps=[{','.join(WIDE)}]"
    result = recipe(
        "transfer.py",
        "env=kdt",
        "tasks=3",
        maps,
        "episodes=6",
        f"hydra.run.dir={tmp_path}/run",
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    figures = json.loads((tmp_path / "run" / "transfer.json").read_text())
    assert figures["env_tasks"] == ["wide.txt", "wide_b.txt", "wide_c.txt"]


def test_a_sequence_of_maps_is_a_transfer_run(tmp_path: Path):
    config = TrainConfig(episodes=4, env=KDTEnvConfig(num_envs=2, max_steps=20))
    config.logger.progress, config.checkpoint_every = False, 0
    result = run_transfer(config, 2, tmp_path / "run", TransferConfig(maps=WIDE[:2]))
    assert result["env_tasks"] == ["wide.txt", "wide_b.txt"]
    task1 = json.loads((tmp_path / "run" / "task1" / "transfer" / "summary.json").read_text())
    assert task1["config"]["env"]["map"] == WIDE[1]


def test_maps_of_a_transfer_share_their_walls(tmp_path: Path):
    config = TrainConfig(env=KDTEnvConfig())
    other = tmp_path / "other.txt"
    other.write_text(Path(WIDE[1]).read_text().replace("#S..K.#", "#S..K##"))
    with pytest.raises(
        ValueError,
        match=r"^transfer.maps must share the walls of the first map: "
        rf"{other}: row 6, col 5 is '#' there and '\.' in env.map=",
    ):
        check_transfer(config, 2, maps=[WIDE[0], str(other)])
    with pytest.raises(ValueError, match=r"^transfer.maps must name one map per task"):
        check_transfer(config, 3, maps=WIDE[:2])
    with pytest.raises(ValueError, match=r"^env.map must be null with transfer.maps"):
        check_transfer(TrainConfig(env=KDTEnvConfig(map=WIDE[0])), 3, maps=WIDE)
    assert [env.map for env in check_transfer(config, 3, maps=WIDE)] == WIDE
