"""Shortest paths on batches of grids, the yardstick that steps per episode are measured against."""

from __future__ import annotations

import torch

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
    rows = torch.arange(n, device=passable.device)
    dist = torch.full((n, height, width), UNREACHABLE, dtype=torch.long, device=passable.device)
    dist[rows, source_y, source_x] = 0
    blocked = ~passable
    for _ in range(height * width):
        padded = torch.nn.functional.pad(dist, (1, 1, 1, 1), value=UNREACHABLE)
        neighbour = torch.minimum(
            torch.minimum(padded[:, :-2, 1:-1], padded[:, 2:, 1:-1]),
            torch.minimum(padded[:, 1:-1, :-2], padded[:, 1:-1, 2:]),
        )
        new = torch.minimum(dist, neighbour + 1).masked_fill(blocked, UNREACHABLE)
        new[rows, source_y, source_x] = 0
        if torch.equal(new, dist):
            break
        dist = new
    return dist


def start_cost_map(
    walls: torch.Tensor,
    door_x: torch.Tensor,
    door_y: torch.Tensor,
    key_x: torch.Tensor,
    key_y: torch.Tensor,
    explicit: bool,
) -> torch.Tensor:
    """Fewest actions start -> key -> door -> goal from every cell, for each layout.

    Args:
        walls: bool ``[n, size, size]`` (``[grid, y, x]``), the door cell not a wall.
        door_x, door_y, key_x, key_y: long ``[n]``; the cell west of the door is the only one
            from which it is opened, the goal is ``(size - 2, size - 2)``.
        explicit: ``False`` for contact interaction (walking onto the key picks it up; the bump
            into the locked door opens it, one action, and the next enters the door cell);
            ``True`` for pickup/toggle actions (the key blocks; stand next to it to pick it up,
            one action; toggle from the cell west of the door, one action).

    Returns:
        long ``[n, size, size]``; entries at walls or unreachable cells are meaningless.
    """
    n, size = walls.shape[0], walls.shape[-1]
    rows = torch.arange(n, device=walls.device)
    goal = size - 2
    door_closed = walls.clone()
    door_closed[rows, door_y, door_x] = True
    # one action into the door cell, then the way to the goal through the open door
    to_goal = 1 + grid_distances(~walls, door_x, door_y)[rows, goal, goal]
    from_pre_door = grid_distances(~door_closed, door_x - 1, door_y)
    if not explicit:
        from_key = grid_distances(~door_closed, key_x, key_y)
        key_to_open = from_pre_door[rows, key_y, key_x] + 1
        return from_key + (key_to_open + to_goal).view(n, 1, 1)
    key_blocks = door_closed.clone()
    key_blocks[rows, key_y, key_x] = True
    best = torch.full_like(from_pre_door, UNREACHABLE)
    for dx, dy in ((0, -1), (1, 0), (0, 1), (-1, 0)):  # the key's four neighbours
        nx, ny = key_x + dx, key_y + dy
        free = ~key_blocks[rows, ny, nx]
        from_neighbour = grid_distances(~key_blocks, nx, ny)
        via = from_neighbour + (1 + from_pre_door[rows, ny, nx]).view(n, 1, 1)
        best = torch.where(free.view(n, 1, 1), torch.minimum(best, via), best)
    return best + (1 + to_goal).view(n, 1, 1)
