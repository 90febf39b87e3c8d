"""The rules of Key-Door-Treasure as tensor code: one implementation for the batched and gym envs.

A :class:`KeyDoorTreasureDynamics` holds the state of ``num_grids`` grids as flat tensors and
advances all of them with elementwise tensor operations. The layout is drawn (an outer ring and
one inner wall column with a door, from the world's seed) or typed in as a map
(:mod:`~torchrl_hrl.envs.kdt.maps`); either way it is held as tensors per grid: the walls, the
door, key and goal cells, and the cells an episode may start in.
:meth:`KeyDoorTreasureDynamics.step` is the raw transition function; the env front ends call
:meth:`KeyDoorTreasureDynamics.check_step` first, which refuses actions that are not integers in
``[0, num_actions)`` and grids whose episode finished and was not reset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from torchrl_hrl.envs.kdt.codes import Action, Cell, TaskEvent
from torchrl_hrl.envs.kdt.maps import GridMap
from torchrl_hrl.envs.kdt.shortest_path import (
    UNREACHABLE,
    distances_from,
    grid_distances,
    neighbour_cells,
    start_cost_map,
)

#: Cell offsets of the moves, indexed by :class:`~torchrl_hrl.envs.kdt.codes.Action`.
MOVE_DX = (0, 1, 0, -1)
MOVE_DY = (-1, 0, 1, 0)
NUM_MOVES = len(MOVE_DX)

INTERACTIONS = ("contact", "explicit")
LAYOUTS = ("per_run", "per_episode")

#: Values shown in an error message before the rest is elided.
SHOWN_VALUES = 8


def preview(values: list) -> str:
    """``values`` as a list literal, cut after :data:`SHOWN_VALUES` entries."""
    if len(values) <= SHOWN_VALUES:
        return str(values)
    return f"{str(values[:SHOWN_VALUES])[:-1]}, ... ({len(values)} in all)]"


#: Integer dtypes that ``torch.aminmax`` does not take on CPU; checked as int64.
WIDE_UNSIGNED = frozenset(
    getattr(torch, name) for name in ("uint16", "uint32", "uint64") if hasattr(torch, name)
)


def is_integer_dtype(dtype: torch.dtype) -> bool:
    """Integer tensors of any width and signedness; bool, floating and complex are not."""
    return not (dtype.is_floating_point or dtype.is_complex or dtype == torch.bool)


def task_seed(seed: int, task: int) -> int:
    """Seed of task ``task``'s generator in the world of ``seed``: one ``uint64``.

    It is the first word of ``numpy.random.SeedSequence(seed % 2**64, spawn_key=(task,))``, the
    ``task``-th child of ``SeedSequence(seed).spawn(...)``: NumPy keeps that algorithm fixed, so
    task ``K`` of a seed is the same on every machine, and distinct ``(seed, task)`` pairs give
    unrelated streams.
    """
    sequence = np.random.SeedSequence(int(seed) % 2**64, spawn_key=(int(task),))
    return int(sequence.generate_state(1, np.uint64)[0])


#: Draws a world takes from the stream when it is built (the four a drawn layout once took from
#: the one generator: wall column, door row, key, start), so that ``world=s, seed=s`` replays it.
WORLD_DRAWS = 4


def layout_digest(codes: torch.Tensor) -> torch.Tensor:
    """Long ``[n]``, in ``[0, 2**62)``: a digest of each layout of ``codes`` (long
    ``[n, height, width]``, :class:`~torchrl_hrl.envs.kdt.codes.Cell` values): the sum of
    the codes weighted by fixed pseudo-random weights of the grid's shape. Equal layouts have
    equal digests on every machine; two different ones collide with odds about ``2**-40``."""
    n, height, width = codes.shape
    shape_seed = height * 1_000_003 + width
    weights = torch.randint(
        1, 2**40, (height * width,), generator=torch.Generator().manual_seed(shape_seed)
    )
    return (codes.reshape(n, -1).cpu() * weights).sum(-1) % 2**62


def check_map_play(grid_map: GridMap, *, explicit: bool) -> None:
    """``ValueError`` naming ``grid_map``'s source unless it can be played: from every start
    the key, then the door, then the treasure are reached in turn, and the treasure is not
    reached from a start with the door locked."""
    codes = grid_map.codes().unsqueeze(0)
    walls = codes == Cell.WALL
    (door_x, door_y), (key_x, key_y), (goal_x, goal_y) = (
        torch.tensor([[v] for v in grid_map.cells(cell)[0]])
        for cell in (Cell.DOOR, Cell.KEY, Cell.GOAL)
    )
    starts = codes == Cell.START
    locked = walls | (codes == Cell.DOOR)
    to_goal_locked = grid_distances(~locked, goal_x, goal_y)
    from_key = grid_distances(~locked, key_x, key_y)

    def first_start(bad: torch.Tensor) -> str:
        y, x = (int(v) for v in bad[0].nonzero()[0])
        return f"row {y}, col {x}"

    unlocked_goal = starts & (to_goal_locked < UNREACHABLE)
    if unlocked_goal.any():
        grid_map.refuse(
            f"the treasure is reached from the start at {first_start(unlocked_goal)} without the "
            "door; the door must stand between the starts and the treasure"
        )
    if (starts & (from_key >= UNREACHABLE)).any():
        grid_map.refuse(
            f"the key cannot be reached from the start at "
            f"{first_start(starts & (from_key >= UNREACHABLE))} with the door locked"
        )
    approach = neighbour_cells(~locked & (from_key < UNREACHABLE), door_x, door_y)
    if not approach.any():
        grid_map.refuse("the door has no floor next to it on the key's side")
    if distances_from(~walls, approach)[0, goal_y, goal_x] >= UNREACHABLE:
        grid_map.refuse("the treasure cannot be reached through the door")
    cost = start_cost_map(walls, door_x, door_y, key_x, key_y, explicit, goal_x, goal_y)
    if (starts & (cost >= UNREACHABLE)).any():
        grid_map.refuse(
            f"the start at {first_start(starts & (cost >= UNREACHABLE))} cannot solve the task "
            f"with interaction={'explicit' if explicit else 'contact'!r} (the key blocks its cell)"
        )


@dataclass(frozen=True)
class KeyDoorTreasureConfig:
    """Static parameters of the gridworld; validated on construction.

    Args:
        size: side of the square grid, outer wall included (MiniGrid convention); at least 5.
            Not read with a ``map``, whose width and height are the grid's.
        slip: probability that the executed action is drawn uniformly from the action set.
        max_steps: episode length after which the episode is truncated.
        interaction: ``"contact"`` (key picked up by walking onto it, door opened by walking
            into it with the key) or ``"explicit"`` (key and door block; pickup/toggle actions).
        layout: ``"per_run"`` (layouts drawn when seeded) or ``"per_episode"`` (new at each reset).
        share_layout: all grids of the batch share one layout, the world's (the thesis's
            protocol, and the default); ``False`` gives every grid a layout of its own, drawn
            from the world's generator for all grids at once. With ``layout="per_episode"`` the
            grids reset together share the newly drawn layout.
        fixed_start: the start cell is drawn with the layout instead of at every reset.
        bump_penalty: reward subtracted when a move is blocked (0 disables it).
        task: ``None`` (one layout per seed, the goal in the bottom-right interior cell) or
            ``K >= 0``: task ``K`` of the seed's world (see :class:`KeyDoorTreasureDynamics`);
            needs ``layout="per_run"``.
        keep_door: every task keeps task 0's door row, so only key and goal move (and the walls
            stay identical); needs a ``task``.
        map: a :class:`~torchrl_hrl.envs.kdt.maps.GridMap`, the one layout of every grid in
            place of a drawn one (any rectangle; ``layout="per_run"``, no ``task``, no
            ``fixed_start``: its ``S`` cells are the starts). Refused, in one line naming the
            map, unless every start reaches the key, the key's side reaches the door, the door
            leads to the treasure and the treasure cannot be reached without it.
    """

    size: int = 8
    slip: float = 0.2
    max_steps: int = 300
    interaction: str = "contact"
    layout: str = "per_run"
    share_layout: bool = True
    fixed_start: bool = False
    bump_penalty: float = 0.0
    task: int | None = None
    keep_door: bool = False
    map: GridMap | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.size, int) or self.size < 5:
            raise ValueError(f"size must be an integer >= 5, got {self.size!r}")
        if not isinstance(self.slip, (int, float)) or not 0.0 <= self.slip <= 1.0:
            raise ValueError(f"slip must be in [0, 1], got {self.slip!r}")
        if not isinstance(self.max_steps, int) or self.max_steps < 1:
            raise ValueError(f"max_steps must be an integer >= 1, got {self.max_steps!r}")
        if self.interaction not in INTERACTIONS:
            raise ValueError(f"interaction must be one of {INTERACTIONS}, got {self.interaction!r}")
        if self.layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {LAYOUTS}, got {self.layout!r}")
        if not isinstance(self.bump_penalty, (int, float)) or self.bump_penalty < 0:
            raise ValueError(f"bump_penalty must be >= 0, got {self.bump_penalty!r}")
        task = self.task
        if task is not None and (not isinstance(task, int) or isinstance(task, bool) or task < 0):
            raise ValueError(f"task must be None or an integer >= 0, got {task!r}")
        if task is not None and self.layout != "per_run":
            raise ValueError(
                f"task={task!r} needs layout='per_run' (a task's layout is drawn once per seed), "
                f"got layout={self.layout!r}"
            )
        if not isinstance(self.keep_door, bool):
            raise ValueError(f"keep_door must be a bool, got {self.keep_door!r}")
        if self.keep_door and task is None:
            raise ValueError("keep_door=True needs a task (task=None draws one layout per seed)")
        if self.map is not None:
            self._check_map()

    def _check_map(self) -> None:
        """The settings a map takes, and a map one can play (see ``map``)."""
        grid_map = self.map
        if not isinstance(grid_map, GridMap):
            raise ValueError(f"map must be a GridMap, got {type(grid_map).__name__}")
        for name, value, allowed in (
            ("task", self.task, None),
            ("layout", self.layout, "per_run"),
            ("fixed_start", self.fixed_start, False),
        ):
            if value != allowed:
                raise ValueError(
                    f"{grid_map.source}: a map is one layout with its own 'S' starts; it takes "
                    f"{name}={allowed!r}, got {value!r} (a sequence of maps is a task sequence)"
                )
        check_map_play(grid_map, explicit=self.interaction == "explicit")

    @property
    def width(self) -> int:
        """Columns of the grid, outer wall included: the map's, else ``size``."""
        return self.size if self.map is None else self.map.width

    @property
    def height(self) -> int:
        """Rows of the grid, outer wall included: the map's, else ``size``."""
        return self.size if self.map is None else self.map.height

    @property
    def num_actions(self) -> int:
        return len(Action) if self.interaction == "explicit" else NUM_MOVES

    @property
    def action_range(self) -> str:
        """The valid actions, as error messages name them: ``"[0, 4) (interaction='contact')"``."""
        return f"[0, {self.num_actions}) (interaction={self.interaction!r})"


class KeyDoorTreasureDynamics:
    """State and transition function of ``num_grids`` Key-Door-Treasure grids.

    Layout per grid: ``wall_col`` (inner wall column, in ``[2, size - 3]``), ``door_row`` (in
    ``[1, size - 3]``, as MiniGrid's DoorKey draws it), ``key_x, key_y`` and the start cell, all
    in the left room, and the goal ``goal_x, goal_y``: the bottom-right interior cell
    ``(size - 2, size - 2)`` with ``task=None``, a right-room cell drawn for the task otherwise.
    ``start_x, start_y`` always hold the current episode's start cell; ``step_count`` (the env's
    ``elapsed_steps`` observation; the attribute keeps its name, which checkpoints store) counts
    the steps of the current episode. :attr:`finished` tells which grids ended their episode
    (goal reached or ``max_steps`` steps) and were not reset since; :meth:`check_step` refuses
    to step them, and bad actions.

    **World and stream.** Two sources of randomness, apart:

    - the *world*, an int: the layout (walls, door, key, goal, and the start cell with
      ``fixed_start``) under ``layout="per_run"``, drawn once, at construction, from CPU
      generators seeded with it, so it is the same on every device; :attr:`world_id` is a
      digest of each grid's layout (:func:`layout_digest`);
    - the *stream*, :attr:`generator` (on the device): slips, the start cell of every episode,
      and under ``layout="per_episode"`` the layouts themselves. :meth:`seed_stream` reseeds it
      and nothing else; :meth:`restart` starts over as newly built dynamics.

    Building the world advances the stream by :data:`WORLD_DRAWS` draws, those that one generator
    drawing both once spent on the layout, so ``world=s, seed=s`` makes the draws of that
    one-seed env. Draws are batched (with ``share_layout=False`` grid 0 of four grids does not
    get the layout of a lone grid), and every draw comes in a fixed order, so the same world,
    seed and number of grids give the same layouts and trajectories.

    With ``config.task = K`` the layout is task ``K`` of the world ``w``: ``wall_col`` is the
    first draw of a CPU ``torch.Generator`` seeded with ``w`` (the wall columns ``task=None``
    draws for ``w``); ``door_row`` (in ``[1, size - 2]``, any interior row of the wall column),
    the key cell (left room), the goal cell (right room, ``x > wall_col``) and, with
    ``fixed_start``, the start cell are drawn in that order from a CPU generator seeded with
    :func:`task_seed` ``(w, K)``; with ``keep_door`` the door row is task 0's. Tasks of one world
    see the same stream of starts and slips for the same seed.
    """

    def __init__(
        self,
        config: KeyDoorTreasureConfig,
        num_grids: int,
        device: torch.device | str | None = None,
        *,
        world: int = 0,
        seed: int | None = None,
    ) -> None:
        if num_grids < 1:
            raise ValueError(f"num_grids must be >= 1, got {num_grids}")
        if isinstance(world, bool) or not isinstance(world, int):
            raise ValueError(f"world must be an integer, got {world!r}")
        self.config = config
        self.num_grids = num_grids
        self.device = torch.device(device) if device is not None else torch.device("cpu")
        #: The world's seed (see the class docstring); fixed for the dynamics' life.
        self.world = world
        self.generator = torch.Generator(device=self.device)
        n, dev = num_grids, self.device

        def zeros(dtype: torch.dtype = torch.long) -> torch.Tensor:
            return torch.zeros(n, dtype=dtype, device=dev)

        height, width = config.height, config.width
        self.wall_col, self.door_row = zeros(), zeros()
        self.key_x, self.key_y = zeros(), zeros()
        self.goal_x, self.goal_y = zeros() + width - 2, zeros() + height - 2
        self.start_x, self.start_y = zeros(), zeros()
        self.x, self.y = zeros(), zeros()
        self.has_key, self.door_open = zeros(torch.bool), zeros(torch.bool)
        self.step_count = zeros()
        self.event = zeros()
        #: Long ``[n]``: each grid's :func:`layout_digest` under ``per_run``, 0 under
        #: ``per_episode`` (no layout is the run's); the env's ``world`` observation.
        self.world_id = zeros()
        #: Bool ``[n]``: the grid's episode ended (terminated or truncated) and it was not reset
        #: since; set by :meth:`step`, cleared by :meth:`reset`, recomputed by
        #: :meth:`load_state_dict` (from :meth:`finished_in_state`, so checkpoints need no entry).
        self.finished = zeros(torch.bool)
        self.start_cost = torch.zeros(n, height, width, dtype=torch.long, device=dev)
        #: Bool ``[n, H, W]`` (``[grid, y, x]``): the walls (the door cell is not one).
        self.walls = torch.zeros(n, height, width, dtype=torch.bool, device=dev)
        #: Long ``[n, H * W]``: each grid's start cells (``y * W + x``), row-major, then padding;
        #: ``start_count`` of them are cells. Derived from the layout, like ``walls``.
        self.start_cells = torch.zeros(n, height * width, dtype=torch.long, device=dev)
        self.start_count = zeros()
        self._rows = torch.arange(n, device=dev)
        self._dx = torch.tensor(MOVE_DX + (0, 0), device=dev)
        self._dy = torch.tensor(MOVE_DY + (0, 0), device=dev)
        self.restart(seed)

    # ----------------------------------------------------------------------------- randomness
    def seed_stream(self, seed: int | None) -> None:
        """Reseed the stream (slips, starts; layouts under ``per_episode``) with ``seed``, or
        from the OS when ``None``, from its next draw on; the world and the running episodes
        are left as they are (TorchRL's ``set_seed``: the next reset draws its start from the
        new stream)."""
        if seed is None:
            self.generator.seed()
        else:
            self.generator.manual_seed(int(seed))

    def restart(self, seed: int | None) -> None:
        """Start over as dynamics of this world newly built with stream ``seed``: the stream
        seeded, the layouts drawn (the world's, which then advances the stream by
        :data:`WORLD_DRAWS` draws; under ``per_episode`` the stream's), every grid reset
        (gymnasium's ``reset(seed=...)``)."""
        self.seed_stream(seed)
        everything = torch.ones(self.num_grids, dtype=torch.bool, device=self.device)
        self.draw_layouts(everything)
        if self.config.layout == "per_run":
            for _ in range(WORLD_DRAWS):
                torch.rand(self._layout_count, generator=self.generator, device=self.device)
        self.reset(everything)

    @property
    def _layout_count(self) -> int:
        """How many layouts one draw makes: one shared by every grid, or one per grid."""
        return 1 if self.config.share_layout else self.num_grids

    def _uniform_index(
        self, count: torch.Tensor, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """One uniform integer in ``[0, count)`` per entry of ``count``.

        From ``generator`` (on the device of ``count``) if given, else from :attr:`generator`.
        """
        if generator is None:
            generator, device = self.generator, self.device
        else:
            device = count.device
        u = torch.rand(count.shape, generator=generator, device=device)
        return torch.minimum((u * count).long(), count - 1)

    def _left_room_cell(self, wall_col: torch.Tensor, index: torch.Tensor):
        """Cell number ``index`` (row-major) of the left room ``x in [1, wall_col)``."""
        width = wall_col - 1
        return 1 + index % width, 1 + index // width

    def draw_layouts(self, mask: torch.Tensor) -> None:
        """Draw wall column, door row, key cell, goal (and fixed start) for the grids in ``mask``:
        from the world under ``per_run`` (with ``config.task``, the task's layout of the world;
        see the class), from the stream under ``per_episode``."""
        if self.config.map is not None:
            self._write_map(mask)
            return
        if self.config.task is not None:
            self._draw_task_layouts(mask)
            return
        size = self.config.size
        per_run = self.config.layout == "per_run"
        world = torch.Generator().manual_seed(self.world) if per_run else None
        device = "cpu" if per_run else self.device
        ones = torch.ones(self._layout_count, dtype=torch.long, device=device)
        wall_col = 2 + self._uniform_index(ones * (size - 4), world)
        door_row = 1 + self._uniform_index(ones * (size - 3), world)
        room = (wall_col - 1) * (size - 2)
        key_index = self._uniform_index(room, world)
        start_index = self._start_index(room, key_index, world)
        key_x, key_y = self._left_room_cell(wall_col, key_index)
        start_x, start_y = self._left_room_cell(wall_col, start_index)
        self._write_layout(
            mask,
            wall_col=wall_col,
            door_row=door_row,
            key_x=key_x,
            key_y=key_y,
            goal_x=ones * (size - 2),
            goal_y=ones * (size - 2),
            start_x=start_x,
            start_y=start_y,
        )

    def _draw_task_layouts(self, mask: torch.Tensor) -> None:
        """Task ``config.task`` of the world (see the class docstring)."""
        cfg = self.config
        size = cfg.size
        ones = torch.ones(self._layout_count, dtype=torch.long)  # the layout draws run on CPU
        world = torch.Generator().manual_seed(self.world)
        wall_col = 2 + self._uniform_index(ones * (size - 4), world)

        def task_generator(task: int) -> torch.Generator:
            return torch.Generator().manual_seed(task_seed(self.world, task))

        tasks = task_generator(cfg.task)
        door_row = 1 + self._uniform_index(ones * (size - 2), tasks)
        if cfg.keep_door:  # task 0's door: the first draw of its stream
            door_row = 1 + self._uniform_index(ones * (size - 2), task_generator(0))
        room = (wall_col - 1) * (size - 2)
        key_index = self._uniform_index(room, tasks)
        right_width = size - 2 - wall_col
        goal_index = self._uniform_index(right_width * (size - 2), tasks)
        start_index = self._start_index(room, key_index, tasks)
        key_x, key_y = self._left_room_cell(wall_col, key_index)
        goal_x, goal_y = wall_col + 1 + goal_index % right_width, 1 + goal_index // right_width
        start_x, start_y = self._left_room_cell(wall_col, start_index)
        self._write_layout(
            mask,
            wall_col=wall_col,
            door_row=door_row,
            key_x=key_x,
            key_y=key_y,
            goal_x=goal_x,
            goal_y=goal_y,
            start_x=start_x,
            start_y=start_y,
        )

    def _write_map(self, mask: torch.Tensor) -> None:
        """The map's layout in the grids of ``mask``: its door in ``wall_col, door_row``, its key
        and treasure, its first start in ``start_x, start_y`` (a start is drawn per episode)."""
        grid_map = self.config.map
        cells = (Cell.DOOR, Cell.KEY, Cell.GOAL, Cell.START)
        (door_x, door_y), (key_x, key_y), (goal_x, goal_y), (start_x, start_y) = (
            torch.tensor([[v] for v in grid_map.cells(cell)[0]]) for cell in cells
        )
        self._write_layout(
            mask,
            wall_col=door_x,
            door_row=door_y,
            key_x=key_x,
            key_y=key_y,
            goal_x=goal_x,
            goal_y=goal_y,
            start_x=start_x,
            start_y=start_y,
        )

    def _write_layout(self, mask: torch.Tensor, **layout: torch.Tensor) -> None:
        """Copy the drawn layout tensors (``[count]``) into the grids in ``mask``."""
        for name, value in layout.items():
            current = getattr(self, name)
            value = value.to(self.device).expand(self.num_grids)
            current.copy_(torch.where(mask, value, current))
        self.refresh_layout(mask)

    def refresh_layout(self, mask: torch.Tensor) -> None:
        """Recompute what the grids in ``mask`` derive from their layout tensors: the walls, the
        start cells, :attr:`world_id` and the start-cost table.

        Called whenever layouts are drawn; call it after writing layout tensors by hand.
        """
        redrawn = self._derive_layout(mask)
        self.start_cost[redrawn] = start_cost_map(
            self.wall_grid()[redrawn],
            self.wall_col[redrawn],
            self.door_row[redrawn],
            self.key_x[redrawn],
            self.key_y[redrawn],
            explicit=self.config.interaction == "explicit",
            goal_x=self.goal_x[redrawn],
            goal_y=self.goal_y[redrawn],
        )

    def _derive_layout(self, mask: torch.Tensor) -> torch.Tensor:
        """The walls, start cells and world ids of the grids in ``mask`` from their layout
        tensors (and the map); returns their indices."""
        redrawn = mask.nonzero().squeeze(-1)
        cfg = self.config
        ys, xs = self._coords()
        if cfg.map is not None:
            walls = (cfg.map.codes() == Cell.WALL).to(self.device).expand(self.num_grids, -1, -1)
        else:  # the outer ring, and the inner wall column anywhere but the door row
            last = cfg.size - 1
            outer = (xs == 0) | (ys == 0) | (xs == last) | (ys == last)
            inner = (xs == self.wall_col.view(-1, 1, 1)) & (ys != self.door_row.view(-1, 1, 1))
            walls = outer | inner
        self.walls[redrawn] = walls[redrawn]
        codes = self.layout_codes()
        starts = (codes == Cell.START).flatten(1)
        index = torch.arange(starts.shape[1], device=self.device)
        ranked = torch.where(starts, index, starts.shape[1]).sort(dim=-1).values
        self.start_cells[redrawn] = ranked[redrawn]
        self.start_count[redrawn] = starts.sum(-1)[redrawn]
        if cfg.layout == "per_run":
            self.world_id[redrawn] = layout_digest(codes[redrawn]).to(self.device)
        return redrawn

    def _coords(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``ys`` ``[1, H, 1]`` and ``xs`` ``[1, 1, W]``: the grid's row and column numbers."""
        ys = torch.arange(self.config.height, device=self.device).view(1, -1, 1)
        xs = torch.arange(self.config.width, device=self.device).view(1, 1, -1)
        return ys, xs

    def layout_codes(self) -> torch.Tensor:
        """Long ``[n, H, W]`` (``[grid, y, x]``): what each cell of the layout holds, as
        :class:`~torchrl_hrl.envs.kdt.codes.Cell` values (the agent and the episode's progress
        left out; the cells an episode may start in marked ``START``): a map's codes, as
        :mod:`~torchrl_hrl.envs.kdt.maps` writes them."""
        cfg = self.config
        if cfg.map is not None:
            return cfg.map.codes().to(self.device).expand(self.num_grids, -1, -1).clone()
        n, size = self.num_grids, cfg.size
        codes = self.walls.long() * Cell.WALL
        ys, xs = self._coords()

        def at(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
            return (xs == x.view(-1, 1, 1)) & (ys == y.view(-1, 1, 1))

        if cfg.fixed_start:
            starts = at(self.start_x, self.start_y)
        else:
            starts = (xs >= 1) & (xs < self.wall_col.view(-1, 1, 1)) & (ys >= 1) & (ys <= size - 2)
        codes = codes.masked_fill(starts.expand(n, -1, -1), Cell.START)
        codes = codes.masked_fill(at(self.wall_col, self.door_row), Cell.DOOR)
        codes = codes.masked_fill(at(self.key_x, self.key_y), Cell.KEY)
        return codes.masked_fill(at(self.goal_x, self.goal_y), Cell.GOAL)

    def _start_index(
        self, room: torch.Tensor, key_index: torch.Tensor, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """A uniform left-room cell other than the key's (from ``generator``, else the
        stream)."""
        index = self._uniform_index(room - 1, generator)
        return index + (index >= key_index).long()

    # ----------------------------------------------------------------------------- episode
    def reset(self, mask: torch.Tensor) -> None:
        """Start a new episode in the grids where ``mask`` is true; the others are untouched."""
        if self.config.layout == "per_episode":
            self.draw_layouts(mask)
        if self.config.fixed_start:
            x, y = self.start_x, self.start_y
        else:  # one of the start cells, uniformly (a drawn layout's: the left room less the key)
            cell = self.start_cells[self._rows, self._uniform_index(self.start_count)]
            x, y = cell % self.config.width, cell // self.config.width
            self.start_x.copy_(torch.where(mask, x, self.start_x))
            self.start_y.copy_(torch.where(mask, y, self.start_y))
        self.x.copy_(torch.where(mask, x, self.x))
        self.y.copy_(torch.where(mask, y, self.y))
        self.has_key.masked_fill_(mask, False)
        self.door_open.masked_fill_(mask, False)
        self.step_count.masked_fill_(mask, 0)
        self.event.masked_fill_(mask, TaskEvent.NONE)
        self.finished.masked_fill_(mask, False)

    def is_wall(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """Bool ``[n]``: grid ``i``'s cell ``(x[i], y[i])`` is a wall (inside the grid)."""
        return self.walls.flatten(1)[self._rows, y * self.config.width + x]

    def finished_in_state(self) -> torch.Tensor:
        """Bool ``[n]``: the grids whose state shows an ended, not reset, episode.

        The agent stands on the goal only once it has reached it (episodes start in the left
        room, the goal is in the right one), and ``step_count`` reaches ``max_steps`` only at
        truncation (reset zeroes it), so the state tensors alone tell it; :attr:`finished`
        caches the answer.
        """
        at_goal = self.at_goal()
        return at_goal | (self.step_count >= self.config.max_steps)

    def at_goal(self) -> torch.Tensor:
        """Bool ``[n]``: the agent stands on its grid's goal cell ``(goal_x, goal_y)``."""
        return (self.x == self.goal_x) & (self.y == self.goal_y)

    def check_step(self, action: torch.Tensor) -> None:
        """Raise unless :meth:`step` may be given ``action`` (integers, ``[num_grids]``).

        ``TypeError`` when ``action`` is not an integer tensor (floating point, bool and complex
        are refused, whatever their values), ``ValueError`` when a value is outside
        ``[0, num_actions)``, ``RuntimeError`` when a grid's episode :attr:`finished` and it was
        not reset. When all is well it costs one ``aminmax`` of the actions, one ``any`` of
        :attr:`finished` and one scalar read back (one device sync per step).
        """
        cfg = self.config
        if not is_integer_dtype(action.dtype):
            raise TypeError(
                f"action must be an integer tensor with values in {cfg.action_range}; got dtype "
                f"{action.dtype}, values {preview(action.reshape(-1).tolist())}"
            )
        if action.dtype in WIDE_UNSIGNED:  # no aminmax for them on CPU
            action = action.long()
        low, high = torch.aminmax(action)
        out_of_range_any = (low < 0) | (high >= cfg.num_actions)
        if not bool(out_of_range_any | self.finished.any()):  # the one read-back when all is well
            return
        if bool(out_of_range_any):
            out_of_range = (action < 0) | (action >= cfg.num_actions)
            grids = out_of_range.nonzero().squeeze(-1)
            raise ValueError(
                f"action must be in {cfg.action_range}; got {preview(action[grids].tolist())} "
                f"at grid(s) {preview(grids.tolist())}"
            )
        # the cache can be stale only where state tensors were written by hand: trust the state
        self.finished = self.finished & self.finished_in_state()
        grids = self.finished.nonzero().squeeze(-1)
        if grids.numel():
            raise RuntimeError(
                f"grid(s) {preview(grids.tolist())} finished their episode at step(s) "
                f"{preview(self.step_count[grids].tolist())} and were not reset since; call "
                "reset first (in TorchRL, reset them with the '_reset' mask, as rollout and "
                "collectors do)"
            )

    def step(self, action: torch.Tensor):
        """Advance every grid by one action.

        Returns ``(reward, terminated, truncated)``, float ``[n]`` and bool ``[n]`` twice; the
        task event of the step (a :class:`~torchrl_hrl.envs.kdt.codes.TaskEvent` value) is left in
        ``self.event``. The raw rules: ``action`` is not checked and finished grids are stepped
        like the others (planners and benchmarks use it as a transition function on states they
        write themselves); the env front ends call :meth:`check_step` first.
        """
        cfg = self.config
        n_actions = cfg.num_actions
        slipped = (
            torch.rand(self.num_grids, generator=self.generator, device=self.device) < cfg.slip
        )
        random_action = torch.randint(
            n_actions, (self.num_grids,), generator=self.generator, device=self.device
        )
        action = torch.where(slipped, random_action, action.long())
        is_move = action < NUM_MOVES
        tx, ty = self.x + self._dx[action], self.y + self._dy[action]

        at_door = (tx == self.wall_col) & (ty == self.door_row)
        closed_door = at_door & ~self.door_open
        key_there = (tx == self.key_x) & (ty == self.key_y) & ~self.has_key
        blocked = self.is_wall(tx, ty) | closed_door
        if cfg.interaction == "contact":
            picks = key_there
            opens = closed_door & self.has_key
            bumped = blocked & ~opens
        else:
            blocked = blocked | key_there
            bumped = blocked & is_move
            key_near = (self.x - self.key_x).abs() + (self.y - self.key_y).abs() == 1
            door_near = (self.x - self.wall_col).abs() + (self.y - self.door_row).abs() == 1
            picks = (action == Action.PICKUP) & key_near & ~self.has_key
            opens = (action == Action.TOGGLE) & door_near & self.has_key & ~self.door_open
        moves = is_move & ~blocked
        self.x.copy_(torch.where(moves, tx, self.x))
        self.y.copy_(torch.where(moves, ty, self.y))
        self.has_key |= picks
        self.door_open |= opens
        goal = self.at_goal()

        event = torch.where(picks, TaskEvent.KEY, TaskEvent.NONE)
        event = torch.where(goal, TaskEvent.GOAL, torch.where(opens, TaskEvent.DOOR, event))
        self.event.copy_(event)
        reward = (event != TaskEvent.NONE).float()
        if cfg.bump_penalty:
            reward = reward - cfg.bump_penalty * bumped.float()
        self.step_count += 1
        truncated = (self.step_count >= cfg.max_steps) & ~goal
        self.finished = goal | truncated
        return reward, goal, truncated

    def optimal_steps(self) -> torch.Tensor:
        """Fewest actions start -> key -> door -> goal from each grid's episode start.

        Read from ``start_cost``, the per-layout table of shortest solutions from every cell,
        computed by breadth-first search whenever layouts are drawn.
        """
        rows = torch.arange(self.num_grids, device=self.device)
        return self.start_cost[rows, self.start_y, self.start_x]

    STATE_TENSORS = (
        "wall_col",
        "door_row",
        "key_x",
        "key_y",
        "goal_x",
        "goal_y",
        "start_x",
        "start_y",
        "x",
        "y",
        "has_key",
        "door_open",
        "step_count",
        "event",
        "start_cost",
    )

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Everything needed to continue exactly: the grids' tensors and the generator state."""
        state = {name: getattr(self, name).clone() for name in self.STATE_TENSORS}
        state["generator"] = self.generator.get_state()
        return state

    #: Entries that checkpoints written before tasks existed lack; their goal was the fixed one.
    FIXED_GOAL_ENTRIES = ("goal_x", "goal_y")

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        """Restore :meth:`state_dict`; a state without ``goal_x, goal_y`` (written before tasks
        existed) has the fixed goal ``(size - 2, size - 2)``."""
        state = dict(state)
        for name in self.FIXED_GOAL_ENTRIES:
            if name not in state:
                state[name] = torch.full_like(getattr(self, name), self.config.size - 2)
        for name in self.STATE_TENSORS:
            current = getattr(self, name)
            if state[name].shape != current.shape:
                raise ValueError(
                    f"state {name!r} has shape {tuple(state[name].shape)}, "
                    f"expected {tuple(current.shape)}"
                )
            current.copy_(state[name])
        self.generator.set_state(state["generator"])
        self._derive_layout(torch.ones(self.num_grids, dtype=torch.bool, device=self.device))
        self.finished = self.finished_in_state()

    @property
    def stage(self) -> torch.Tensor:
        """:class:`~torchrl_hrl.envs.kdt.codes.Stage` values: the door opens only with the key."""
        return self.has_key.long() + self.door_open.long()

    @property
    def position(self) -> torch.Tensor:
        return torch.stack((self.x, self.y), dim=-1)

    def wall_grid(self) -> torch.Tensor:
        """Bool ``[n, H, W]`` image of the walls (indexed ``[grid, y, x]``; door excluded)."""
        return self.walls.clone()
