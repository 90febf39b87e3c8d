"""The worker-MDP reward of an option's outcome.

One function serves acting (:class:`~torchrl_hrl.modules.OptionTermination`) and relabelling
(an option segment re-read as a segment of another option), so both always agree.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from torchrl_hrl.modules.registry import NAVIGATION, TASK


@dataclass(frozen=True)
class OptionRewards:
    """End bonuses of an option (reference code values, ALGORITHM.md §4).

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
