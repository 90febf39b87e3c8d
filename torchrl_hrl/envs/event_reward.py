"""A reward of one per task event, so an env's sub-goals pay as Key-Door-Treasure's do."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs import Transform

from torchrl_hrl import keys
from torchrl_hrl.keys import SetKeysMixin


class EventReward(SetKeysMixin, Transform):
    """Replaces the step's ``reward`` by ``scale`` where ``event`` is non-zero, else 0.

    The manager learns which options pay from the env reward. Key-Door-Treasure pays +1 for the
    key, the door and the goal, so every stage of its task MDP has a reward to learn towards;
    MiniGrid pays only at the goal (``1 - 0.9 * steps / max_steps``), so until the first goal
    the manager's values are all zero and it picks options at random. Appended after
    :class:`~torchrl_hrl.envs.StageEvents` (which reads the env's reward for its goal rule),
    this gives any env the Key-Door-Treasure reward: one per sub-goal entered and one at the
    goal. A flat agent on the same env stack sees the same reward.

    Args:
        scale: the reward of one event.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_hrl.envs import EventReward
        >>> step = TensorDict({"event": torch.tensor([0, 1, 3]),
        ...                    "reward": torch.zeros(3, 1)}, batch_size=[3])
        >>> EventReward()._call(step)["reward"].squeeze(-1)
        tensor([0., 1., 1.])
    """

    @dataclass
    class _AcceptedKeys:
        """Keys of :class:`EventReward` (change with ``set_keys``): reads ``event``, writes
        ``reward``."""

        event: NestedKey = keys.EVENT
        reward: NestedKey = keys.REWARD

    def __init__(self, scale: float = 1.0) -> None:
        if not isinstance(scale, (int, float)) or not torch.isfinite(torch.tensor(scale)):
            raise ValueError(f"scale must be a finite number, got {scale!r}")
        super().__init__()
        self.scale = float(scale)
        self._keys_changed()

    def _keys_changed(self) -> None:
        k = self.tensor_keys
        self.in_keys = [k.event]
        self.out_keys = [k.reward]

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        k = self.tensor_keys
        reward = next_tensordict.get(k.reward)
        event = next_tensordict.get(k.event).reshape(reward.shape)
        next_tensordict.set(k.reward, (event != 0).to(reward.dtype) * self.scale)
        return next_tensordict
