"""The fitted compressions (issue 16): k-means and transition-graph regions from a warm-up."""

from __future__ import annotations

import csv
import pickle
from functools import partial
from pathlib import Path

import networkx as nx
import pytest
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_hrl.compression.fitted import (
    OUTSIDE,
    GridWalk,
    RegionTableCompression,
    gap_cells,
    grid_graph,
    partition_cells,
)
from torchrl_hrl.compression.graph import TransitionGraphCompression
from torchrl_hrl.compression.kmeans import KMeansCompression
from torchrl_hrl.envs.kdt import KeyDoorTreasureEnv
from torchrl_hrl.experiment import (
    GymEnvConfig,
    HRLTrainer,
    KDTEnvConfig,
    MiniGridEnvConfig,
    ReplayConfig,
    TrainConfig,
)
from torchrl_hrl.experiment import trainer as trainer_module
from torchrl_hrl.experiment.build import make_compression, make_env
from torchrl_hrl.experiment.warmup import warm_up

FITTED = ("kmeans", "graph")


def kdt_config(
    compression: str,
    size: int = 8,
    seed: int = 0,
    warmup_steps: int = 100,
    max_steps: int = 300,
    **overrides,
) -> TrainConfig:
    env = KDTEnvConfig(
        size=size,
        compression=compression,
        num_envs=4,
        warmup_steps=warmup_steps,
        max_steps=max_steps,
    )
    settings = {"env": env, "seed": seed, "episodes": 12, "checkpoint_every": 6}
    config = TrainConfig(**(settings | overrides), replay=ReplayConfig(batch_size=64))
    config.logger.progress = False
    return config


def regions_of(table: torch.Tensor) -> list[list[int]]:
    """The cell indices of each region of a table."""
    flat = table.flatten()
    return [torch.nonzero(flat == r).flatten().tolist() for r in range(int(flat.max()) + 1)]


# ------------------------------------------------------------------------------ the partition
def test_a_cluster_across_a_wall_is_cut_into_its_parts():
    passable = torch.ones(3, 5, dtype=torch.bool)
    passable[:, 2] = False  # a wall with no gap: the two sides never meet
    every_cell = set(range(15))
    table = partition_cells([every_cell], passable)
    assert table.tolist() == [[0, 0, OUTSIDE, 1, 1]] * 3


def test_doorways_are_regions_of_their_own():
    passable = torch.ones(3, 5, dtype=torch.bool)
    passable[[0, 2], 2] = False  # a wall with a gap in the middle row
    doorways = gap_cells(passable)
    assert torch.nonzero(doorways).tolist() == [[1, 2]]
    table = partition_cells([set(range(15))], passable, doorways)
    # left part, the doorway, right part, numbered by their first cell in row-major order
    assert table.tolist() == [[0, 0, -1, 1, 1], [0, 0, 2, 1, 1], [0, 0, -1, 1, 1]]


def test_a_corridor_is_not_a_doorway():
    passable = torch.zeros(5, 5, dtype=torch.bool)
    passable[1:4, 2] = True  # a one-cell-wide corridor
    assert not gap_cells(passable).any()


def test_clusters_must_cover_every_passable_cell():
    passable = torch.ones(2, 2, dtype=torch.bool)
    with pytest.raises(ValueError, match="clusters leave 1 passable cells out, e.g. 3"):
        partition_cells([{0, 1, 2}], passable)


def test_region_table_arguments():
    with pytest.raises(ValueError, match="must use every id 0 .. 2; missing \\[1\\]"):
        RegionTableCompression(torch.tensor([[0, 2], [-1, 0]]))
    with pytest.raises(ValueError, match="regions must be a long"):
        RegionTableCompression(torch.zeros(2, 2))


@pytest.mark.parametrize("compression", FITTED)
@pytest.mark.parametrize("size", [8, 16])
def test_fitted_regions_are_connected(compression, size):
    for seed in (0, 1):
        fitted = warm_up(kdt_config(compression, size=size, seed=seed))
        table = fitted.compression.table
        graph = grid_graph(table != OUTSIDE)
        assert sorted(graph) == torch.nonzero(table.flatten() != OUTSIDE).flatten().tolist()
        for cells in regions_of(table):
            assert nx.is_connected(graph.subgraph(cells)), (seed, cells)


# -------------------------------------------------------------------------- the interface
@pytest.mark.parametrize("compression", FITTED)
def test_interface_on_the_env(compression):
    fitted = warm_up(kdt_config(compression))
    base = KeyDoorTreasureEnv(size=8, batch_size=(4,), seed=0, share_layout=True)
    env = TransformedEnv(base, make_compression(fitted.config))
    check_env_specs(env)
    spec = env.observation_spec
    assert spec["region"].space.n == fitted.compression.num_regions
    assert spec["local_cell"].space.n == fitted.compression.cells_per_region
    rollout = env.rollout(100, break_when_any_done=False)
    table = fitted.compression.table
    for td in (rollout, rollout["next"]):
        x, y = td["position"][..., 0], td["position"][..., 1]
        assert torch.equal(td["region"], table[y, x])
        assert int(td["local_cell"].max()) < fitted.compression.cells_per_region
    # every passable cell has its own (region, local_cell)
    ys, xs = torch.nonzero(table != OUTSIDE, as_tuple=True)
    region, local_cell = fitted.compression.compress(torch.stack((xs, ys), -1))
    assert len(set(zip(region.tolist(), local_cell.tolist()))) == len(xs)


def test_with_direction_the_local_cell_holds_the_facing():
    compression = RegionTableCompression(torch.tensor([[0, 0, 1]]), with_direction=True)
    assert compression.in_keys == ["position", "direction"]
    assert compression.cells_per_region == 2 * 4
    region, local_cell = compression.compress(torch.tensor([[1, 0], [2, 0]]), torch.tensor([3, 1]))
    assert region.tolist() == [0, 1] and local_cell.tolist() == [1 * 4 + 3, 0 * 4 + 1]


def test_the_env_must_match_the_table():
    fitted = warm_up(kdt_config("graph"))
    env = TransformedEnv(KeyDoorTreasureEnv(size=10), make_compression(fitted.config))
    with pytest.raises(ValueError, match="the region table is 8 x 8 .* the env's grid is 10 x 10"):
        env.observation_spec  # noqa: B018


# --------------------------------------------------------------------- fitting, determinism
@pytest.mark.parametrize("compression", FITTED)
def test_the_fit_is_deterministic(compression):
    first = warm_up(kdt_config(compression, size=16))
    second = warm_up(kdt_config(compression, size=16))
    assert first.config.env.regions == second.config.env.regions
    assert torch.equal(first.rollout["next", "position"], second.rollout["next", "position"])
    other = warm_up(kdt_config(compression, size=16, seed=1))
    assert other.config.env.regions != first.config.env.regions  # another layout


def test_the_warm_up_leaves_the_run_s_random_stream_alone():
    torch.manual_seed(5)
    expected = torch.rand(3)
    torch.manual_seed(5)
    warm_up(kdt_config("kmeans"))
    assert torch.equal(torch.rand(3), expected)


def test_kmeans_k_sets_the_clusters_of_the_visited_cells():
    passable = torch.ones(4, 8, dtype=torch.bool)
    walk = GridWalk(passable, visits=passable.long(), moves=torch.zeros(0, 2, dtype=torch.long))
    for k in (1, 2, 4):
        assert KMeansCompression.fit(walk, k=k, seed=0).num_regions == k
    with pytest.raises(ValueError, match="k must be a positive integer"):
        KMeansCompression.fit(walk, k=0, seed=0)


def test_the_graph_partition_cuts_between_two_rooms():
    # two 3x3 rooms joined by one doorway cell; the walk saw every move
    passable = torch.zeros(5, 9, dtype=torch.bool)
    passable[1:4, 1:4] = passable[1:4, 5:8] = True
    passable[2, 4] = True
    graph = grid_graph(passable)
    moves = torch.tensor(list(graph.edges))
    walk = GridWalk(passable, visits=passable.long(), moves=moves)
    compression = TransitionGraphCompression.fit(walk, target_size=9, seed=0)
    table = compression.table
    left = {int(table[y, x]) for y in range(1, 4) for x in range(1, 4)}
    right = {int(table[y, x]) for y in range(1, 4) for x in range(5, 8)}
    assert compression.num_regions == 2 and len(left) == len(right) == 1 and left != right
    # with its doorway a region of its own: the two rooms and the doorway
    apart = TransitionGraphCompression.fit(
        walk, target_size=9, seed=0, doorways=gap_cells(passable)
    )
    assert apart.num_regions == 3 and int(apart.table[2, 4]) == 2  # after (5, 1), row-major


# --------------------------------------------------------------------------------- MiniGrid
def fourrooms_rooms(passable: torch.Tensor, doorways: torch.Tensor) -> torch.Tensor:
    """The room of each cell of a FourRooms layout (-1 on walls and hallways): the connected
    parts of the passable cells once the hallways are taken out."""
    rooms = torch.full(passable.shape, -1)
    graph = grid_graph(passable & ~doorways)
    for number, cells in enumerate(nx.connected_components(graph)):
        rooms.view(-1)[list(cells)] = number
    return rooms


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fourrooms_graph_regions_do_not_straddle_a_wall(seed):
    from torchrl_hrl.envs.minigrid.env import layout_cells

    config = TrainConfig(
        seed=seed,
        env=MiniGridEnvConfig(id="MiniGrid-FourRooms-v0", compression="graph"),
    )
    fitted = warm_up(config)
    passable, _ = layout_cells(config.env.id, seed=seed)
    # the hallways: passable cells on the wall lines of the cross
    hallways = torch.zeros_like(passable)
    hallways[9, :] = passable[9, :]
    hallways[:, 9] = passable[:, 9]
    rooms = fourrooms_rooms(passable, hallways)
    assert sorted(rooms.unique().tolist()) == [-1, 0, 1, 2, 3]
    for cells in regions_of(fitted.compression.table):
        held = {int(rooms.view(-1)[cell]) for cell in cells} - {-1}
        assert len(held) <= 1, f"region of cells {cells} holds rooms {held}"
    assert fitted.compression.with_direction


# ------------------------------------------------------------------------ in a training run
def episode_rows(run_dir: Path) -> list[dict]:
    with open(run_dir / "episodes.csv", newline="") as handle:
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(handle)]


def test_a_run_counts_its_warm_up_and_a_resume_reloads_the_partition(tmp_path, monkeypatch):
    short = {"warmup_steps": 40, "max_steps": 40}  # every grid ends an episode in the warm-up
    summary = HRLTrainer.from_config(kdt_config("graph", **short), tmp_path / "whole").train()
    warmup = summary["warmup"]
    assert warmup["env_steps"] == 4 * 40 and warmup["episodes"] >= 4
    rows = episode_rows(tmp_path / "whole")
    assert len(rows) == summary["episodes"] == 12
    assert int(rows[warmup["episodes"] - 1]["env_steps"]) <= warmup["env_steps"]
    assert int(rows[warmup["episodes"]]["env_steps"]) > warmup["env_steps"]
    assert summary["env_steps"] > warmup["env_steps"]
    regions = summary["config"]["env"]["regions"]
    assert len(regions) == 64

    def no_refit(config):
        raise AssertionError("a resume fitted the partition again")

    monkeypatch.setattr(trainer_module, "warm_up", no_refit)
    resumed = HRLTrainer.from_config(
        kdt_config("graph", **short, episodes=16, resume=str(tmp_path / "whole")),
        tmp_path / "whole",
    )
    assert resumed.record["config"]["env"]["regions"] == regions
    assert resumed.record["warmup"] == warmup
    assert resumed.train()["episodes"] == 16
    assert episode_rows(tmp_path / "whole")[:12] == rows


def test_collector_workers_get_the_frozen_partition():
    fitted = warm_up(kdt_config("kmeans"))
    factory = pickle.loads(pickle.dumps(partial(make_env, fitted.config, num_envs=2, stream=1)))
    env = factory()
    assert torch.equal(env.transform[0].table, fitted.compression.table)


# ---------------------------------------------------------------------------- config refusals
@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"compression": "graph", "kmeans_k": 4}, "env.kmeans_k is read only with"),
        ({"compression": "kmeans", "kmeans_k": 0}, "env.kmeans_k must be >= 1 or null"),
        ({"compression": "graph", "region_cells": 0}, "env.region_cells must be >= 1"),
        ({"compression": "kmeans", "warmup_steps": 0}, "env.warmup_steps must be >= 1"),
        ({"compression": "graph", "layout": "per_episode"}, "env.layout must be 'per_run'"),
        ({"compression": "connected", "regions": [0, 1]}, "env.regions is the fitted"),
        ({"compression": "graph", "regions": [0, -2]}, "env.regions must hold region ids"),
    ],
)
def test_config_refusals(settings, message):
    with pytest.raises(ValueError, match=message):
        KDTEnvConfig(**settings)


def test_a_gymnasium_env_names_its_compression():
    with pytest.raises(ValueError, match="env.compression must be 'module:function'"):
        GymEnvConfig(compression="graph")


def test_make_compression_needs_the_fitted_partition():
    with pytest.raises(ValueError, match="env.compression=graph needs its fitted partition"):
        make_compression(TrainConfig(env=KDTEnvConfig(compression="graph")))
    with pytest.raises(ValueError, match=r"env.regions must hold one region per cell of the 8 x 8"):
        make_compression(TrainConfig(env=KDTEnvConfig(compression="graph", regions=[0, 0])))
