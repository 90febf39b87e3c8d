"""MiniGrid doors as one integer each, shared by the state observation and the shortest path."""

from __future__ import annotations

from enum import IntEnum

from minigrid.core.world_object import Door


class DoorState(IntEnum):
    """The ``door_state`` values; 0 pads the slots of doors the grid does not have."""

    ABSENT = 0
    OPEN = 1
    CLOSED = 2
    LOCKED = 3


def door_state(door: Door) -> DoorState:
    """One door's :class:`DoorState` (MiniGrid keeps it in two flags)."""
    if door.is_open:
        return DoorState.OPEN
    return DoorState.LOCKED if door.is_locked else DoorState.CLOSED
