"""Off-policy critic loss on (relabelled) worker-MDP transitions."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule, dispatch
from tensordict.utils import NestedKey
from torchrl.objectives.common import LossModule
from torchrl.objectives.utils import ValueEstimators, dispatch_value_estimator, distance_loss

from torchrl_hrl import keys
from torchrl_hrl.errors import require_keys

_REDUCTIONS = ("none", "mean", "sum")
_LOSS_FUNCTIONS = ("l1", "l2", "smooth_l1")


class RelabeledValueLoss(LossModule):
    """Regresses the worker critic on TD targets built from replayed transitions.

    Relabelled transitions were never acted on by the option they are written for, so the
    on-policy A2C critic never sees them; this loss lets the critic learn from them too.
    Targets come from TorchRL's value estimators: TD(0) by default, TD(lambda) when
    ``critic_lambda`` is given (TD(lambda) reads the last batch dimension as time, so feed it
    time-contiguous ``[*B, T]`` data, not a shuffled replay sample). The worker MDP ends an
    episode where the option ends: ``("next", "option_end")`` is the done flag and
    ``("next", "option_terminated")`` the no-bootstrap flag. The critic is evaluated on
    ``"next"`` with ``("next", "option")``, which a relabelled transition carries with the
    rewritten option id. A sample without one of the keys it reads raises
    :class:`~torchrl_hrl.errors.MissingKeysError` naming them.

    Args:
        critic_network (TensorDictModule): the state-value network writing ``state_value``.

    Keyword Args:
        gamma (float): discount of the worker MDP. Defaults to ``0.9``, the recipe's
            ``loss.gamma``.
        critic_lambda (float, optional): use TD(lambda) with this lambda instead of TD(0).
        delay_value (bool): bootstrap from a target copy of the critic, updated by a TorchRL
            target-net updater (``SoftUpdate``/``HardUpdate``). Defaults to ``False``.
        loss_function (str): ``"l2"`` (default, the MSE), ``"l1"`` or ``"smooth_l1"``.
        reduction (str): ``"none"``, ``"mean"`` or ``"sum"``. Defaults to ``"mean"``.
        use_prioritized_weights (bool or "auto"): apply ``priority_weight`` from a
            prioritised sampler when present (``"auto"``, the default, or ``True``).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.modules import ValueOperator
        >>> from torchrl_hrl.objectives import RelabeledValueLoss
        >>> critic = ValueOperator(torch.nn.Linear(3, 1), in_keys=["obs"])
        >>> loss = RelabeledValueLoss(critic, gamma=0.9)
        >>> data = TensorDict({
        ...     "obs": torch.randn(4, 3),
        ...     "next": {
        ...         "obs": torch.randn(4, 3),
        ...         "worker_reward": torch.randn(4, 1),
        ...         "option_end": torch.ones(4, 1, dtype=torch.bool),
        ...         "option_terminated": torch.zeros(4, 1, dtype=torch.bool),
        ...     },
        ... }, [4])
        >>> loss(data)["loss_value"].backward()
    """

    @dataclass
    class _AcceptedKeys:
        """Tensordict keys read by :class:`RelabeledValueLoss` (change with ``set_keys``).

        Attributes:
            advantage (NestedKey): written by the value estimator. Defaults to ``"advantage"``.
            value_target (NestedKey): written by the value estimator.
                Defaults to ``"value_target"``.
            value (NestedKey): the critic output. Defaults to ``"state_value"``.
            reward (NestedKey): the worker reward under ``"next"``.
                Defaults to ``"worker_reward"``.
            done (NestedKey): the worker-MDP end flag under ``"next"``.
                Defaults to ``"option_end"``.
            terminated (NestedKey): the no-bootstrap flag under ``"next"``.
                Defaults to ``"option_terminated"``.
            priority_weight (NestedKey): importance weights of a prioritised sampler.
                Defaults to ``"priority_weight"``.
        """

        advantage: NestedKey = "advantage"
        value_target: NestedKey = "value_target"
        value: NestedKey = keys.STATE_VALUE
        reward: NestedKey = keys.WORKER_REWARD
        done: NestedKey = keys.OPTION_END
        terminated: NestedKey = keys.OPTION_TERMINATED
        priority_weight: NestedKey = "priority_weight"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    default_value_estimator = ValueEstimators.TD0
    SUPPORTED_VALUE_ESTIMATORS = (
        ValueEstimators.TD0,
        ValueEstimators.TD1,
        ValueEstimators.TDLambda,
    )
    out_keys = ["loss_value"]

    critic_network: TensorDictModule
    critic_network_params: TensorDictParams
    target_critic_network_params: TensorDictParams

    def __init__(
        self,
        critic_network: TensorDictModule,
        *,
        gamma: float = 0.9,
        critic_lambda: float | None = None,
        delay_value: bool = False,
        loss_function: str = "l2",
        reduction: str = "mean",
        use_prioritized_weights: bool | str = "auto",
    ) -> None:
        if reduction not in _REDUCTIONS:
            raise ValueError(f"reduction must be one of {_REDUCTIONS}, got {reduction!r}.")
        if loss_function not in _LOSS_FUNCTIONS:
            raise ValueError(
                f"loss_function must be one of {_LOSS_FUNCTIONS}, got {loss_function!r}."
            )
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must lie in [0, 1], got {gamma}.")
        if critic_lambda is not None and not 0.0 <= critic_lambda <= 1.0:
            raise ValueError(f"critic_lambda must be None or lie in [0, 1], got {critic_lambda}.")
        if not (isinstance(use_prioritized_weights, bool) or use_prioritized_weights == "auto"):
            raise ValueError(
                "use_prioritized_weights must be True, False or 'auto', "
                f"got {use_prioritized_weights!r}."
            )
        super().__init__()
        self.delay_value = delay_value
        self.convert_to_functional(
            critic_network, "critic_network", create_target_params=delay_value
        )
        self.loss_function = loss_function
        self.reduction = reduction
        self.use_prioritized_weights = use_prioritized_weights
        if critic_lambda is None:
            self.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
        else:
            self.make_value_estimator(ValueEstimators.TDLambda, gamma=gamma, lmbda=critic_lambda)

    @property
    def in_keys(self) -> list[NestedKey]:
        keys = {
            ("next", self.tensor_keys.reward),
            ("next", self.tensor_keys.done),
            ("next", self.tensor_keys.terminated),
            *self.critic_network.in_keys,
            *[("next", key) for key in self.critic_network.in_keys],
        }
        return list(keys)

    def make_value_estimator(self, value_type: ValueEstimators = None, **hyperparams):
        value_type, hyperparams = self._prepare_value_estimator_kwargs(value_type, **hyperparams)
        if value_type is None:
            return self
        hyperparams.setdefault("device", self._default_device)
        dispatch_value_estimator(
            self,
            value_type,
            supported=self.SUPPORTED_VALUE_ESTIMATORS,
            tensor_keys={
                name: getattr(self.tensor_keys, name) for name in self._value_estimator_default_keys
            },
            **hyperparams,
        )
        return self

    def _state_value(self, data: TensorDictBase) -> torch.Tensor:
        inputs = data.select(*self.critic_network.in_keys, strict=False)
        return self.critic_network(inputs).get(self.tensor_keys.value)

    @dispatch()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        require_keys(
            tensordict,
            sorted(self.in_keys, key=str),
            "RelabeledValueLoss",
            "Sample it from the SIL buffer that OptionSegmentRelabeler fills (the worker "
            "reward: WorkerReward; option_end, option_terminated: OptionTermination; the "
            "rest: what the critic reads, at the root and in 'next').",
        )
        data = tensordict.clone(False)
        with self.critic_network_params.to_module(self.critic_network, preserve_module_state=False):
            state_value = self._state_value(data)
            # Without a target copy the bootstrap uses these same parameters: evaluate it here,
            # in the one parameter swap, rather than let the estimator swap them in again.
            next_value = None
            if not self.delay_value:
                with torch.no_grad():
                    next_value = self._state_value(data.get("next"))
        target_params = self.target_critic_network_params if self.delay_value else None
        with torch.no_grad():
            target = self.value_estimator.value_estimate(
                data, target_params=target_params, next_value=next_value
            )
        loss = distance_loss(target, state_value, loss_function=self.loss_function).squeeze(-1)
        weights = None
        if self.use_prioritized_weights:
            weights = tensordict.get(self.tensor_keys.priority_weight, None)
        td_out = TensorDict({"loss_value": self._reduce_loss(loss, weights=weights)}, batch_size=[])
        self._clear_weakrefs(
            tensordict, td_out, "critic_network_params", "target_critic_network_params"
        )
        return td_out
