"""Task events derived from changes of the abstract stage, so an env need not emit event codes."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Categorical, Composite
from torchrl.envs import Transform

from torchrl_hrl import keys
from torchrl_hrl.keys import SetKeysMixin


class StageEvents(SetKeysMixin, Transform):
    """Writes the task ``event`` of each step from the stage before and after it.

    The manager and the option machinery only need to know which sub-goal a step reached; an
    env that reports its abstract ``stage`` (an int in ``[0, num_stages)``) gives that without
    event codes of its own. For a step from root stage ``s`` to ``("next", stage)`` ``s'``:

    =========================================  ================================
    condition (first that holds)               ``("next", event)``
    =========================================  ================================
    goal rule holds (default: ``terminated``   ``num_stages`` (the goal event)
    and ``reward > 0``)
    ``s' != s``                                ``s'`` (the stage entered)
    otherwise                                  ``0`` (no event)
    =========================================  ================================

    After a reset ``event`` is 0. On Key-Door-Treasure (``num_stages=3``) this reproduces the
    env's own :class:`~torchrl_hrl.envs.kdt.codes.TaskEvent` codes: entering ``NEED_DOOR`` is
    ``KEY`` (1), entering ``DOOR_OPEN`` is ``DOOR`` (2), reaching the treasure is ``GOAL`` (3).
    A step back to stage 0 reads as no event, since 0 is both; an env whose stage can fall
    back should number its stages so that no sub-goal enters stage 0.

    As an env transform it reads the root stage of the step's input (so append it after any
    transform that writes ``stage``) and declares ``event`` as ``Categorical(num_stages + 1)``.
    Called directly on a tensordict with ``stage`` at the root and ``stage``, ``reward`` and
    ``terminated`` in ``"next"`` (a collected ``[B, T]`` batch, replay samples) it writes
    ``("next", event)``.

    Args:
        num_stages: number of stages; the goal event is this number.
        goal_rule: ``goal_rule(next_tensordict) -> bool tensor`` shaped like ``stage`` (or with
            a trailing 1): the step reached the final goal. Default: terminated with a positive
            reward.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_hrl.envs.gym import StageEvents
        >>> batch = TensorDict({"stage": torch.tensor([0, 1, 2, 2]), "next": {
        ...     "stage": torch.tensor([1, 1, 2, 2]),
        ...     "reward": torch.tensor([[1.0], [0.0], [1.0], [0.0]]),
        ...     "terminated": torch.tensor([[False], [False], [True], [True]])}}, batch_size=[4])
        >>> StageEvents(num_stages=3)(batch)["next", "event"]
        tensor([1, 0, 3, 0])
    """

    @dataclass
    class _AcceptedKeys:
        """Keys of :class:`StageEvents` (change with ``set_keys``): reads ``stage`` (root and
        ``"next"``), ``reward`` and ``terminated``; writes ``event``."""

        stage: NestedKey = keys.STAGE
        event: NestedKey = keys.EVENT
        reward: NestedKey = keys.REWARD
        terminated: NestedKey = keys.TERMINATED

    def __init__(
        self,
        num_stages: int,
        *,
        goal_rule: Callable[[TensorDictBase], torch.Tensor] | None = None,
    ) -> None:
        if not isinstance(num_stages, int) or num_stages < 1:
            raise ValueError(f"num_stages must be a positive integer, got {num_stages!r}")
        if goal_rule is not None and not callable(goal_rule):
            raise TypeError(f"goal_rule must be callable or None, got {goal_rule!r}")
        super().__init__()
        self.num_stages = num_stages
        self.goal_rule = goal_rule
        self._keys_changed()

    def _keys_changed(self) -> None:
        k = self.tensor_keys
        self.in_keys = [k.stage, k.reward, k.terminated]
        self.out_keys = [k.event]

    @property
    def goal_event(self) -> int:
        """The event code of the final goal."""
        return self.num_stages

    def _stage_shaped(self, value: torch.Tensor, stage: torch.Tensor, name: str) -> torch.Tensor:
        """``value`` (``[*B]`` or ``[*B, 1]``) shaped like ``stage`` (``[*B]``)."""
        if value.shape == stage.shape:
            return value
        if value.shape == (*stage.shape, 1):
            return value.squeeze(-1)
        raise ValueError(
            f"StageEvents: {name} has shape {tuple(value.shape)}; expected the stage's shape "
            f"{tuple(stage.shape)}, optionally with a trailing 1"
        )

    def _goal(self, next_tensordict: TensorDictBase, stage: torch.Tensor) -> torch.Tensor:
        k = self.tensor_keys
        if self.goal_rule is None:
            terminated = self._stage_shaped(next_tensordict.get(k.terminated), stage, "terminated")
            reward = self._stage_shaped(next_tensordict.get(k.reward), stage, "reward")
            return terminated & (reward > 0)
        goal = self.goal_rule(next_tensordict)
        if not isinstance(goal, torch.Tensor) or goal.dtype != torch.bool:
            raise TypeError(f"StageEvents: goal_rule must return a bool tensor, returned {goal!r}")
        return self._stage_shaped(goal, stage, "the goal_rule's output")

    def events(self, stage: torch.Tensor, next_tensordict: TensorDictBase) -> torch.Tensor:
        """Int64 events of the steps from ``stage`` into ``next_tensordict`` (the table above)."""
        next_stage = next_tensordict.get(self.tensor_keys.stage).long()
        stage = stage.long()
        if next_stage.shape != stage.shape:
            raise ValueError(
                f"StageEvents: stage has shape {tuple(stage.shape)} at the root and "
                f"{tuple(next_stage.shape)} in 'next'"
            )
        entered = torch.where(next_stage != stage, next_stage, torch.zeros_like(next_stage))
        return torch.where(self._goal(next_tensordict, next_stage), self.goal_event, entered)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        stage = tensordict.get(self.tensor_keys.stage)
        next_tensordict.set(self.tensor_keys.event, self.events(stage, next_tensordict))
        return next_tensordict

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        stage = tensordict_reset.get(self.tensor_keys.stage)
        tensordict_reset.set(self.tensor_keys.event, torch.zeros_like(stage, dtype=torch.long))
        return tensordict_reset

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        next_tensordict = tensordict.get("next")
        stage = tensordict.get(self.tensor_keys.stage)
        next_tensordict.set(self.tensor_keys.event, self.events(stage, next_tensordict))
        return tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        stage = observation_spec[self.tensor_keys.stage]
        observation_spec[self.tensor_keys.event] = Categorical(
            self.num_stages + 1, shape=stage.shape, dtype=torch.long, device=stage.device
        )
        return observation_spec
