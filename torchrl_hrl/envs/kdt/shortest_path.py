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
        long ``[n, H, W]``; ``UNREACHABLE`` where no path exists (:func:`distances_from`).
    """
    n = passable.shape[0]
    sources = torch.zeros_like(passable)
    sources[torch.arange(n, device=passable.device), source_y, source_x] = True
    return distances_from(passable, sources)


def distances_from(passable: torch.Tensor, sources: torch.Tensor) -> torch.Tensor:
    """Breadth-first distances, in 4-connected moves, from the nearest of each grid's
    ``sources`` (bool ``[n, H, W]``, like ``passable``; a source is at 0 even on a blocked cell).

    Returns long ``[n, H, W]``; ``UNREACHABLE`` where no path exists. All grids advance
    together, one wavefront per iteration, until no distance changes.
    """
    n, height, width = passable.shape
    dist = torch.full((n, height, width), UNREACHABLE, dtype=torch.long, device=passable.device)
    dist = dist.masked_fill(sources, 0)
    blocked = ~passable
    for _ in range(height * width):
        padded = torch.nn.functional.pad(dist, (1, 1, 1, 1), value=UNREACHABLE)
        neighbour = torch.minimum(
            torch.minimum(padded[:, :-2, 1:-1], padded[:, 2:, 1:-1]),
            torch.minimum(padded[:, 1:-1, :-2], padded[:, 1:-1, 2:]),
        )
        new = torch.minimum(dist, neighbour + 1).masked_fill(blocked, UNREACHABLE)
        new = new.masked_fill(sources, 0)
        if torch.equal(new, dist):
            break
        dist = new
    return dist


NEIGHBOURS = ((0, -1), (1, 0), (0, 1), (-1, 0))


def neighbour_cells(cells: torch.Tensor, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Bool like ``cells`` (``[n, H, W]``): the 4-adjacent cells of ``(x[i], y[i])`` in grid
    ``i`` that ``cells`` marks."""
    n, height, width = cells.shape
    ys = torch.arange(height, device=cells.device).view(1, -1, 1)
    xs = torch.arange(width, device=cells.device).view(1, 1, -1)
    dx, dy = (xs - x.view(-1, 1, 1)).abs(), (ys - y.view(-1, 1, 1)).abs()
    return cells & (dx + dy == 1)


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
        walls: bool ``[n, H, W]`` (``[grid, y, x]``), the door cell not a wall.
        door_x, door_y, key_x, key_y: long ``[n]``; the door is opened from a 4-adjacent cell
            on the key's side (one the key reaches with the door locked: the cell west of a
            drawn layout's door).
        explicit: ``False`` for contact interaction (walking onto the key picks it up; the bump
            into the locked door opens it, one action, and the next enters the door cell);
            ``True`` for pickup/toggle actions (the key blocks; stand next to it to pick it up,
            one action; toggle from a cell next to the door, one action).
        goal_x, goal_y: long ``[n]``, the goal cell (behind the door); ``None`` means
            the bottom-right interior cell ``(W - 2, H - 2)``.

    Returns:
        long ``[n, H, W]``; entries at walls or unreachable cells are meaningless (at least
        ``UNREACHABLE``).
    """
    n, height, width = walls.shape
    rows = torch.arange(n, device=walls.device)
    if goal_x is None or goal_y is None:
        goal_x = torch.full((n,), width - 2, dtype=torch.long, device=walls.device)
        goal_y = torch.full((n,), height - 2, dtype=torch.long, device=walls.device)
    door_closed = walls.clone()
    door_closed[rows, door_y, door_x] = True
    # One stacked batch of searches per layout: from the door with the door open, from the key
    # with it closed, and (explicit) from each of the key's four neighbours with the key
    # blocking; then one from the cells the door is opened from.
    if explicit:
        key_blocks = door_closed.clone()
        key_blocks[rows, key_y, key_x] = True
        from_x = torch.stack([key_x + dx for dx, _ in NEIGHBOURS])
        from_y = torch.stack([key_y + dy for _, dy in NEIGHBOURS])
        passable = [~key_blocks] * len(NEIGHBOURS)
    else:
        from_x, from_y, passable = key_x[:0].view(0, n), key_y[:0].view(0, n), []
    dist = grid_distances(
        torch.cat([~walls, ~door_closed, *passable]),
        torch.cat([door_x, key_x, from_x.flatten()]),
        torch.cat([door_y, key_y, from_y.flatten()]),
    ).view(2 + from_x.shape[0], n, height, width)
    from_door, from_key, from_sources = dist[0], dist[1], dist[2:]
    approach = neighbour_cells(~door_closed & (from_key < UNREACHABLE), door_x, door_y)
    from_approach = distances_from(~door_closed, approach)
    # one action into the door cell, then the way to the goal through the open door
    to_goal = 1 + from_door[rows, goal_y, goal_x]
    if not explicit:
        key_to_open = from_approach[rows, key_y, key_x] + 1
        return from_key + (key_to_open + to_goal).view(n, 1, 1)
    # stand on a free neighbour of the key, pick up (1), walk next to the door, toggle (1)
    free = ~key_blocks[rows, from_y, from_x]
    via = from_sources + (1 + from_approach[rows, from_y, from_x]).view(4, n, 1, 1)
    best = via.masked_fill(~free.view(4, n, 1, 1), UNREACHABLE).amin(dim=0)
    return best + (1 + to_goal).view(n, 1, 1)
