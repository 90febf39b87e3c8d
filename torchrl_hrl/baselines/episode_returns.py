"""Whole episodes' discounted returns, for self-imitation on a flat agent.

SIL imitates the actions of episodes that did better than the critic expected, so each stored
transition needs its Monte-Carlo return, which is known only once its episode has ended, often
several collector batches later. torchrl's ``Reward2GoTransform`` computes the same figure but
needs whole trajectories in one ``extend``; :class:`EpisodeReturns` keeps each grid's running
episode in a ``[B, max_steps]`` staging table (one row per grid, indexed by the step inside the
episode) and hands out an episode's transitions, with their returns, at its last step.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from tensordict import NestedKey, TensorDictBase
from torchrl.objectives.value.functional import reward2go

from torchrl_hrl import keys
from torchrl_hrl.keys import SetKeysMixin

_REWARD = "_reward"  # the staging table's copy of ("next", "reward")


class EpisodeReturns(SetKeysMixin):
    """Turns ``[B, T]`` collector batches into the transitions of the episodes that ended in
    them, each with its discounted return ``sum_k gamma^k r_{t+k}`` to the episode's end
    (``sil_return``, shaped ``[N, 1]``). An episode cut by the time limit gets the return of
    the steps it took, a lower bound, which is all SIL needs.

    Args:
        stored_keys: the entries of each transition kept for the losses (the actor's inputs
            and the action).

    Keyword Args:
        gamma: the discount.
        max_steps: the longest episode (the env's time limit); a longer one raises.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_hrl.baselines import EpisodeReturns
        >>> returns = EpisodeReturns(["action"], gamma=0.5, max_steps=4)
        >>> batch = TensorDict({
        ...     "action": torch.tensor([[0, 1, 2]]),
        ...     "next": {
        ...         "reward": torch.tensor([[[0.0], [0.0], [1.0]]]),
        ...         "done": torch.tensor([[[False], [False], [True]]]),
        ...         "elapsed_steps": torch.tensor([[1, 2, 3]]),
        ...     },
        ... }, [1, 3])
        >>> returns(batch)["sil_return"].squeeze(-1)
        tensor([0.2500, 0.5000, 1.0000])
    """

    @dataclass
    class _AcceptedKeys:
        """Keys read and written (change with ``set_keys``).

        Attributes:
            reward: the env reward. Defaults to ``("next", "reward")``.
            done: the episode's end. Defaults to ``("next", "done")``.
            elapsed_steps: steps of the episode after the transition. Defaults to
                ``("next", "elapsed_steps")``.
            sil_return: the return written. Defaults to ``"sil_return"``.
        """

        reward: NestedKey = ("next", keys.REWARD)
        done: NestedKey = ("next", keys.DONE)
        elapsed_steps: NestedKey = ("next", keys.ELAPSED_STEPS)
        sil_return: NestedKey = keys.SIL_RETURN

    def __init__(self, stored_keys: Sequence[NestedKey], *, gamma: float, max_steps: int) -> None:
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {gamma}.")
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}.")
        self.stored_keys = list(stored_keys)
        self.gamma = gamma
        self.max_steps = max_steps
        self.staging: TensorDictBase | None = None  # [B, max_steps], built from the first batch

    def __call__(self, batch: TensorDictBase) -> TensorDictBase:
        """The finished episodes' transitions of ``batch`` (``[B, T]``), time step by time
        step, as one ``[N]`` tensordict (``N = 0`` when none ended)."""
        k = self.tensor_keys
        num_grids, length = batch.shape
        stored = batch.select(*self.stored_keys)
        stored.set(_REWARD, batch.get(k.reward).float())
        done = batch.get(k.done).reshape(num_grids, length)
        position = batch.get(k.elapsed_steps).reshape(num_grids, length) - 1
        if bool((position >= self.max_steps).any()):
            raise ValueError(
                f"an episode ran over max_steps={self.max_steps} steps (set it to the env's time "
                "limit)"
            )
        if self.staging is None or self.staging.shape[0] != num_grids:
            self.staging = stored[:, :1].expand(num_grids, self.max_steps).clone().zero_()
        rows = torch.arange(num_grids, device=batch.device)
        finished = []
        for t in range(length):
            self.staging[rows, position[:, t]] = stored[:, t]
            ended = done[:, t].nonzero().squeeze(-1)
            if ended.numel():
                finished.append(self._episodes(ended, position[ended, t] + 1))
        if not finished:
            return (
                stored[:, :0]
                .reshape(0)
                .exclude(_REWARD)
                .set(k.sil_return, torch.zeros(0, 1, device=batch.device))
            )
        return torch.cat(finished)

    def _episodes(self, grids: torch.Tensor, lengths: torch.Tensor) -> TensorDictBase:
        """The staged steps of the episodes on ``grids``, which have ``lengths`` steps."""
        episodes = self.staging[grids]
        steps = torch.arange(self.max_steps, device=grids.device)
        valid = steps < lengths[:, None]  # [E, max_steps]
        reward = episodes.get(_REWARD) * valid[..., None]
        last = (steps == lengths[:, None] - 1)[..., None]
        returns = reward2go(reward, last, self.gamma)
        out = episodes[valid].exclude(_REWARD)
        out.set(self.tensor_keys.sil_return, returns[valid])
        return out

    def reset(self) -> None:
        """Forget the running episodes (a resumed run that starts fresh ones)."""
        self.staging = None

    def state_dict(self) -> dict:
        return {"staging": None if self.staging is None else self.staging.clone()}

    def load_state_dict(self, state: dict) -> None:
        staging = state["staging"]
        self.staging = None if staging is None else staging.clone()
