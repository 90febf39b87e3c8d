"""Option segments of a ``[B, T]`` batch: where each ends and its discounted returns."""

from __future__ import annotations

import torch
from torch import Tensor
from torchrl.objectives.value.functional import reward2go


def steps_to_segment_end(end: Tensor) -> Tensor:
    """Steps from each position to the end of its segment along the last dim (0 at the end).

    ``end`` (bool, ``[*B, T]``) marks the last step of every segment. Positions after the last
    end of a row belong to no finished segment and get ``T`` or more.

    Examples:
        >>> import torch
        >>> from torchrl_hrl.data.segments import steps_to_segment_end
        >>> steps_to_segment_end(torch.tensor([[False, True, False, False, True, False]]))
        tensor([[1, 0, 2, 1, 0, 7]])
    """
    length = end.shape[-1]
    position = torch.arange(length, device=end.device).expand_as(end)
    end_position = torch.where(end, position, 2 * length)
    next_end = end_position.flip(-1).cummin(-1).values.flip(-1)
    return next_end - position


def segment_returns(reward: Tensor, end: Tensor, gamma: float) -> Tensor:
    """Discounted return from each step to the end of its segment, ``G_t = r_t + gamma G_{t+1}``.

    ``reward`` (float) and ``end`` (bool) are ``[*B, T]``; the return is cut after every
    ``end`` (no bootstrap: SIL imitates what was actually obtained). TorchRL's vectorised
    ``reward2go`` does the work; steps after a row's last end sum to the row's last step.

    Examples:
        >>> import torch
        >>> from torchrl_hrl.data.segments import segment_returns
        >>> reward = torch.tensor([[1.0, 1.0, 2.0, 0.0]])
        >>> segment_returns(reward, torch.tensor([[False, True, False, True]]), gamma=0.5)
        tensor([[1.5000, 1.0000, 2.0000, 0.0000]])
    """
    if reward.shape != end.shape:
        raise ValueError(
            f"reward and end must have the same shape, got {tuple(reward.shape)} and "
            f"{tuple(end.shape)}."
        )
    return reward2go(reward.unsqueeze(-1), end.unsqueeze(-1), gamma, time_dim=-2).squeeze(-1)
