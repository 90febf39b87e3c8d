"""A transform running the options' clock: discovery, termination, return, worker reward."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Binary, Composite, Unbounded
from torchrl.envs import Transform

from torchrl_hrl.modules.manager import OPTION_STATE_KEYS
from torchrl_hrl.modules.option_rewards import (
    DEFAULT_OPTION_REWARDS,
    OptionRewards,
    option_outcome,
)
from torchrl_hrl.modules.registry import OptionRegistry


class OptionTermination(Transform):
    """Ends options and writes the worker MDP into ``"next"`` on every env step.

    It reads the running option's state at the root (written by the manager) and the step's
    outcome in ``"next"`` (``region``, ``stage``, ``event``, ``reward``, ``done``,
    ``terminated``). It feeds every transition to ``registry.observe``, so options are
    discovered as they happen, and writes in ``"next"``:

    - ``option``, ``option_start_region``, ``option_start_stage``: copied from the root;
    - ``option_steps``: one more; ``option_return``: plus ``gamma ** option_steps * reward``;
    - ``option_end`` ``[*B, 1]``: the region changed, a task event happened, the option ran
      ``max_steps`` steps or the episode ended;
    - ``option_terminated`` ``[*B, 1]``: the option ended by its outcome (region change, event)
      or at the goal, i.e. not by its step limit or an env truncation alone: no bootstrap;
    - ``worker_reward`` ``[*B, 1]``: :func:`~torchrl_hrl.modules.option_outcome` plus the step's own
      penalty (env reward minus its task-event part).

    On reset it writes ``option_end=True`` (no option is running), ``option_terminated=False`` and
    ``worker_reward=0``. Append it after the compression and the policy's primer.

    Args:
        registry (OptionRegistry): the options; grown on every step.

    Keyword Args:
        max_steps (int): step limit of an option. Defaults to 6 (thesis).
        gamma (float): the manager's discount used in ``option_return``. Defaults to 0.9.
        rewards (OptionRewards): the end bonuses. Defaults to ``OptionRewards()``.

    Examples:
        >>> from torchrl.envs import Compose, InitTracker, TransformedEnv
        >>> from torchrl_hrl.envs import KeyDoorTreasureEnv, RegionCompression
        >>> from torchrl_hrl.modules import OptionRegistry, option_state_primer
        >>> registry = OptionRegistry(num_regions=4, capacity=32)
        >>> env = TransformedEnv(KeyDoorTreasureEnv(size=8, batch_size=(2,)), Compose(
        ...     RegionCompression(size=8, region_size=4), InitTracker(),
        ...     option_state_primer(batch_size=(2,)), OptionTermination(registry)))
        >>> env.rand_step(env.reset())["next", "option_steps"]
        tensor([1, 1])
    """

    def __init__(
        self,
        registry: OptionRegistry,
        *,
        max_steps: int = 6,
        gamma: float = 0.9,
        rewards: OptionRewards = DEFAULT_OPTION_REWARDS,
    ) -> None:
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}.")
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must lie in [0, 1], got {gamma}.")
        super().__init__(
            in_keys=["region", "stage", *OPTION_STATE_KEYS],
            out_keys=[*OPTION_STATE_KEYS, "option_end", "option_terminated", "worker_reward"],
        )
        self.registry = registry
        self.max_steps = max_steps
        self.gamma = gamma
        self.rewards = rewards

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        region, next_region = tensordict.get("region"), next_tensordict.get("region")
        event = next_tensordict.get("event")
        self.registry.observe(region, next_region, tensordict.get("stage"), event)

        option = tensordict.get("option")
        start_region = tensordict.get("option_start_region")
        steps = tensordict.get("option_steps")
        reward = next_tensordict.get("reward").squeeze(-1)
        terminated = next_tensordict.get("terminated").squeeze(-1)
        done = next_tensordict.get("done").squeeze(-1)

        by_outcome = (next_region != region) | (event > 0) | terminated
        ended = by_outcome | done | (steps + 1 >= self.max_steps)
        bonus = option_outcome(
            kind=self.registry.kind[option],
            target=self.registry.target[option],
            start_region=start_region,
            next_region=next_region,
            event=event,
            ended=ended,
            rewards=self.rewards,
        )
        penalty = reward - (event > 0).to(reward.dtype)

        next_tensordict.set("option", option)
        next_tensordict.set("option_start_region", start_region)
        next_tensordict.set("option_start_stage", tensordict.get("option_start_stage"))
        next_tensordict.set("option_steps", steps + 1)
        next_tensordict.set(
            "option_return", tensordict.get("option_return") + self.gamma**steps * reward
        )
        next_tensordict.set("option_end", ended.unsqueeze(-1))
        next_tensordict.set("option_terminated", by_outcome.unsqueeze(-1))
        next_tensordict.set("worker_reward", (bonus + penalty).unsqueeze(-1))
        return next_tensordict

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        shape = (*tensordict_reset.batch_size, 1)
        device = tensordict_reset.device
        tensordict_reset.set("option_end", torch.ones(shape, dtype=torch.bool, device=device))
        tensordict_reset.set(
            "option_terminated", torch.zeros(shape, dtype=torch.bool, device=device)
        )
        tensordict_reset.set("worker_reward", torch.zeros(shape, device=device))
        return tensordict_reset

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Applies the step logic to a stored transition ``tensordict`` (root and ``"next"``)."""
        self._step(tensordict, tensordict.get("next"))
        return tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        shape = (*observation_spec.shape, 1)
        device = observation_spec.device
        observation_spec["option_end"] = Binary(shape=shape, dtype=torch.bool, device=device)
        observation_spec["option_terminated"] = Binary(shape=shape, dtype=torch.bool, device=device)
        observation_spec["worker_reward"] = Unbounded(shape=shape, device=device)
        return observation_spec
