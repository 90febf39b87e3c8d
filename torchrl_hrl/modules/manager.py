"""The tabular manager: epsilon-greedy option choice and SMDP Q-learning over (stage, region)."""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import Tensor
from torchrl.envs.utils import ExplorationType, exploration_type

from torchrl_hrl.modules.registry import EXPLORATION, NAVIGATION, NUM_STAGES, OptionRegistry

OPTION_STATE_KEYS = (
    "option",
    "option_start_region",
    "option_start_stage",
    "option_steps",
    "option_return",
)


class TabularManager(TensorDictModuleBase):
    """Chooses options over the task SMDP with a Q-table of shape ``[stages, regions, capacity]``.

    Where the previous option ended (``option_end``, root key after ``step_mdp``) or the episode
    starts (``is_init``) it picks a new option among those the registry makes available in
    ``(stage, region)``: uniformly at random with probability :attr:`epsilon`, else greedily with
    ties broken uniformly at random. Elsewhere the running option and its carried state are kept.
    A region without any option gets its exploration option on the fly, so there is always one.

    Under a non-random exploration type (``set_exploration_type(ExplorationType.DETERMINISTIC)``
    and the like) it acts greedily and avoids exploration options unless nothing else is available.

    The Q-table and the ``episodes`` counter (set by the trainer, it drives epsilon) are buffers.

    Args:
        registry (OptionRegistry): the options and their availability.

    Keyword Args:
        alpha (float): learning rate of :meth:`update`. Defaults to 0.1.
        gamma (float): discount of the manager's SMDP. Defaults to 0.9.
        epsilon_init (float): epsilon at episode 0. Defaults to 0.995.
        epsilon_decay (float): per-episode factor of epsilon. Defaults to 0.95.
        epsilon_min (float): floor of epsilon. Defaults to 0.005.
        reference_update (bool): reproduce the thesis code's update (bootstrap from the intended
            target region, no duration, stage before the option, no terminal); ALGORITHM.md §3.
            Defaults to ``False``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> registry = OptionRegistry(num_regions=4, capacity=16)
        >>> manager = TabularManager(registry)
        >>> td = TensorDict({
        ...     "stage": torch.zeros(2, dtype=torch.long), "region": torch.tensor([0, 3]),
        ...     "is_init": torch.ones(2, 1, dtype=torch.bool),
        ...     "option_end": torch.zeros(2, 1, dtype=torch.bool),
        ...     "option": torch.zeros(2, dtype=torch.long),
        ...     "option_start_region": torch.zeros(2, dtype=torch.long),
        ...     "option_start_stage": torch.zeros(2, dtype=torch.long),
        ...     "option_steps": torch.ones(2, dtype=torch.long),
        ...     "option_return": torch.ones(2)}, batch_size=[2])
        >>> manager(td)["option"]  # the exploration options of regions 0 and 3
        tensor([0, 1])
    """

    q_table: Tensor
    episodes: Tensor

    def __init__(
        self,
        registry: OptionRegistry,
        *,
        alpha: float = 0.1,
        gamma: float = 0.9,
        epsilon_init: float = 0.995,
        epsilon_decay: float = 0.95,
        epsilon_min: float = 0.005,
        reference_update: bool = False,
    ) -> None:
        super().__init__()
        for name, value in (
            ("alpha", alpha),
            ("gamma", gamma),
            ("epsilon_init", epsilon_init),
            ("epsilon_decay", epsilon_decay),
            ("epsilon_min", epsilon_min),
        ):
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {value}.")
        self.registry = registry
        self.alpha = alpha
        self.gamma = gamma
        self.epsilon_init = epsilon_init
        self.epsilon_decay = epsilon_decay
        self.epsilon_min = epsilon_min
        self.reference_update = reference_update
        self.in_keys = ["stage", "region", "is_init", "option_end", *OPTION_STATE_KEYS]
        self.out_keys = list(OPTION_STATE_KEYS)
        self.register_buffer(
            "q_table", torch.zeros(NUM_STAGES, registry.num_regions, registry.capacity)
        )
        self.register_buffer("episodes", torch.zeros((), dtype=torch.long))

    @property
    def epsilon(self) -> float:
        """``max(epsilon_min, epsilon_init * epsilon_decay ** episodes)``."""
        return max(self.epsilon_min, self.epsilon_init * self.epsilon_decay ** int(self.episodes))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        needs_option = tensordict.get("is_init") | tensordict.get("option_end")
        needs_option = needs_option.squeeze(-1)
        if not needs_option.any():
            return tensordict
        stage = tensordict.get("stage")[needs_option]
        region = tensordict.get("region")[needs_option]
        chosen = self._choose(stage, region)
        new_values = (chosen, region, stage, torch.zeros_like(stage), torch.zeros(stage.shape))
        for key, new_value in zip(OPTION_STATE_KEYS, new_values):
            value = tensordict.get(key)
            tensordict.set(key, value.masked_scatter(needs_option, new_value.to(value)))
        return tensordict

    def _choose(self, stage: Tensor, region: Tensor) -> Tensor:
        """Epsilon-greedy (or greedy) options for a flat batch of manager states."""
        self.registry.register_exploration(region)
        # Ids are handed out consecutively: columns past the discovered ones are never available.
        num_options = self.registry.num_options
        available = self.registry.available[stage, region, :num_options]
        greedy = exploration_type() not in (None, ExplorationType.RANDOM)
        if greedy:
            # Exploration options act at random: never pick one when anything else is available.
            trained = available & (self.registry.kind[:num_options] != EXPLORATION)
            available = torch.where(trained.any(-1, keepdim=True), trained, available)
        q_values = self.q_table[stage, region, :num_options].masked_fill(~available, float("-inf"))
        best = available & (q_values == q_values.amax(-1, keepdim=True))
        chosen = _uniform_choice(best)
        if not greedy:
            random_option = _uniform_choice(available)
            explore = torch.rand(stage.shape, device=stage.device) < self.epsilon
            chosen = torch.where(explore, random_option, chosen)
        return chosen

    def update(
        self,
        *,
        stage: Tensor,
        region: Tensor,
        option: Tensor,
        option_return: Tensor,
        duration: Tensor,
        next_stage: Tensor,
        next_region: Tensor,
        terminal: Tensor,
    ) -> Tensor:
        """One SMDP Q-learning step on a batch of completed options; returns their TD errors.

        ``Q[s, o] += alpha * (R + gamma**k * max_{o' available in s'} Q[s', o'] * (1 - terminal)
        - Q[s, o])`` with ``s = (stage, region)`` where the option started, ``R`` its discounted
        return, ``k`` its duration and ``s' = (next_stage, next_region)`` the state it reached.
        Several entries for the same ``(s, o)`` in one batch apply the mean of their TD errors,
        so the result does not depend on the order of the batch.
        """
        if self.reference_update:
            is_navigation = self.registry.kind[option] == NAVIGATION
            next_region = torch.where(is_navigation, self.registry.target[option], next_region)
            next_stage = stage
            duration = torch.ones_like(duration)
            terminal = torch.zeros_like(terminal)
        next_available = self.registry.available[next_stage, next_region]
        next_q = self.q_table[next_stage, next_region].masked_fill(~next_available, float("-inf"))
        next_value = next_q.amax(-1).masked_fill(~next_available.any(-1), 0.0)
        target = option_return + self.gamma**duration * next_value * (~terminal)
        q_flat = self.q_table.view(-1)
        index = (stage * self.registry.num_regions + region) * self.registry.capacity + option
        td_error = target - q_flat[index]
        error_sum = torch.zeros_like(q_flat).index_add_(0, index, td_error)
        count = torch.zeros_like(q_flat).index_add_(0, index, torch.ones_like(td_error))
        q_flat.add_(self.alpha * error_sum / count.clamp_min(1.0))
        return td_error


def completed_options(batch: TensorDictBase) -> TensorDict:
    """The options that ended in a collector batch, as keyword arguments of :meth:`update`.

    Reads the transitions where ``("next", "option_end")`` is set; the terminal flag is the env's
    ``("next", "terminated")`` (no bootstrap after the goal; truncation bootstraps). Typical use:
    ``manager.update(**completed_options(batch))``.
    """
    nxt = batch.get("next")
    ended = nxt.get("option_end").squeeze(-1)
    return TensorDict(
        {
            "stage": nxt.get("option_start_stage")[ended],
            "region": nxt.get("option_start_region")[ended],
            "option": nxt.get("option")[ended],
            "option_return": nxt.get("option_return")[ended],
            "duration": nxt.get("option_steps")[ended],
            "next_stage": nxt.get("stage")[ended],
            "next_region": nxt.get("region")[ended],
            "terminal": nxt.get("terminated").squeeze(-1)[ended],
        },
        batch_size=[int(ended.sum())],
    )


def _uniform_choice(mask: Tensor) -> Tensor:
    """Index of a uniformly random true entry along the last dim of ``mask`` (any row non-empty)."""
    scores = torch.rand(mask.shape, device=mask.device).masked_fill(~mask, -1.0)
    return scores.argmax(-1)
