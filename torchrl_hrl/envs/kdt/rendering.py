"""Pictures of one grid, computed only when asked for (never on the stepping path)."""

from __future__ import annotations

import numpy as np

from torchrl_hrl.envs.kdt.dynamics import KeyDoorTreasureDynamics
from torchrl_hrl.envs.kdt.maps import SYMBOLS as MAP_SYMBOLS
from torchrl_hrl.envs.kdt.maps import GridMap

#: ASCII symbols: wall, locked door, open door, key, goal, agent, floor.
SYMBOLS = {
    "wall": "#",
    "door": "D",
    "open_door": "/",
    "key": "K",
    "goal": "G",
    "agent": "A",
    "floor": ".",
}
COLOURS = {
    "wall": (100, 100, 100),
    "door": (200, 150, 30),
    "open_door": (120, 90, 20),
    "key": (240, 220, 40),
    "goal": (40, 200, 60),
    "agent": (220, 40, 40),
    "floor": (20, 20, 20),
}


def cell_kinds(dynamics: KeyDoorTreasureDynamics, index: int = 0) -> list[list[str]]:
    """Name of what occupies each cell of grid ``index``, as rows of ``COLOURS`` keys."""
    dyn = dynamics
    if not 0 <= index < dyn.num_grids:
        raise ValueError(f"index must be in [0, {dyn.num_grids}), got {index}")
    walls = dyn.wall_grid()[index].cpu().numpy()
    height, width = walls.shape
    kinds = [["wall" if walls[y, x] else "floor" for x in range(width)] for y in range(height)]
    kinds[int(dyn.goal_y[index])][int(dyn.goal_x[index])] = "goal"
    door_y, door_x = int(dyn.door_row[index]), int(dyn.wall_col[index])
    kinds[door_y][door_x] = "open_door" if bool(dyn.door_open[index]) else "door"
    if not bool(dyn.has_key[index]):
        kinds[int(dyn.key_y[index])][int(dyn.key_x[index])] = "key"
    kinds[int(dyn.y[index])][int(dyn.x[index])] = "agent"
    return kinds


def render_ascii(dynamics: KeyDoorTreasureDynamics, index: int = 0) -> str:
    """One line per grid row, symbols from ``SYMBOLS``."""
    return "\n".join("".join(SYMBOLS[k] for k in row) for row in cell_kinds(dynamics, index))


def render_rgb(dynamics: KeyDoorTreasureDynamics, index: int = 0, tile: int = 16) -> np.ndarray:
    """``uint8`` array ``[height * tile, width * tile, 3]`` of grid ``index``."""
    kinds = np.array(cell_kinds(dynamics, index))
    palette = {k: np.array(c, dtype=np.uint8) for k, c in COLOURS.items()}
    image = np.stack([np.stack([palette[k] for k in row]) for row in kinds])
    return image.repeat(tile, axis=0).repeat(tile, axis=1)


def layout_map(dynamics: KeyDoorTreasureDynamics, index: int = 0) -> GridMap:
    """Grid ``index``'s layout as a map (:mod:`~torchrl_hrl.envs.kdt.maps`): its walls, door,
    key, treasure and start cells, without the agent; a map file of it plays the same
    episodes."""
    if not 0 <= index < dynamics.num_grids:
        raise ValueError(f"index must be in [0, {dynamics.num_grids}), got {index}")
    codes = dynamics.layout_codes()[index].tolist()
    return GridMap(tuple("".join(MAP_SYMBOLS[code] for code in row) for row in codes))
