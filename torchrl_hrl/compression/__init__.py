"""State compressions: a transform from an observation to ``(region, local_cell)``. Tiles and
their connected parts, fitted regions (k-means, transition-graph communities), or any callable.
Imports no env family: a compression reads the walls from a ``passable`` mask it is given.

The fitted ones (:class:`GridWalk`, :class:`RegionTableCompression`,
:class:`KMeansCompression`, :class:`TransitionGraphCompression`) are imported on first use:
they need networkx, which costs half a second to import.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from torchrl_hrl.compression.base import CallableCompression, RegionCompression, StateCompression
from torchrl_hrl.compression.connected import ConnectedRegionCompression

if TYPE_CHECKING:
    from torchrl_hrl.compression.fitted import GridWalk, RegionTableCompression
    from torchrl_hrl.compression.graph import TransitionGraphCompression
    from torchrl_hrl.compression.kmeans import KMeansCompression

# name -> defining module, imported on first access (PEP 562)
_LAZY = {
    "GridWalk": "torchrl_hrl.compression.fitted",
    "RegionTableCompression": "torchrl_hrl.compression.fitted",
    "TransitionGraphCompression": "torchrl_hrl.compression.graph",
    "KMeansCompression": "torchrl_hrl.compression.kmeans",
}

__all__ = [
    "CallableCompression",
    "ConnectedRegionCompression",
    "GridWalk",
    "KMeansCompression",
    "RegionCompression",
    "RegionTableCompression",
    "StateCompression",
    "TransitionGraphCompression",
]


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module 'torchrl_hrl.compression' has no attribute {name!r}")
    value = getattr(importlib.import_module(_LAZY[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
