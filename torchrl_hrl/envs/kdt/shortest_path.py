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
    goal_x: torch.Tensor | None = None,
    goal_y: torch.Tensor | None = None,
) -> torch.Tensor:
    """Fewest actions start -> key -> door -> goal from every cell, for each layout.

    Args:
        walls: bool ``[n, size, size]`` (``[grid, y, x]``), the door cell not a wall.
        door_x, door_y, key_x, key_y: long ``[n]``; the cell west of the door is the only one
            from which it is opened.
        explicit: ``False`` for contact interaction (walking onto the key picks it up; the bump
            into the locked door opens it, one action, and the next enters the door cell);
            ``True`` for pickup/toggle actions (the key blocks; stand next to it to pick it up,
            one action; toggle from the cell west of the door, one action).
        goal_x, goal_y: long ``[n]``, the goal cell (east of the door column); ``None`` means
            the bottom-right interior cell ``(size - 2, size - 2)``.

    Returns:
        long ``[n, size, size]``; entries at walls or unreachable cells are meaningless.
    """
    n, size = walls.shape[0], walls.shape[-1]
    rows = torch.arange(n, device=walls.device)
    if goal_x is None or goal_y is None:
        goal_x = goal_y = torch.full((n,), size - 2, dtype=torch.long, device=walls.device)
    door_closed = walls.clone()
    door_closed[rows, door_y, door_x] = True
    # All searches of a layout run as one stacked batch: from the door with the door open, from
    # the cell west of the door with it closed, then from the key (contact) or from each of the
    # key's four neighbours with the key blocking (explicit).
    if explicit:
        key_blocks = door_closed.clone()
        key_blocks[rows, key_y, key_x] = True
        offsets = ((0, -1), (1, 0), (0, 1), (-1, 0))
        from_x = torch.stack([key_x + dx for dx, _ in offsets])
        from_y = torch.stack([key_y + dy for _, dy in offsets])
        passable = [~key_blocks] * len(offsets)
    else:
        from_x, from_y, passable = key_x.unsqueeze(0), key_y.unsqueeze(0), [~door_closed]
    dist = grid_distances(
        torch.cat([~walls, ~door_closed, *passable]),
        torch.cat([door_x, door_x - 1, from_x.flatten()]),
        torch.cat([door_y, door_y, from_y.flatten()]),
    ).view(2 + from_x.shape[0], n, size, size)
    from_door, from_pre_door, from_sources = dist[0], dist[1], dist[2:]
    # one action into the door cell, then the way to the goal through the open door
    to_goal = 1 + from_door[rows, goal_y, goal_x]
    if not explicit:
        key_to_open = from_pre_door[rows, key_y, key_x] + 1
        return from_sources[0] + (key_to_open + to_goal).view(n, 1, 1)
    # stand on a free neighbour of the key, pick up (1), walk to the cell west of the door, toggle
    free = ~key_blocks[rows, from_y, from_x]
    via = from_sources + (1 + from_pre_door[rows, from_y, from_x]).view(4, n, 1, 1)
    best = via.masked_fill(~free.view(4, n, 1, 1), UNREACHABLE).amin(dim=0)
    return best + (1 + to_goal).view(n, 1, 1)
