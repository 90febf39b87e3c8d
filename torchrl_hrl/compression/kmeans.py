"""Regions found by k-means over the cells a warm-up walk visited."""

from __future__ import annotations

import math

import networkx as nx
import torch

from torchrl_hrl.compression.fitted import GridWalk, RegionTableCompression


class KMeansCompression(RegionTableCompression):
    """Regions of the cells nearest one of ``k`` k-means centres, each cut into its connected
    parts.

    :meth:`fit` clusters the distinct cells a walk visited by their position ``(x, y)``
    (scikit-learn's ``KMeans``, each cell once: a random walk stands on its start cells far
    more often than elsewhere, and weighting by visits would crowd the centres there); the
    passable cells it never visited are clustered apart into clusters of the same mean size.
    Centres know nothing of walls, so a cluster may reach across one; it is then cut into its
    parts (:func:`~torchrl_hrl.compression.fitted.partition_cells`), and the number of
    regions can exceed ``k``. The constructor takes a fitted table (a run's saved partition).

    Examples:
        >>> import torch
        >>> from torchrl_hrl.compression.kmeans import KMeansCompression
        >>> from torchrl_hrl.compression.fitted import GridWalk
        >>> passable = torch.ones(4, 8, dtype=torch.bool)
        >>> index = torch.arange(32).view(4, 8)  # a walk along the rows
        >>> moves = torch.stack((index[:, :-1].flatten(), index[:, 1:].flatten()), -1)
        >>> walk = GridWalk(passable, visits=torch.ones(4, 8, dtype=torch.long), moves=moves)
        >>> compression = KMeansCompression.fit(walk, k=2, seed=0)
        >>> compression.num_regions, compression.cells_per_region
        (2, 16)
    """

    @classmethod
    def fit(
        cls,
        walk: GridWalk,
        *,
        k: int,
        seed: int,
        doorways: torch.Tensor | None = None,
        with_direction: bool = False,
    ) -> KMeansCompression:
        """The compression of ``k`` k-means clusters of ``walk``'s visited cells (at most one
        per visited cell), seeded with ``seed``; ``doorways`` are regions of their own."""
        if not isinstance(k, int) or k < 1:
            raise ValueError(f"k must be a positive integer, got {k!r}")
        visited = int((walk.visits > 0).sum())
        return super().fit(
            walk,
            seed=seed,
            doorways=doorways,
            with_direction=with_direction,
            cluster_size=max(visited, 1) / k,
        )

    @classmethod
    def cluster(
        cls, graph: nx.Graph, *, width: int, seed: int, cluster_size: float
    ) -> list[set[int]]:
        """K-means of the positions of ``graph``'s cells, ``cluster_size`` cells a cluster on
        average."""
        from sklearn.cluster import KMeans  # scikit-learn costs a second to import

        cells = torch.tensor(sorted(graph))
        positions = torch.stack((cells % width, cells // width), dim=-1).double().numpy()
        k = min(math.ceil(len(cells) / cluster_size), len(cells))
        labels = KMeans(n_clusters=k, n_init=10, random_state=seed).fit_predict(positions)
        clusters: list[set[int]] = [set() for _ in range(k)]
        for cell, label in zip(cells.tolist(), labels.tolist()):
            clusters[label].add(cell)
        return [cluster for cluster in clusters if cluster]
