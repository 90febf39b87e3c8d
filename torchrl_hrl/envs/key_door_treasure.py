"""Key-Door-Treasure as a batched TorchRL environment: ``B`` grids in one tensor env."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from torchrl_hrl.envs.dynamics import KeyDoorTreasureConfig, KeyDoorTreasureDynamics
from torchrl_hrl.envs.rendering import render_ascii, render_rgb


class KeyDoorTreasureEnv(EnvBase):
    """Key-Door-Treasure gridworld (MiniGrid DoorKey semantics), ``B`` grids stepped at once.

    **Description.** A square grid of side ``size`` (outer wall ring included). An inner wall
    column splits it into two rooms and holds one locked door. The key and the agent start in the
    left room; the treasure (goal) is the bottom-right interior cell. The agent must pick up the
    key, open the door and reach the goal. Every grid of the batch is advanced by the same tensor
    operations (no Python loop over grids) on any torch device.

    **Action Space.** ``Categorical(4)``: 0 north (y - 1), 1 east (x + 1), 2 south (y + 1),
    3 west (x - 1). With ``interaction="explicit"``: ``Categorical(6)`` adding 4 pickup (the key
    in a 4-adjacent cell) and 5 toggle (the locked door in a 4-adjacent cell, key held). With
    probability ``slip`` (0.2) the executed action is drawn uniformly from the action set.

    **Observation.** ``position`` int64 ``[B, 2]`` as ``(x, y)`` with ``(0, 0)`` the top-left
    wall; ``has_key`` and ``door_open`` bool ``[B]``; ``stage`` int64 ``[B]`` (0 need key,
    1 need door, 2 door open); ``step_count`` int64 ``[B]``; ``event`` int64 ``[B]``, the task
    event of the last step (0 none, 1 key, 2 door, 3 goal); ``optimal_steps`` int64 ``[B]``,
    the fewest actions that solve the current episode from its start (a per-layout table filled
    by breadth-first search when layouts are drawn). No image is computed unless
    :meth:`render` is called.

    **Rewards.** +1 on picking up the key, +1 on opening the door, +1 on reaching the goal
    (episode return at most 3); minus ``bump_penalty`` (default 0) for a blocked move.

    **Termination.** ``terminated`` when the goal is reached; ``truncated`` after ``max_steps``
    (300) steps. Grids are reset independently through the ``"_reset"`` mask.

    **Registered Configurations** (gymnasium, single grid, see
    :mod:`torchrl_hrl.envs.gym_env`): ``torchrl_hrl/KeyDoorTreasure-8x8-v0``,
    ``torchrl_hrl/KeyDoorTreasure-16x16-v0``, and ``torchrl_hrl/KeyDoorTreasure-v0`` taking
    ``size=``.

    **Differences from MiniGrid DoorKey.** No agent direction and no partial view: four
    absolute moves instead of turn/forward. The key is picked up and the door opened on contact
    (walking onto the key; walking into the locked door with the key opens it and the agent
    stays put) unless ``interaction="explicit"``. Rewards are +1 per sub-goal, not a single
    time-discounted reward at the goal. Actions slip with probability 0.2. The layout is drawn
    once per seed (``layout="per_run"``) unless ``layout="per_episode"``.

    Args:
        size: grid side, walls included, >= 5.
        batch_size: ``(B,)``; the number of grids.
        slip, max_steps, interaction, layout, share_layout, fixed_start, bump_penalty: see
            :class:`~torchrl_hrl.envs.dynamics.KeyDoorTreasureConfig`.
        device: torch device of all tensors.
        seed: seed of the env's generator (layouts, starts, slips); random when ``None``.

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = KeyDoorTreasureEnv(size=8, batch_size=(256,), seed=0)
        >>> check_env_specs(env)
        >>> rollout = env.rollout(10)
        >>> rollout["next", "position"].shape
        torch.Size([256, 10, 2])
        >>> print(env.render())  # doctest: +SKIP
    """

    _supports_set_state = False

    def __init__(
        self,
        size: int = 8,
        batch_size: Sequence[int] | torch.Size | int = (1,),
        *,
        slip: float = 0.2,
        max_steps: int = 300,
        interaction: str = "contact",
        layout: str = "per_run",
        share_layout: bool = False,
        fixed_start: bool = False,
        bump_penalty: float = 0.0,
        device: torch.device | str | None = None,
        seed: int | None = None,
    ) -> None:
        batch_size = torch.Size([batch_size] if isinstance(batch_size, int) else batch_size)
        if len(batch_size) != 1 or batch_size[0] < 1:
            raise ValueError(f"batch_size must be (B,) with B >= 1, got {tuple(batch_size)}")
        self.config = KeyDoorTreasureConfig(
            size=size,
            slip=slip,
            max_steps=max_steps,
            interaction=interaction,
            layout=layout,
            share_layout=share_layout,
            fixed_start=fixed_start,
            bump_penalty=bump_penalty,
        )
        super().__init__(device=device, batch_size=batch_size)
        self.dynamics = KeyDoorTreasureDynamics(self.config, batch_size[0], device=self.device)
        self._make_specs()
        if seed is not None:
            self.set_seed(seed)

    def _make_specs(self) -> None:
        shape, dev, size = self.batch_size, self.device, self.config.size
        flag = Categorical(2, shape=shape, dtype=torch.bool, device=dev)
        self.observation_spec = Composite(
            position=Bounded(0, size - 1, shape=(*shape, 2), dtype=torch.long, device=dev),
            has_key=flag,
            door_open=flag.clone(),
            stage=Categorical(3, shape=shape, dtype=torch.long, device=dev),
            step_count=Bounded(0, self.config.max_steps, shape=shape, dtype=torch.long, device=dev),
            event=Categorical(4, shape=shape, dtype=torch.long, device=dev),
            optimal_steps=Bounded(0, size**3, shape=shape, dtype=torch.long, device=dev),
            shape=shape,
            device=dev,
        )
        self.action_spec = Categorical(self.config.num_actions, shape=shape, device=dev)
        self.reward_spec = Unbounded(shape=(*shape, 1), dtype=torch.float32, device=dev)
        done = Categorical(2, shape=(*shape, 1), dtype=torch.bool, device=dev)
        self.done_spec = Composite(
            done=done, terminated=done.clone(), truncated=done.clone(), shape=shape, device=dev
        )

    def _observation(self) -> dict[str, torch.Tensor]:
        dyn = self.dynamics
        return {
            "position": dyn.position,
            "has_key": dyn.has_key.clone(),
            "door_open": dyn.door_open.clone(),
            "stage": dyn.stage,
            "step_count": dyn.step_count.clone(),
            "event": dyn.event.clone(),
            "optimal_steps": dyn.optimal_steps(),
        }

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None:
            mask = torch.ones(self.batch_size, dtype=torch.bool, device=self.device)
        else:
            mask = mask.reshape(self.batch_size)
        self.dynamics.reset(mask)
        done = torch.zeros((*self.batch_size, 1), dtype=torch.bool, device=self.device)
        return TensorDict(
            {
                **self._observation(),
                "done": done,
                "terminated": done.clone(),
                "truncated": done.clone(),
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        reward, terminated, truncated = self.dynamics.step(tensordict.get("action"))
        terminated, truncated = terminated.unsqueeze(-1), truncated.unsqueeze(-1)
        return TensorDict(
            {
                **self._observation(),
                "reward": reward.unsqueeze(-1),
                "done": terminated | truncated,
                "terminated": terminated,
                "truncated": truncated,
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            self.dynamics.generator.seed()
            self.dynamics.seed(int(self.dynamics.generator.initial_seed()))
        else:
            self.dynamics.seed(seed)

    def optimal_steps(self) -> torch.Tensor:
        """Fewest actions start -> key -> door -> goal for each grid's layout and episode start."""
        return self.dynamics.optimal_steps()

    def render(self, index: int = 0, mode: str = "ascii", tile: int = 16) -> str | np.ndarray:
        """Picture of grid ``index``: ``mode="ascii"`` (str) or ``"rgb_array"`` (uint8 HxWx3)."""
        if mode == "ascii":
            return render_ascii(self.dynamics, index)
        if mode == "rgb_array":
            return render_rgb(self.dynamics, index, tile)
        raise ValueError(f"mode must be one of ('ascii', 'rgb_array'), got {mode!r}")
