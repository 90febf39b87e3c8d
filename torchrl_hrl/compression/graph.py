"""Regions found as communities of the graph of moves a warm-up walk made."""

from __future__ import annotations

import math

import networkx as nx
import torch
from networkx.algorithms.community import louvain_communities

from torchrl_hrl.compression.fitted import GridWalk, RegionTableCompression

#: Louvain resolutions searched (log-spaced bisection) for the target region size: a higher
#: resolution makes more, smaller communities.
RESOLUTION_RANGE = (1e-3, 1e3)
RESOLUTION_STEPS = 24


class TransitionGraphCompression(RegionTableCompression):
    """Regions that are communities of the graph of observed moves (Louvain modularity).

    A community has many moves inside it and few to the rest, so its borders fall at the grid's
    bottlenecks: a doorway between two rooms is crossed by one or two edges, while cutting
    through a room's open floor costs a whole row of them. :meth:`fit` builds the graph of the
    moves of a walk (one node per visited cell), and picks Louvain's resolution (networkx's
    ``louvain_communities``, seeded) whose communities' mean size is nearest
    ``target_size`` cells; the passable cells it never visited are partitioned apart, as
    communities of their grid graph. Every region is cut into its connected parts
    (:func:`~torchrl_hrl.compression.fitted.partition_cells`). The constructor takes a fitted
    table (a run's saved partition).

    Examples:
        >>> import torch
        >>> from torchrl_hrl.compression.fitted import GridWalk
        >>> from torchrl_hrl.compression.graph import TransitionGraphCompression
        >>> passable = torch.ones(3, 7, dtype=torch.bool)
        >>> passable[:2, 3] = False  # two rooms joined by a gap in the bottom row
        >>> index = torch.arange(21).view(3, 7)
        >>> right = torch.stack((index[:, :-1].flatten(), index[:, 1:].flatten()), -1)
        >>> down = torch.stack((index[:-1].flatten(), index[1:].flatten()), -1)
        >>> moves = torch.cat((right, down))
        >>> open_moves = moves[passable.flatten()[moves].all(-1)]
        >>> walk = GridWalk(passable, visits=passable.long(), moves=open_moves)
        >>> compression = TransitionGraphCompression.fit(walk, target_size=9, seed=0)
        >>> compression.num_regions
        2
        >>> compression.compress(torch.tensor([[0, 0], [6, 0]]))[0]
        tensor([0, 1])
    """

    @classmethod
    def fit(
        cls,
        walk: GridWalk,
        *,
        target_size: int,
        seed: int,
        doorways: torch.Tensor | None = None,
        with_direction: bool = False,
    ) -> TransitionGraphCompression:
        """The compression of the Louvain communities of ``walk``'s moves nearest
        ``target_size`` cells each, seeded with ``seed`` (the cells it never visited:
        communities of their grid graph); ``doorways`` are regions of their own."""
        if not isinstance(target_size, int) or target_size < 1:
            raise ValueError(f"target_size must be a positive integer, got {target_size!r}")
        return super().fit(
            walk,
            seed=seed,
            doorways=doorways,
            with_direction=with_direction,
            target_size=target_size,
        )

    @classmethod
    def cluster(cls, graph: nx.Graph, *, width: int, seed: int, target_size: int) -> list[set[int]]:
        """Louvain communities of ``graph`` at the resolution (bisected in log scale) whose
        community count is nearest ``cells / target_size``."""
        wanted = max(graph.number_of_nodes() / target_size, 1.0)
        low, high = (math.log(r) for r in RESOLUTION_RANGE)
        best: list[set[int]] = [set(graph)]
        for _ in range(RESOLUTION_STEPS):
            middle = (low + high) / 2
            communities = louvain_communities(graph, resolution=math.exp(middle), seed=seed)
            if abs(len(communities) - wanted) < abs(len(best) - wanted):
                best = communities
            if len(communities) < wanted:
                low = middle
            else:
                high = middle
        return best
