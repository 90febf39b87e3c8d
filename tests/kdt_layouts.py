"""Test helpers for Key-Door-Treasure: hand-built layouts, stepping, reading the agent cell."""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase

from torchrl_hrl.envs.kdt import KeyDoorTreasureEnv
from torchrl_hrl.envs.kdt.dynamics import KeyDoorTreasureDynamics

NORTH, EAST, SOUTH, WEST, PICKUP, TOGGLE = range(6)


def set_layout(
    dynamics: KeyDoorTreasureDynamics,
    *,
    wall_col: int,
    door_row: int,
    key: tuple[int, int],
    agent: tuple[int, int],
) -> None:
    """Give every grid of ``dynamics`` this layout and put the agent at ``agent`` for a new episode.

    Writes the layout tensors directly (as a seed would) and refreshes the per-layout start-cost
    table, so ``optimal_steps`` describes the hand-built layout.
    """
    dyn = dynamics
    for name, value in (
        ("wall_col", wall_col),
        ("door_row", door_row),
        ("key_x", key[0]),
        ("key_y", key[1]),
        ("start_x", agent[0]),
        ("start_y", agent[1]),
        ("x", agent[0]),
        ("y", agent[1]),
    ):
        getattr(dyn, name).fill_(value)
    dyn.has_key.fill_(False)
    dyn.door_open.fill_(False)
    dyn.step_count.zero_()
    dyn.event.zero_()
    dyn.refresh_layout(torch.ones(dyn.num_grids, dtype=torch.bool, device=dyn.device))


def hand_built_env(
    *,
    size: int = 8,
    wall_col: int,
    door_row: int,
    key: tuple[int, int],
    agent: tuple[int, int],
    batch: int = 1,
    **kwargs,
) -> KeyDoorTreasureEnv:
    """A deterministic (``slip=0`` unless given) env whose grids all have the given layout."""
    kwargs.setdefault("slip", 0.0)
    env = KeyDoorTreasureEnv(size=size, batch_size=(batch,), seed=0, **kwargs)
    set_layout(env.dynamics, wall_col=wall_col, door_row=door_row, key=key, agent=agent)
    return env


def step(env: KeyDoorTreasureEnv, action: int | torch.Tensor) -> TensorDictBase:
    """One ``env.step`` with ``action`` (an int means every grid); returns the ``"next"`` td."""
    action = torch.as_tensor(action, dtype=torch.long).expand(env.batch_size).clone()
    td = TensorDict({"action": action}, batch_size=env.batch_size)
    return env.step(td).get("next")


def position(env: KeyDoorTreasureEnv) -> tuple[int, int]:
    """Agent cell ``(x, y)`` of grid 0."""
    return int(env.dynamics.x[0]), int(env.dynamics.y[0])
