"""A small registry for the worker tests: four regions and the navigation options asked for."""

from __future__ import annotations

import torch

from torchrl_hrl.options import OptionRegistry


def registry_with(starts, targets) -> OptionRegistry:
    """Exploration options 0..3 (one per region), then navigation ``starts -> targets`` from id 4
    (in (start, target) order: pass them sorted to get ids 4, 5, ... in that order)."""
    registry = OptionRegistry(num_regions=4, capacity=16)
    registry.register_navigation(torch.tensor(starts), torch.tensor(targets))
    return registry
