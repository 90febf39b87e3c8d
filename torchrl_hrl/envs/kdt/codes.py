"""Named values of the Key-Door-Treasure integer tensors (``action``, ``event``, ``stage``, cells).

The tensors stay plain int64; these ``IntEnum`` s give their values one name each, so code reads
``event == TaskEvent.DOOR`` instead of ``event == 2``. Members are ints, so they compare against
and index tensors directly.
"""

from __future__ import annotations

from enum import IntEnum


class Action(IntEnum):
    """The ``action`` values: four absolute moves, then pickup and toggle (explicit mode only)."""

    NORTH = 0  # y - 1
    EAST = 1  # x + 1
    SOUTH = 2  # y + 1
    WEST = 3  # x - 1
    PICKUP = 4
    TOGGLE = 5


class TaskEvent(IntEnum):
    """The ``event`` values: the sub-goal reached by the last step, if any."""

    NONE = 0
    KEY = 1
    DOOR = 2
    GOAL = 3


class Stage(IntEnum):
    """The ``stage`` values: progress of the episode (the door opens only with the key)."""

    NEED_KEY = 0
    NEED_DOOR = 1
    DOOR_OPEN = 2


class Cell(IntEnum):
    """What a cell of a layout holds (:meth:`~torchrl_hrl.envs.kdt.dynamics.
    KeyDoorTreasureDynamics.layout_codes`): the world without the agent and the episode."""

    FLOOR = 0
    WALL = 1
    DOOR = 2  # the locked door
    KEY = 3
    GOAL = 4  # the treasure
    START = 5  # a floor cell an episode may start in
