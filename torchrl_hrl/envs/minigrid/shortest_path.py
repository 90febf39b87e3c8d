"""Fewest MiniGrid actions from the current state to the goal cell, by breadth-first search.

The yardstick for MiniGrid episodes, as :mod:`torchrl_hrl.envs.kdt.shortest_path` is for
Key-Door-Treasure: a run's steps per episode are compared with the optimum of the same layout.

The search runs over MiniGrid's own rules (``MiniGridEnv.step``) on the state the agent can
change: its cell, its direction, the object in hand and every door's state. Its actions are
``left``, ``right``, ``forward``, ``pickup`` and ``toggle``. What it assumes:

* **No drop.** Without ``drop`` at most one object is picked up per plan, so the object in hand
  says which cell was emptied. That is exact whenever no optimal plan needs to put an object
  down, as in DoorKey (one key, which never blocks once carried), FourRooms and MultiRoom (no
  objects). Elsewhere the result is the fewest actions among plans that never drop: an upper
  bound, or ``None`` when every plan needs a drop.
* **Static world.** Only the agent changes the grid; envs with their own ``step`` (moving
  obstacles, other missions) are refused, as are boxes (their ``toggle`` swaps in their content).
* **A goal cell.** Success is ``forward`` onto a ``Goal``; ``forward`` onto lava ends the
  episode without success, so the search never takes it. Envs without a goal cell are refused.
* **No time limit.** The count ignores ``max_steps``; compare it with ``steps_remaining``.
"""

from __future__ import annotations

from collections import deque
from enum import IntEnum

import gymnasium as gym
from minigrid.core.actions import Actions
from minigrid.core.world_object import Ball, Box, Door, Floor, Goal, Key, Lava, Wall, WorldObj
from minigrid.minigrid_env import MiniGridEnv

from torchrl_hrl.envs.minigrid.doors import DoorState, door_state

NOTHING = -1  # ``held`` when the hands are empty
START_ITEM = -2  # ``held`` for the object already carried when the search starts


class Cell(IntEnum):
    """What a grid cell is to the search."""

    BLOCKED = 0  # wall, or off the grid
    FREE = 1  # empty or floor
    GOAL = 2
    LAVA = 3
    DOOR = 4
    ITEM = 5  # an object that can be picked up (key, ball)


def _classify(obj: WorldObj | None) -> Cell:
    if obj is None or isinstance(obj, Floor):
        return Cell.FREE
    if isinstance(obj, Wall):
        return Cell.BLOCKED
    if isinstance(obj, Goal):
        return Cell.GOAL
    if isinstance(obj, Lava):
        return Cell.LAVA
    if isinstance(obj, Door):
        return Cell.DOOR
    if isinstance(obj, Box):
        raise NotImplementedError("boxes are not modelled: toggling one swaps in its content")
    if isinstance(obj, (Key, Ball)):
        return Cell.ITEM
    raise NotImplementedError(f"unknown MiniGrid object {type(obj).__name__}")


def _check_supported(env: MiniGridEnv) -> None:
    if type(env).step is not MiniGridEnv.step:
        raise NotImplementedError(
            f"{type(env).__name__} has its own step rules (another mission or a world that moves "
            "by itself); the search only models MiniGridEnv.step with a goal cell"
        )
    if not any(isinstance(obj, Goal) for obj in env.grid.grid):
        raise NotImplementedError(
            f"{type(env).__name__}'s mission is not reaching a goal cell: {env.mission!r}"
        )


def shortest_actions(env: gym.Env) -> list[int] | None:
    """One shortest action sequence (``Actions`` values) from the current state to the goal.

    Args:
        env: a MiniGrid env, possibly wrapped, after ``reset``; it is only read.

    Returns:
        The actions, ``[]`` never (the agent cannot start on the goal), or ``None`` when the
        goal cannot be reached under the assumptions of this module.

    Raises:
        NotImplementedError: for an env the search does not model (see the module docstring).
    """
    base: MiniGridEnv = env.unwrapped
    _check_supported(base)
    width, height = base.width, base.height
    objects = base.grid.grid  # row-major: cell index y * width + x
    kinds = [_classify(obj) for obj in objects]
    doors = [i for i, kind in enumerate(kinds) if kind is Cell.DOOR]
    door_slot = {cell: slot for slot, cell in enumerate(doors)}
    items = {i: objects[i] for i, kind in enumerate(kinds) if kind is Cell.ITEM}

    # front[d][cell]: the cell ahead when facing d, or -1 off the grid (MiniGrid's DIR_TO_VEC)
    steps = ((1, 0), (0, 1), (-1, 0), (0, -1))
    front = [
        [
            (y + dy) * width + (x + dx) if 0 <= x + dx < width and 0 <= y + dy < height else -1
            for y in range(height)
            for x in range(width)
        ]
        for dx, dy in steps
    ]

    def held_object(held: int) -> WorldObj | None:
        if held == NOTHING:
            return None
        return base.carrying if held == START_ITEM else items[held]

    def opens(door: Door, held: int) -> bool:
        """MiniGrid's ``Door.toggle`` on a locked door: the key of its colour opens it."""
        obj = held_object(held)
        return isinstance(obj, Key) and obj.color == door.color

    x, y = (int(v) for v in base.agent_pos)
    start = (
        y * width + x,
        int(base.agent_dir),
        NOTHING if base.carrying is None else START_ITEM,
        tuple(door_state(objects[cell]) for cell in doors),
    )
    parent: dict[tuple, tuple | None] = {start: None}
    queue = deque([start])

    def path_to(state: tuple, last: int) -> list[int]:
        actions = [last]
        while (link := parent[state]) is not None:
            state, action = link
            actions.append(action)
        return actions[::-1]

    while queue:
        state = queue.popleft()
        cell, direction, held, door_states = state
        successors = [
            ((cell, (direction - 1) % 4, held, door_states), Actions.left),
            ((cell, (direction + 1) % 4, held, door_states), Actions.right),
        ]
        ahead = front[direction][cell]
        kind = Cell.BLOCKED if ahead < 0 else kinds[ahead]
        if kind is Cell.GOAL:
            return path_to(state, int(Actions.forward))
        if kind is Cell.ITEM and held == ahead:
            kind = Cell.FREE  # picked up earlier in this plan
        if kind is Cell.FREE:
            successors.append(((ahead, direction, held, door_states), Actions.forward))
        elif kind is Cell.ITEM and held == NOTHING:
            successors.append(((cell, direction, ahead, door_states), Actions.pickup))
        elif kind is Cell.DOOR:
            slot = door_slot[ahead]
            current = door_states[slot]
            if current is DoorState.OPEN:
                successors.append(((ahead, direction, held, door_states), Actions.forward))
                toggled = DoorState.CLOSED
            elif current is DoorState.CLOSED or opens(objects[ahead], held):
                toggled = DoorState.OPEN
            else:
                toggled = current  # locked, and not the right key: toggle does nothing
            if toggled is not current:
                changed = door_states[:slot] + (toggled,) + door_states[slot + 1 :]
                successors.append(((cell, direction, held, changed), Actions.toggle))
        for successor, action in successors:
            if successor not in parent:
                parent[successor] = (state, int(action))
                queue.append(successor)
    return None


def fewest_actions(env: gym.Env) -> int | None:
    """Length of :func:`shortest_actions`: the fewest actions from the current state to the goal.

    Called right after ``reset`` it is the episode's optimal number of steps.
    """
    path = shortest_actions(env)
    return None if path is None else len(path)
