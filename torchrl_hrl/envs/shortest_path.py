"""Shortest paths on batches of grids, the yardstick that steps per episode are measured against."""

from __future__ import annotations

import torch

from torchrl_hrl.envs.dynamics import KeyDoorTreasureDynamics

UNREACHABLE = torch.iinfo(torch.long).max // 4


def grid_distances(
    passable: torch.Tensor, source_x: torch.Tensor, source_y: torch.Tensor
) -> torch.Tensor:
    """Breadth-first distances, in 4-connected moves, from one source cell per grid.

    Args:
        passable: bool ``[n, H, W]``, indexed ``[grid, y, x]``.
        source_x, source_y: long ``[n]``.

    Returns:
        long ``[n, H, W]``; ``UNREACHABLE`` where no path exists. All grids advance together, one
        wavefront per iteration, until no distance changes.
    """
    n, height, width = passable.shape
    dist = torch.full((n, height, width), UNREACHABLE, dtype=torch.long, device=passable.device)
    dist[torch.arange(n, device=passable.device), source_y, source_x] = 0
    blocked = ~passable
    for _ in range(height * width):
        padded = torch.nn.functional.pad(dist, (1, 1, 1, 1), value=UNREACHABLE)
        neighbour = torch.minimum(
            torch.minimum(padded[:, :-2, 1:-1], padded[:, 2:, 1:-1]),
            torch.minimum(padded[:, 1:-1, :-2], padded[:, 1:-1, 2:]),
        )
        new = torch.minimum(dist, neighbour + 1).masked_fill(blocked, UNREACHABLE)
        new[torch.arange(n, device=passable.device), source_y, source_x] = 0
        if torch.equal(new, dist):
            break
        dist = new
    return dist


def optimal_steps(dynamics: KeyDoorTreasureDynamics) -> torch.Tensor:
    """Fewest actions start -> key -> door -> goal for each grid's layout and current start.

    Computed for the episode's start cell, i.e. meant to be called right after a reset. In the
    contact mode opening the door costs one action (the bump) and the next one enters the door
    cell; in the explicit mode the agent stands next to the key to pick it up (one action) and
    next to the door to toggle it (one action).
    """
    dyn = dynamics
    n = dyn.num_grids
    rows = torch.arange(n, device=dyn.device)
    walls = dyn.wall_grid()
    door_closed = walls.clone()
    door_closed[rows, dyn.door_row, dyn.wall_col] = True
    before_door_x = dyn.wall_col - 1
    after_door = grid_distances(~walls, dyn.wall_col, dyn.door_row)
    goal = dyn.config.size - 2
    # one action to step into the door cell, then the way to the goal through the open door
    to_goal = 1 + after_door[rows, goal, goal]
    from_pre_door = grid_distances(~door_closed, before_door_x, dyn.door_row)
    if dyn.config.interaction == "contact":
        from_start = grid_distances(~door_closed, dyn.start_x, dyn.start_y)
        to_key = from_start[rows, dyn.key_y, dyn.key_x]
        key_to_open = from_pre_door[rows, dyn.key_y, dyn.key_x] + 1
        return to_key + key_to_open + to_goal
    key_blocks = door_closed.clone()
    key_blocks[rows, dyn.key_y, dyn.key_x] = True
    from_start = grid_distances(~key_blocks, dyn.start_x, dyn.start_y)
    # stand on a neighbour of the key, pick up, walk to the cell before the door, toggle
    via = (from_start + from_pre_door).masked_fill(~_neighbours(dyn), UNREACHABLE)
    return via.flatten(1).min(dim=1).values + 2 + to_goal


def _neighbours(dyn: KeyDoorTreasureDynamics) -> torch.Tensor:
    """Bool ``[n, size, size]``: cells 4-adjacent to each grid's key."""
    coords = torch.arange(dyn.config.size, device=dyn.device)
    ys, xs = coords.view(1, -1, 1), coords.view(1, 1, -1)
    manhattan = (xs - dyn.key_x.view(-1, 1, 1)).abs() + (ys - dyn.key_y.view(-1, 1, 1)).abs()
    return manhattan == 1
