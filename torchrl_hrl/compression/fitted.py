"""A fixed partition of a grid's cells into connected regions, as a compression.

The fitted compressions (:class:`~torchrl_hrl.compression.kmeans.KMeansCompression`,
:class:`~torchrl_hrl.compression.graph.TransitionGraphCompression`) cluster the
cells a warm-up walk visited; this module holds what they share: the walk's data
(:class:`GridWalk`), turning clusters of cells into a partition of every cell the agent can
stand on, each region cut into its connected parts (:func:`partition_cells`), and the compression
that reads such a partition (:class:`RegionTableCompression`, whose ``fit`` the fitted ones
specialise).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import networkx as nx
import torch
from torch import Tensor
from torchrl.data import Composite

from torchrl_hrl import keys
from torchrl_hrl.compression.base import DIRECTIONS, StateCompression

OUTSIDE = -1  # the region id of a cell no region holds (a wall) in a region table


@dataclass(frozen=True)
class GridWalk:
    """What a warm-up walk saw of a ``[height, width]`` grid.

    ``passable`` are the cells the agent can stand on (from the env's layout), ``visits`` how
    often the walk stood on each cell, ``moves`` long ``[n, 2]`` cell-index pairs
    ``(y * width + x)`` of the observed moves between two different cells.
    """

    passable: Tensor  # bool [height, width]
    visits: Tensor  # long [height, width]
    moves: Tensor  # long [n, 2]

    @property
    def width(self) -> int:
        return self.passable.shape[1]

    def move_graph(self) -> nx.Graph:
        """The undirected graph of the observed moves, one node per visited cell (index
        ``y * width + x``), one edge per pair of cells a move joined (how often does not count:
        a random walk passes its start cells far more often than the rest)."""
        graph = nx.Graph()
        graph.add_nodes_from(torch.nonzero(self.visits.flatten() > 0).flatten().tolist())
        graph.add_edges_from(map(tuple, self.moves.unique(dim=0).tolist()))
        return graph


def grid_graph(passable: Tensor) -> nx.Graph:
    """The 4-neighbour graph of the passable cells of a bool ``[height, width]`` mask (nodes are
    cell indices ``y * width + x``)."""
    height, width = passable.shape
    graph = nx.Graph()
    graph.add_nodes_from(torch.nonzero(passable.flatten()).flatten().tolist())
    index = torch.arange(height * width).view(height, width)
    for a, b, both in (
        (index[:, :-1], index[:, 1:], passable[:, :-1] & passable[:, 1:]),
        (index[:-1], index[1:], passable[:-1] & passable[1:]),
    ):
        graph.add_edges_from(zip(a[both].tolist(), b[both].tolist()))
    return graph


def gap_cells(passable: Tensor) -> Tensor:
    """Bool ``[height, width]``: the one-cell gaps in a wall between two open areas (a doorway:
    walls on two opposite sides, and on each of the two open sides a passable neighbour with a
    passable cell beside it), e.g. Key-Door-Treasure's door and FourRooms' hallways. A cell of
    a one-cell-wide corridor is not one: beside its neighbours there are walls."""
    height, width = passable.shape
    padded = torch.nn.functional.pad(passable, (1, 1, 1, 1), value=False)

    def at(dy: int, dx: int) -> Tensor:
        return padded[1 + dy : 1 + dy + height, 1 + dx : 1 + dx + width]

    def side(dy: int, dx: int) -> Tensor:  # the neighbour at (dy, dx) opens onto a room
        return at(dy, dx) & (at(dy + dx, dx + dy) | at(dy - dx, dx - dy))

    across = side(0, -1) & side(0, 1) & ~at(-1, 0) & ~at(1, 0)  # a gap in a wall running up-down
    along = side(-1, 0) & side(1, 0) & ~at(0, -1) & ~at(0, 1)  # ... in a wall running left-right
    return passable & (across | along)


def partition_cells(
    clusters: list[set[int]], passable: Tensor, doorways: Tensor | None = None
) -> Tensor:
    """A region table from ``clusters`` (sets of cell indices covering every passable cell).

    Each doorway cell becomes a region of its own (a door joins two sides only once it is
    open), and every cluster is cut into its connected parts (4-neighbour moves through its own
    cells), so a region never holds cells that cannot reach each other inside it.

    Returns:
        long ``[height, width]``: regions ``0 .. R - 1`` numbered in row-major order of their
        first cell, :data:`OUTSIDE` where the cell is not passable.
    """
    height, width = passable.shape
    graph = grid_graph(passable)
    label = {cell: number for number, cluster in enumerate(clusters) for cell in cluster}
    missing = set(graph) - set(label)
    if missing:
        raise ValueError(f"clusters leave {len(missing)} passable cells out, e.g. {min(missing)}")
    if doorways is not None:
        for cell in torch.nonzero(doorways.flatten()).flatten().tolist():
            label[cell] = len(clusters) + cell
    same_cluster = nx.Graph()
    same_cluster.add_nodes_from(graph)
    same_cluster.add_edges_from((a, b) for a, b in graph.edges if label[a] == label[b])
    region = torch.full((height * width,), OUTSIDE, dtype=torch.long)
    for number, part in enumerate(sorted(nx.connected_components(same_cluster), key=min)):
        region[list(part)] = number
    return region.view(height, width)


class RegionTableCompression(StateCompression):
    """The compression of a fixed partition of a grid: ``region = regions[y, x]``.

    ``local_cell`` is the cell's rank inside its region (row-major), so ``cells_per_region``
    is the largest region's size; with ``with_direction`` (MiniGrid, where what to do next
    depends on the agent's facing) the compression also reads ``direction`` and the local cell
    is ``rank * 4 + direction``. Cells outside every region (walls) map to region 0: the agent
    never stands there. Picklable, as collector workers need.

    Args:
        regions: long ``[height, width]`` table, regions ``0 .. R - 1`` (every id used) and
            :data:`OUTSIDE` for walls, as :func:`partition_cells` returns.
        with_direction: read ``direction`` too and put it in the local cell.

    Examples:
        >>> import torch
        >>> from torchrl_hrl.compression.fitted import RegionTableCompression
        >>> regions = torch.tensor([[0, 0, -1, 1], [0, 0, -1, 1]])  # two rooms of a 2x4 grid
        >>> compression = RegionTableCompression(regions)
        >>> compression.num_regions, compression.cells_per_region
        (2, 4)
        >>> compression.compress(torch.tensor([[1, 1], [3, 1]]))
        (tensor([0, 1]), tensor([3, 1]))
    """

    def __init__(self, regions: Tensor, *, with_direction: bool = False) -> None:
        if regions.dim() != 2 or regions.dtype != torch.long:
            raise ValueError(
                f"regions must be a long [height, width] table, got {regions.dtype} "
                f"{tuple(regions.shape)}"
            )
        inside = regions[regions != OUTSIDE]
        if inside.numel() == 0 or int(inside.min()) < 0:
            raise ValueError(f"regions must hold ids >= 0 and {OUTSIDE} for walls")
        counts = torch.bincount(inside)
        if bool((counts == 0).any()):
            missing = torch.nonzero(counts == 0).flatten().tolist()
            raise ValueError(f"regions must use every id 0 .. {len(counts) - 1}; missing {missing}")
        self.with_direction = with_direction
        super().__init__()
        flat = regions.flatten()
        # rank of each cell among the cells of its region, in row-major order
        grouped = torch.where(flat == OUTSIDE, len(counts), flat)  # walls last
        order = torch.argsort(grouped * flat.numel() + torch.arange(flat.numel()))
        sorted_regions = grouped[order]
        starts = torch.searchsorted(sorted_regions, sorted_regions)
        rank = torch.empty_like(flat)
        rank[order] = torch.arange(flat.numel()) - starts
        self.register_buffer("table", regions.clone())  # walls OUTSIDE, as given
        self.register_buffer("ranks", torch.where(flat == OUTSIDE, 0, rank).view_as(regions))
        self._num_regions = len(counts)
        self.largest_region = int(counts.max())  # cells of the largest region

    @classmethod
    def fit(
        cls,
        walk: GridWalk,
        *,
        seed: int,
        doorways: Tensor | None = None,
        with_direction: bool = False,
        **parameters: Any,
    ) -> RegionTableCompression:
        """The compression of the clusters of ``walk``: :meth:`cluster` on the graph of its
        moves, and on the grid graph of the passable cells it never visited (they cannot come
        from experience; clustered apart, they do not swell the region next to them), then
        :func:`partition_cells`. ``parameters`` go to :meth:`cluster`."""
        seen = walk.move_graph()
        if seen.number_of_nodes() == 0:
            raise ValueError("the walk visited no cell: nothing to cluster")
        unseen = grid_graph(walk.passable)
        unseen.remove_nodes_from(list(seen))
        clusters = [
            cluster
            for graph in (seen, unseen)
            if graph.number_of_nodes()
            for cluster in cls.cluster(graph, width=walk.width, seed=seed, **parameters)
        ]
        return cls(
            partition_cells(clusters, walk.passable, doorways), with_direction=with_direction
        )

    @classmethod
    def cluster(
        cls, graph: nx.Graph, *, width: int, seed: int, **parameters: Any
    ) -> list[set[int]]:
        """Clusters of the cells of ``graph`` (cell indices ``y * width + x``); a fitted
        compression implements it."""
        raise NotImplementedError(f"{cls.__name__} is not fitted: it takes a region table")

    def _keys_changed(self) -> None:
        super()._keys_changed()
        if self.with_direction:
            self.in_keys = [self.tensor_keys.position, keys.DIRECTION]

    @property
    def num_regions(self) -> int:
        return self._num_regions

    @property
    def cells_per_region(self) -> int:
        return self.largest_region * (DIRECTIONS if self.with_direction else 1)

    def compress(self, position: Tensor, *direction: Tensor) -> tuple[Tensor, Tensor]:
        x, y = position[..., 0].long(), position[..., 1].long()
        table, ranks = self.table.to(position.device), self.ranks.to(position.device)
        local_cell = ranks[y, x]
        if self.with_direction:
            local_cell = local_cell * DIRECTIONS + direction[0].long()
        return table[y, x].clamp(min=0), local_cell

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        position = observation_spec[self.tensor_keys.position]
        high = getattr(position.space, "high", None)
        if high is not None:
            reach = (int(high[..., 0].max()) + 1, int(high[..., 1].max()) + 1)
            if reach != (self.table.shape[1], self.table.shape[0]):
                raise ValueError(
                    f"the region table is {self.table.shape[1]} x {self.table.shape[0]} "
                    f"(width x height) but the env's grid is {reach[0]} x {reach[1]}"
                )
        return super().transform_observation_spec(observation_spec)
