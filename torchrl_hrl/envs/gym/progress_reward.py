"""A reward of one per new sub-goal and at the goal, so an env's sub-goals pay as
Key-Door-Treasure's do."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs import Transform

from torchrl_hrl import keys
from torchrl_hrl.keys import SetKeysMixin


class ProgressReward(SetKeysMixin, Transform):
    """Replaces the step's ``reward`` by ``scale`` where the episode's progress reached a new
    high or the goal event happened, else 0.

    The manager learns which options pay from the env reward. Key-Door-Treasure pays +1 for the
    key, the door and the goal, so every stage of its task MDP has a reward to learn towards;
    MiniGrid pays only at the goal (``1 - 0.9 * steps / max_steps``), so until the first goal
    the manager's values are all zero and it picks options at random. This gives any env the
    Key-Door-Treasure reward. It pays for ``progress`` (a count of sub-goals that never goes
    down in an episode) rising, not for every task event: where a sub-goal can be undone
    (MiniGrid's key can be dropped), paying each event would pay a drop-and-pick-up loop
    forever. Append it after :class:`~torchrl_hrl.envs.gym.StageEvents`, which reads the env's own
    reward for its goal rule. A flat agent on the same env stack sees the same reward.

    Args:
        goal_event: the event code of the goal (``StageEvents.goal_event``).
        scale: the reward of one sub-goal.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_hrl.envs.gym import ProgressReward
        >>> step = TensorDict({"progress": torch.tensor([0, 1, 1, 2]), "next": {
        ...     "progress": torch.tensor([1, 1, 1, 2]), "event": torch.tensor([1, 0, 1, 3]),
        ...     "reward": torch.zeros(4, 1)}}, batch_size=[4])
        >>> ProgressReward(goal_event=3)._step(step, step["next"])["reward"].squeeze(-1)
        tensor([1., 0., 0., 1.])
    """

    @dataclass
    class _AcceptedKeys:
        """Keys of :class:`ProgressReward` (change with ``set_keys``): reads ``progress`` (root
        and ``"next"``) and ``event``, writes ``reward``."""

        progress: NestedKey = keys.PROGRESS
        event: NestedKey = keys.EVENT
        reward: NestedKey = keys.REWARD

    def __init__(self, goal_event: int, *, scale: float = 1.0) -> None:
        if not isinstance(goal_event, int) or goal_event < 1:
            raise ValueError(f"goal_event must be a positive integer, got {goal_event!r}")
        if not isinstance(scale, (int, float)) or not torch.isfinite(torch.tensor(scale)):
            raise ValueError(f"scale must be a finite number, got {scale!r}")
        super().__init__()
        self.goal_event = goal_event
        self.scale = float(scale)
        self._keys_changed()

    def _keys_changed(self) -> None:
        k = self.tensor_keys
        self.in_keys = [k.progress, k.event]
        self.out_keys = [k.reward]

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        k = self.tensor_keys
        reward = next_tensordict.get(k.reward)
        rose = next_tensordict.get(k.progress) > tensordict.get(k.progress)
        goal = next_tensordict.get(k.event) == self.goal_event
        paid = (rose | goal).reshape(reward.shape)
        next_tensordict.set(k.reward, paid.to(reward.dtype) * self.scale)
        return next_tensordict
