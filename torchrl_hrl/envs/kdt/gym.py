"""Single-grid gymnasium front end of the same dynamics, and its registration."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from torchrl_hrl.envs.kdt.codes import Stage
from torchrl_hrl.envs.kdt.dynamics import (
    KeyDoorTreasureConfig,
    KeyDoorTreasureDynamics,
    is_integer_dtype,
)
from torchrl_hrl.envs.kdt.rendering import render_ascii, render_rgb

ENV_IDS = {
    "torchrl_hrl/KeyDoorTreasure-8x8-v0": {"size": 8},
    "torchrl_hrl/KeyDoorTreasure-16x16-v0": {"size": 16},
    "torchrl_hrl/KeyDoorTreasure-v0": {},
}


class KeyDoorTreasureGymEnv(gym.Env):
    """One Key-Door-Treasure grid as a ``gymnasium.Env``.

    The rules are those of :class:`~torchrl_hrl.envs.kdt.KeyDoorTreasureEnv` (both step a
    :class:`~torchrl_hrl.envs.kdt.dynamics.KeyDoorTreasureDynamics`), so for the same world and
    stream the two produce the same layouts and trajectories. The layout is the ``world``'s
    (``gym.make(id, world=3)``; world 0 by default), as the TorchRL env's; ``reset(seed=s)``
    starts the stream (slips and starts) over from ``s`` as a new env would
    (:meth:`~torchrl_hrl.envs.kdt.dynamics.KeyDoorTreasureDynamics.restart`) and keeps the
    world, so gymnasium's vector envs, which seed their envs ``s, s + 1, ...``, keep one.
    Actions are :class:`~torchrl_hrl.envs.kdt.codes.Action` values. Keyword arguments are those of
    :class:`~torchrl_hrl.envs.kdt.dynamics.KeyDoorTreasureConfig`, ``task`` and ``keep_door``
    included: ``gym.make("torchrl_hrl/KeyDoorTreasure-16x16-v0", world=5, task=2)`` is task 2 of
    world 5.

    **Observation**: a ``Dict``.

    | Key         | Space                      | Value                                          |
    |-------------|----------------------------|------------------------------------------------|
    | `position`  | `Box(0, (W-1, H-1), (2,))` | the agent's cell as (x, y)                     |
    | `has_key`   | `Discrete(2)`              | whether the agent holds the key                |
    | `door_open` | `Discrete(2)`              | whether the door is open                       |
    | `stage`     | `Discrete(3)`              | a :class:`~torchrl_hrl.envs.kdt.codes.Stage`   |

    **Info**: ``optimal_steps``, the fewest actions that solve the episode from its start, in
    the info of ``reset`` and of every ``step`` (torchrl's reader of a vector env's info, under
    ``GymEnv(id, num_envs=N)``, needs every key at every step); ``event``, a
    :class:`~torchrl_hrl.envs.kdt.codes.TaskEvent` value, in the info of every ``step``.

    **Actions**: a Python int, a numpy integer or a 0-d integer array (or tensor) in
    ``[0, action_space.n)`` (4, or 6 with ``interaction="explicit"``). ``step`` raises
    ``TypeError`` for anything else (bool, float even when ``1.0``, complex, arrays with
    elements) and ``ValueError`` for an integer out of range, naming the value and the range.

    **Termination**: ``terminated`` when the goal is reached, ``truncated`` after ``max_steps``
    steps. Gymnasium leaves stepping a finished episode undefined; here ``step`` raises
    ``RuntimeError`` until :meth:`reset` is called, instead of paying rewards for it.
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}

    def __init__(
        self, render_mode: str | None = None, world: int | None = None, **config: Any
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        self.config = KeyDoorTreasureConfig(**config)
        if world is not None and self.config.layout != "per_run":
            raise ValueError(
                f"world={world!r} names a layout='per_run' world; layout={self.config.layout!r} "
                "draws every episode's layout from the stream (reset's seed)"
            )
        self.render_mode = render_mode
        self.dynamics = KeyDoorTreasureDynamics(self.config, num_grids=1, world=world or 0)
        corner = np.array([self.config.width - 1, self.config.height - 1], dtype=np.int64)
        self.action_space = spaces.Discrete(self.config.num_actions)
        self.observation_space = spaces.Dict(
            position=spaces.Box(np.zeros(2, dtype=np.int64), corner, dtype=np.int64),
            has_key=spaces.Discrete(2),
            door_open=spaces.Discrete(2),
            stage=spaces.Discrete(len(Stage)),
        )
        self._everything = torch.ones(1, dtype=torch.bool)
        self._optimal_steps = 0  # the current episode's, set by reset

    def _obs(self) -> dict[str, Any]:
        dyn = self.dynamics
        return {
            "position": dyn.position[0].numpy().astype(np.int64),
            "has_key": int(dyn.has_key[0]),
            "door_open": int(dyn.door_open[0]),
            "stage": int(dyn.stage[0]),
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.dynamics.restart(seed)
        self.dynamics.reset(self._everything)
        self._optimal_steps = int(self.dynamics.optimal_steps()[0])
        return self._obs(), {"optimal_steps": self._optimal_steps}

    def _action_index(self, action: Any) -> int:
        """``action`` as an int, or the ``TypeError`` / ``ValueError`` that names it."""
        if isinstance(action, (int, np.integer)) and not isinstance(action, bool):
            value = int(action)
        elif (
            isinstance(action, (np.ndarray, torch.Tensor))
            and action.ndim == 0
            and (
                np.issubdtype(action.dtype, np.integer)
                if isinstance(action, np.ndarray)
                else is_integer_dtype(action.dtype)
            )
        ):
            value = int(action.item())
        else:
            raise TypeError(
                f"action must be an integer in {self.config.action_range}; got {action!r} "
                f"of type {type(action).__name__}"
            )
        if not 0 <= value < self.config.num_actions:
            raise ValueError(f"action must be in {self.config.action_range}; got {value}")
        return value

    def step(self, action):
        action = torch.tensor([self._action_index(action)])
        dyn = self.dynamics
        if dyn.finished[0] and dyn.finished_in_state()[0]:
            how = "terminated" if bool(dyn.at_goal()[0]) else "truncated"
            raise RuntimeError(
                f"the episode finished at step {int(dyn.step_count[0])} ({how}) and was not "
                "reset since; call reset() before step()"
            )
        reward, terminated, truncated = self.dynamics.step(action)
        info = {"event": int(self.dynamics.event[0]), "optimal_steps": self._optimal_steps}
        return self._obs(), float(reward[0]), bool(terminated[0]), bool(truncated[0]), info

    def render(self):
        if self.render_mode == "ansi":
            return render_ascii(self.dynamics)
        if self.render_mode == "rgb_array":
            return render_rgb(self.dynamics)
        return None


def register_envs() -> None:
    """Register the ids in ``ENV_IDS`` with gymnasium (idempotent), with ``max_episode_steps``
    the env's own ``max_steps`` (``gym.make(id, max_steps=n)`` needs ``max_episode_steps=n``
    too, or gymnasium's time limit cuts the episode at the registered one)."""
    for env_id, kwargs in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point="torchrl_hrl.envs.kdt.gym:KeyDoorTreasureGymEnv",
                kwargs=kwargs,
                max_episode_steps=KeyDoorTreasureConfig(**kwargs).max_steps,
            )
