"""The state compression: region tiling, its specs, replay-buffer use and a pluggable subclass."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_hrl.compression import RegionCompression, StateCompression
from torchrl_hrl.envs.kdt import KeyDoorTreasureEnv


def all_cells(size: int) -> torch.Tensor:
    """Long ``[size * size, 2]``: every ``(x, y)`` of the grid, walls included."""
    ys, xs = torch.meshgrid(torch.arange(size), torch.arange(size), indexing="ij")
    return torch.stack((xs.flatten(), ys.flatten()), dim=-1)


@pytest.mark.parametrize(("size", "regions"), [(8, 4), (16, 16)])
def test_region_and_cell_counts(size, regions):
    compression = RegionCompression(size=size, region_size=4)
    assert compression.num_regions == regions and compression.cells_per_region == 16
    region, local_cell = compression.compress(all_cells(size))
    assert torch.bincount(region).tolist() == [16] * regions
    assert local_cell.min() == 0 and local_cell.max() == 15
    pairs = {(r, c) for r, c in zip(region.tolist(), local_cell.tolist())}
    assert len(pairs) == size * size, "(region, local_cell) identifies the cell"


def test_row_major_numbering():
    compression = RegionCompression(size=8, region_size=4)
    cells = torch.tensor([[0, 0], [4, 0], [0, 4], [7, 7], [5, 6], [3, 1]])
    region, local_cell = compression.compress(cells)
    assert region.tolist() == [0, 1, 2, 3, 3, 0]
    # (5, 6) sits at column 1, row 2 of region 3; (3, 1) at column 3, row 1 of region 0
    assert local_cell.tolist() == [0, 0, 0, 15, 2 * 4 + 1, 1 * 4 + 3]


def test_region_bounds_match_compress():
    compression = RegionCompression(size=16, region_size=4)
    for region in range(compression.num_regions):
        x0, y0, x1, y1 = compression.region_bounds(region)
        ys, xs = torch.meshgrid(torch.arange(y0, y1), torch.arange(x0, x1), indexing="ij")
        inside = torch.stack((xs.flatten(), ys.flatten()), -1)
        assert (compression.compress(inside)[0] == region).all()
    with pytest.raises(ValueError, match="^region must be in"):
        compression.region_bounds(16)


@pytest.mark.parametrize("size", [8, 16])
def test_env_outputs_and_specs(size):
    env = TransformedEnv(
        KeyDoorTreasureEnv(size=size, batch_size=(8,), seed=0),
        RegionCompression(size=size, region_size=4),
    )
    spec = env.observation_spec
    assert spec["region"].space.n == (size // 4) ** 2 and spec["local_cell"].space.n == 16
    assert spec["region"].shape == (8,)
    rollout = env.rollout(30, break_when_any_done=False)
    reference = RegionCompression(size=size, region_size=4)
    for td in (rollout, rollout["next"]):
        region, local_cell = reference.compress(td["position"])
        assert torch.equal(td["region"], region) and torch.equal(td["local_cell"], local_cell)


def test_replay_buffer_samples_are_compressed_at_both_ends():
    env = KeyDoorTreasureEnv(size=8, batch_size=(4,), seed=0)
    rollout = env.rollout(25, break_when_any_done=False)
    buffer = ReplayBuffer(storage=LazyTensorStorage(100), batch_size=32)
    buffer.extend(rollout.reshape(-1))
    sample = buffer.sample()
    compression = RegionCompression(size=8, region_size=4)
    compressed = compression(sample.clone())
    for key in ((), ("next",)):
        position = sample[(*key, "position")]
        expected = (position[:, 1] // 4) * 2 + position[:, 0] // 4
        assert torch.equal(compressed[(*key, "region")], expected)
        assert torch.equal(
            compressed[(*key, "local_cell")], (position[:, 1] % 4) * 4 + position[:, 0] % 4
        )
    # a [B, T] batch keeps its shape
    batch = compression(rollout.clone())
    assert batch["next", "region"].shape == (4, 25)


def test_root_only_tensordict():
    compression = RegionCompression(size=8, region_size=4)
    td = compression(TensorDict({"position": torch.tensor([[6, 1]])}, batch_size=[1]))
    assert td["region"].tolist() == [1] and "next" not in td.keys()


class LookupCompression(StateCompression):
    """A learned-compression stand-in: a table of cluster ids per cell (e.g. from k-means).

    ``local_cell`` is the cell's rank inside its cluster, so a worker still sees a small input.
    """

    def __init__(self, labels: torch.Tensor) -> None:
        super().__init__()
        self.size = labels.shape[0]
        flat = labels.flatten()
        rank = torch.zeros_like(flat)
        for cluster in flat.unique():
            members = (flat == cluster).nonzero().squeeze(-1)
            rank[members] = torch.arange(members.numel())
        self.register_buffer("labels", flat)
        self.register_buffer("rank", rank)

    @property
    def num_regions(self) -> int:
        return int(self.labels.max()) + 1

    @property
    def cells_per_region(self) -> int:
        return int(self.rank.max()) + 1

    def compress(self, position: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        cell = position[..., 1] * self.size + position[..., 0]
        return self.labels[cell], self.rank[cell]


def test_a_learned_style_compression_plugs_in():
    # two clusters: the left three columns and the rest
    labels = (torch.arange(8).view(1, 8) >= 3).long().expand(8, 8)
    env = TransformedEnv(
        KeyDoorTreasureEnv(size=8, batch_size=(16,), seed=0), LookupCompression(labels)
    )
    check_env_specs(env)
    assert env.observation_spec["region"].space.n == 2
    assert env.observation_spec["local_cell"].space.n == 5 * 8
    rollout = env.rollout(20, break_when_any_done=False)
    x = rollout["next", "position"][..., 0]
    assert torch.equal(rollout["next", "region"], (x >= 3).long())


@pytest.mark.parametrize(
    ("kwargs", "argument"),
    [
        ({"size": 8, "region_size": 0}, "region_size"),
        ({"size": 8, "region_size": 2.0}, "region_size"),
        ({"size": 0}, "size"),
    ],
)
def test_bad_arguments(kwargs, argument):
    with pytest.raises(ValueError, match=f"^{argument} must"):
        RegionCompression(**kwargs)


def test_tiling_smaller_than_the_env_grid_is_refused():
    env = TransformedEnv(KeyDoorTreasureEnv(size=16), RegionCompression(size=8, region_size=4))
    with pytest.raises(ValueError, match="^size must cover the env's grid"):
        env.observation_spec  # noqa: B018
