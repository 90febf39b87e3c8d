"""Self-Imitation Learning loss (Oh et al. 2018) as a TorchRL ``LossModule``."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import (
    ProbabilisticTensorDictSequential,
    TensorDictModule,
    composite_lp_aggregate,
    dispatch,
    set_composite_lp_aggregate,
)
from tensordict.utils import NestedKey
from torchrl.objectives.common import LossModule

from torchrl_hrl import keys
from torchrl_hrl.errors import check_finite, require_keys

_REDUCTIONS = ("none", "mean", "sum")


class SILLoss(LossModule):
    """Self-Imitation Learning: imitate the stored actions whose return beat the critic.

    With ``R`` the discounted return stored with a transition and ``V(s)`` the critic's
    estimate, only the clipped advantage ``A+ = max(R - V(s), 0)`` is used:

    - ``loss_sil_policy = -log pi(a|s) * A+`` with ``A+`` detached, so it trains the actor only;
    - ``loss_sil_value = value_coeff * 0.5 * A+ ** 2``, which trains the critic only;
    - ``loss_entropy = -entropy_coeff * H(pi(.|s))`` when ``entropy_coeff > 0``.

    Transitions whose return fell short of ``V(s)`` contribute nothing (zero loss and zero
    gradient). The importance weights written by a prioritised sampler
    (``priority_weight``) weight every term; ``"mean"`` is then the weighted mean
    ``sum(w * l) / sum(w)``, as in TorchRL's own losses. The output also carries the
    detached new priorities ``A+`` (shape of the batch) for
    ``buffer.update_priority(sample["index"], out["priority"])``, the fraction of samples
    with a positive advantage and the mean clipped advantage. A nan or inf return or priority
    raises :class:`~torchrl_hrl.errors.NonFiniteUpdateError` naming it; a sample without one
    of the keys it reads :class:`~torchrl_hrl.errors.MissingKeysError` naming them.

    The actor and critic are ordinary TorchRL modules: an option-indexed network simply
    lists ``"option"`` among its ``in_keys``.

    Args:
        actor_network (ProbabilisticTensorDictSequential): the policy; must give a
            distribution with ``get_dist``.
        critic_network (TensorDictModule): the state-value network writing ``state_value``.

    Keyword Args:
        policy_coeff (float): weight of the policy term. Defaults to ``1.0``.
        value_coeff (float): weight of the value term. Defaults to ``0.01`` (Oh et al.).
        entropy_coeff (float): weight of the entropy bonus; ``0`` drops the term.
            Defaults to ``0.0``.
        reduction (str): ``"none"``, ``"mean"`` or ``"sum"``. Defaults to ``"mean"``.
        use_prioritized_weights (bool or "auto"): ``"auto"`` (default) and ``True`` apply
            the importance weights when the input holds them; ``False`` ignores them.
        functional (bool): isolate the network parameters as TorchRL losses do.
            Defaults to ``True``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictModule
        >>> from torchrl.modules import ProbabilisticActor, ValueOperator
        >>> from torch.distributions import Categorical
        >>> from torchrl_hrl.objectives import SILLoss
        >>> actor = ProbabilisticActor(
        ...     TensorDictModule(torch.nn.Linear(3, 4), ["obs"], ["logits"]),
        ...     in_keys=["logits"], distribution_class=Categorical, return_log_prob=True)
        >>> critic = ValueOperator(torch.nn.Linear(3, 1), in_keys=["obs"])
        >>> loss = SILLoss(actor, critic)
        >>> data = TensorDict({
        ...     "obs": torch.randn(5, 3),
        ...     "action": torch.randint(4, (5,)),
        ...     "sil_return": torch.randn(5, 1),
        ... }, [5])
        >>> out = loss(data)
        >>> (out["loss_sil_policy"] + out["loss_sil_value"]).backward()
        >>> out["priority"].shape
        torch.Size([5])
    """

    @dataclass
    class _AcceptedKeys:
        """Tensordict keys read and written by :class:`SILLoss` (change with ``set_keys``).

        Attributes:
            action (NestedKey): the stored action. Defaults to ``"action"``.
            sample_log_prob (NestedKey): the log-probability key of the actor;
                ``"sample_log_prob"`` or ``"action_log_prob"`` as TorchRL names it.
            sil_return (NestedKey): the stored discounted return ``R``, shaped like the
                critic output (``[*B, 1]``). Defaults to ``"sil_return"``.
            value (NestedKey): the critic output. Defaults to ``"state_value"``.
            priority_weight (NestedKey): importance weights written by TorchRL's
                ``PrioritizedSampler`` (and by ours). Defaults to ``"priority_weight"``.
        """

        action: NestedKey = keys.ACTION
        sample_log_prob: NestedKey | None = None
        sil_return: NestedKey = keys.SIL_RETURN
        value: NestedKey = keys.STATE_VALUE
        priority_weight: NestedKey = "priority_weight"

        def __post_init__(self):
            if self.sample_log_prob is None:
                if composite_lp_aggregate(nowarn=True):
                    self.sample_log_prob = "sample_log_prob"
                else:
                    self.sample_log_prob = "action_log_prob"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    actor_network: TensorDictModule
    critic_network: TensorDictModule
    actor_network_params: TensorDictParams | None
    critic_network_params: TensorDictParams | None
    target_actor_network_params: TensorDictParams | None
    target_critic_network_params: TensorDictParams | None

    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        critic_network: TensorDictModule,
        *,
        policy_coeff: float = 1.0,
        value_coeff: float = 0.01,
        entropy_coeff: float = 0.0,
        reduction: str = "mean",
        use_prioritized_weights: bool | str = "auto",
        functional: bool = True,
    ) -> None:
        if reduction not in _REDUCTIONS:
            raise ValueError(f"reduction must be one of {_REDUCTIONS}, got {reduction!r}.")
        if not (isinstance(use_prioritized_weights, bool) or use_prioritized_weights == "auto"):
            raise ValueError(
                "use_prioritized_weights must be True, False or 'auto', "
                f"got {use_prioritized_weights!r}."
            )
        for name, coeff in (
            ("policy_coeff", policy_coeff),
            ("value_coeff", value_coeff),
            ("entropy_coeff", entropy_coeff),
        ):
            if coeff < 0:
                raise ValueError(f"{name} must be non-negative, got {coeff}.")
        self._functional = functional
        super().__init__()
        if functional:
            self.convert_to_functional(actor_network, "actor_network")
            self.convert_to_functional(critic_network, "critic_network")
        else:
            self.actor_network = actor_network
            self.critic_network = critic_network
        self.reduction = reduction
        self.use_prioritized_weights = use_prioritized_weights
        self.register_coeff_buffer("policy_coeff", float(policy_coeff))
        self.register_coeff_buffer("value_coeff", float(value_coeff))
        self.register_coeff_buffer("entropy_coeff", float(entropy_coeff))
        self.set_keys(
            sample_log_prob=self.actor_network.log_prob_keys[0],
            action=self.actor_network.dist_sample_keys[0],
        )

    @property
    def functional(self) -> bool:
        return self._functional

    @property
    def in_keys(self) -> list[NestedKey]:
        keys = {
            self.tensor_keys.action,
            self.tensor_keys.sil_return,
            *self.actor_network.in_keys,
            *self.critic_network.in_keys,
        }
        return list(keys)

    @property
    def out_keys(self) -> list[str]:
        losses = ["loss_sil_policy", "loss_sil_value"]
        if self.entropy_coeff > 0:
            losses.append("loss_entropy")
        return [*losses, "priority", "positive_advantage_fraction", "clipped_advantage_mean"]

    @property
    def _inputs(self) -> list[NestedKey]:
        """What the actor and the critic read."""
        return list(dict.fromkeys([*self.actor_network.in_keys, *self.critic_network.in_keys]))

    def _params(self, name: str):
        """Puts the loss's copy of a network's parameters in place (functional mode)."""
        if not self.functional:
            return contextlib.nullcontext()
        network = getattr(self, name)
        return getattr(self, f"{name}_params").to_module(network, preserve_module_state=False)

    @set_composite_lp_aggregate(False)
    def _policy(
        self, inputs: TensorDictBase, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.distributions.Distribution]:
        """Log-probability of the stored actions (shape [*B]) and the policy's distribution."""
        if action.requires_grad:
            raise RuntimeError(f"tensordict stored {self.tensor_keys.action} requires grad.")
        with self._params("actor_network"):
            dist = self.actor_network.get_dist(inputs)
        return dist.log_prob(action), dist

    def _state_value(self, inputs: TensorDictBase) -> torch.Tensor:
        with self._params("critic_network"):
            return self.critic_network(inputs).get(self.tensor_keys.value)

    @dispatch()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        sil_return, action = require_keys(
            tensordict,
            list(
                dict.fromkeys([self.tensor_keys.sil_return, self.tensor_keys.action, *self._inputs])
            ),
            "SILLoss",
            "Sample it from the SIL buffer that OptionSegmentRelabeler fills (sil_return: the "
            "relabeller; the rest: what the actor and the critic read).",
        )[:2]
        # One shallow selection of what the networks read: they write their outputs into it,
        # not into the caller's data.
        inputs = tensordict.select(*self._inputs)
        state_value = self._state_value(inputs)
        if sil_return.shape != state_value.shape:
            raise ValueError(
                f"{self.tensor_keys.sil_return!r} must have the critic output's shape "
                f"{tuple(state_value.shape)}, got {tuple(sil_return.shape)}."
            )
        clipped_advantage = (sil_return - state_value).clamp_min(0.0).squeeze(-1)
        # a non-finite priority would be kept by the buffer and skew every later sample
        check_finite("sil update", ("return", sil_return), ("priority", clipped_advantage))
        log_prob, dist = self._policy(inputs, action)
        weights = None
        if self.use_prioritized_weights:
            weights = tensordict.get(self.tensor_keys.priority_weight, None)
        advantage = clipped_advantage.detach()
        losses = {
            "loss_sil_policy": -self.policy_coeff * log_prob * advantage,
            "loss_sil_value": self.value_coeff * 0.5 * clipped_advantage.pow(2),
        }
        if self.entropy_coeff > 0:
            losses["loss_entropy"] = -self.entropy_coeff * dist.entropy()
        out = {name: self._reduce_loss(value, weights=weights) for name, value in losses.items()}
        out["priority"] = advantage
        out["positive_advantage_fraction"] = (advantage > 0).float().mean()
        out["clipped_advantage_mean"] = advantage.mean()
        self._clear_weakrefs(tensordict, "actor_network_params", "critic_network_params")
        return TensorDict(out, batch_size=[])
