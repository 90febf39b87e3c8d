"""The worker-MDP reward of an option's outcome.

One function, :func:`option_outcome`, serves the reward of the acted option
(:class:`WorkerReward`, on collected batches) and relabelling (an option segment re-read as a
segment of another option), so both always agree.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import Tensor

from torchrl_hrl import keys
from torchrl_hrl.errors import check_finite, require_keys
from torchrl_hrl.keys import SetKeysMixin
from torchrl_hrl.options.registry import NAVIGATION, TASK, OptionRegistry


@dataclass(frozen=True)
class OptionRewards:
    """End bonuses of an option (the thesis code's values, docs/METHOD.md §4).

    Attributes:
        success (float): a navigation option reached its target region.
        wrong_region (float): an option left its region anywhere else.
        task_success (float): a task option caused the event it aims for.
    """

    success: float = 0.8
    wrong_region: float = -0.1
    task_success: float = 1.0


DEFAULT_OPTION_REWARDS = OptionRewards()


def option_outcome(
    *,
    kind: Tensor,
    target: Tensor,
    start_region: Tensor,
    next_region: Tensor,
    event: Tensor,
    ended: Tensor,
    rewards: OptionRewards = DEFAULT_OPTION_REWARDS,
) -> Tensor:
    """End bonus of options ``(kind, target)`` for transitions ``start_region -> next_region``.

    Navigation options earn ``rewards.success`` on entering their target region and
    ``rewards.wrong_region`` on entering any other one; task options earn ``rewards.task_success``
    when ``event`` is their target event and ``rewards.wrong_region`` when they leave their region
    without it; exploration options earn nothing (they are never trained). The bonus is zero
    where ``ended`` is false. All tensors broadcast together; the result is float32.

    Examples:
        >>> import torch
        >>> from torchrl_hrl.options import option_outcome
        >>> option_outcome(kind=torch.tensor([1, 1, 2]), target=torch.tensor([1, 1, 1]),
        ...     start_region=torch.tensor([0, 0, 0]), next_region=torch.tensor([1, 2, 0]),
        ...     event=torch.tensor([0, 0, 1]), ended=torch.tensor([True, True, True]))
        tensor([ 0.8000, -0.1000,  1.0000])
    """
    left = next_region != start_region
    wrong = torch.where(left, rewards.wrong_region, 0.0)
    navigation = torch.where(next_region == target, rewards.success, wrong)
    task = torch.where(event == target, rewards.task_success, wrong)
    bonus = torch.where(kind == NAVIGATION, navigation, torch.where(kind == TASK, task, 0.0))
    return torch.where(ended, bonus, 0.0).to(torch.float32)


class WorkerReward(SetKeysMixin, TensorDictModuleBase):
    """Writes the worker-MDP reward ``("next", worker_reward)`` ``[*B, 1]`` of a collected batch.

    It is :func:`option_outcome` of the running option (its kind and target read from the
    registry) plus the step's own penalty: the negative part of the env reward (e.g. a wall
    bump). The positive part is the task's pay for a sub-goal, which the option's end bonus
    replaces; it is not the event count (``ProgressReward`` pays nothing for a sub-goal
    reached again, MiniGrid's own reward less than 1 at the goal), so it is not subtracted. It
    runs on the learner because it reads the registry; the env side only ends options
    (:class:`~torchrl_hrl.options.OptionTermination`). A nan or inf reward raises
    :class:`~torchrl_hrl.errors.NonFiniteUpdateError` before anything learns from it; a batch
    without one of its keys :class:`~torchrl_hrl.errors.MissingKeysError` naming them.

    Args:
        registry (OptionRegistry): the options.

    Keyword Args:
        rewards (OptionRewards): the end bonuses. Defaults to ``OptionRewards()``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_hrl.options import OptionRegistry, WorkerReward
        >>> registry = OptionRegistry(num_regions=4, capacity=16)
        >>> nav = registry.register_navigation(torch.tensor([0]), torch.tensor([1]))
        >>> batch = TensorDict({"option": nav, "option_start_region": torch.tensor([0]),
        ...     "next": {"region": torch.tensor([1]), "event": torch.tensor([0]),
        ...              "reward": torch.tensor([[0.0]]),
        ...              "option_end": torch.tensor([[True]])}}, [1])
        >>> WorkerReward(registry)(batch)["next", "worker_reward"]
        tensor([[0.8000]])
    """

    @dataclass
    class _AcceptedKeys:
        """Keys of :class:`WorkerReward` (change with ``set_keys``): ``option`` and
        ``option_start_region`` at the root; ``region``, ``event``, ``reward``, ``option_end``
        read in ``"next"``; ``worker_reward`` written in ``"next"``."""

        option: NestedKey = keys.OPTION
        option_start_region: NestedKey = keys.OPTION_START_REGION
        region: NestedKey = keys.REGION
        event: NestedKey = keys.EVENT
        reward: NestedKey = keys.REWARD
        option_end: NestedKey = keys.OPTION_END
        worker_reward: NestedKey = keys.WORKER_REWARD

    def __init__(
        self, registry: OptionRegistry, *, rewards: OptionRewards = DEFAULT_OPTION_REWARDS
    ) -> None:
        super().__init__()
        self.registry = registry
        self.rewards = rewards
        self._keys_changed()

    def _keys_changed(self) -> None:
        k = self.tensor_keys
        self.in_keys = [
            k.option,
            k.option_start_region,
            *(("next", key) for key in (k.region, k.event, k.reward, k.option_end)),
        ]
        self.out_keys = [("next", k.worker_reward)]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        k = self.tensor_keys
        option, start_region, next_region, event, reward, ended = require_keys(
            tensordict, self.in_keys, "WorkerReward", keys.WHERE_KEYS_COME_FROM
        )
        reward = reward.squeeze(-1)
        bonus = option_outcome(
            kind=self.registry.kind[option],
            target=self.registry.target[option],
            start_region=start_region,
            next_region=next_region,
            event=event,
            ended=ended.squeeze(-1),
            rewards=self.rewards,
        )
        penalty = reward.clamp(max=0.0)
        worker_reward = bonus + penalty
        check_finite("worker reward", ("env reward", reward), ("worker reward", worker_reward))
        tensordict.set(("next", k.worker_reward), worker_reward.unsqueeze(-1))
        return tensordict
