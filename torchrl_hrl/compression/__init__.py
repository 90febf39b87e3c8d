"""State compressions: a transform from an observation to ``(region, local_cell)``. Tiles and
their connected parts, fitted regions (k-means, transition-graph communities), or any callable.
Imports no env family: a compression reads the walls from a ``passable`` mask it is given."""

from torchrl_hrl.compression.base import CallableCompression, RegionCompression, StateCompression
from torchrl_hrl.compression.connected import ConnectedRegionCompression, block_parts
from torchrl_hrl.compression.fitted import GridWalk, RegionTableCompression
from torchrl_hrl.compression.graph import TransitionGraphCompression
from torchrl_hrl.compression.kmeans import KMeansCompression

__all__ = [
    "CallableCompression",
    "ConnectedRegionCompression",
    "GridWalk",
    "KMeansCompression",
    "RegionCompression",
    "RegionTableCompression",
    "StateCompression",
    "TransitionGraphCompression",
    "block_parts",
]
