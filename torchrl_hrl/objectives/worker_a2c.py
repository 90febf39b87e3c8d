"""TorchRL's ``A2CLoss`` wired to the worker MDP that the options define."""

from __future__ import annotations

from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModule
from torchrl.objectives import A2CLoss
from torchrl.objectives.utils import ValueEstimators

from torchrl_hrl import keys


def make_worker_a2c_loss(
    actor_network: ProbabilisticTensorDictSequential,
    critic_network: TensorDictModule,
    *,
    gamma: float = 0.9,
    gae_lambda: float = 0.95,
    entropy_coeff: float = 0.001,
    critic_coeff: float = 0.5,
    loss_critic_type: str = "l2",
) -> A2CLoss:
    """Builds an ``A2CLoss`` with GAE over option segments of a collector batch.

    The worker MDP's reward is ``("next", "worker_reward")`` and its episodes are options:
    ``("next", "option_end")`` cuts the GAE trace and ``("next", "option_terminated")``
    stops bootstrapping. The critic is evaluated on ``"next"`` with ``("next", "option")``,
    the option that was running, so a value never leaks across options.

    Run ``loss.value_estimator(batch)`` (under ``torch.no_grad()``) on the whole ``[B, T]``
    collector batch first, then the loss on the steps of trained options only,
    ``batch[registry.kind[batch["option"]] != OptionKind.EXPLORATION]``: exploration options act
    at random, their outputs are zeros and they have no layers to train (``HRLUpdater`` does
    both).

    ``A2CLoss`` is functional: it keeps its own ``TensorDictParams`` view of the networks'
    parameters, which shares storage with them. Optimise ``loss.parameters()``; options
    stored as fixed-capacity batched tensors then train in place, and options absent from a
    batch get a zero gradient.

    Args:
        actor_network: the worker policy (reads ``option``), writing ``action_log_prob``.
        critic_network: the worker critic (reads ``option``), writing ``state_value``.

    The defaults are the recipe's (``loss.gamma``, ``loss.gae_lambda``, ``loss.entropy_coeff``,
    ``loss.critic_coeff`` of :class:`~torchrl_hrl.experiment.config.LossConfig`, which says why
    they differ from the thesis's 0.99 and TorchRL's usual 0.01 and 1.0).

    Keyword Args:
        gamma (float): worker discount. Defaults to ``0.9``.
        gae_lambda (float): GAE lambda. Defaults to ``0.95``.
        entropy_coeff (float): entropy bonus weight. Defaults to ``0.001``.
        critic_coeff (float): critic loss weight. Defaults to ``0.5``.
        loss_critic_type (str): ``"l2"`` (default), ``"l1"`` or ``"smooth_l1"``.

    Examples:
        >>> import torch
        >>> from tensordict.nn import TensorDictModule
        >>> from torch.distributions import Categorical
        >>> from torchrl.modules import ProbabilisticActor, ValueOperator
        >>> from torchrl_hrl.objectives import make_worker_a2c_loss
        >>> actor = ProbabilisticActor(
        ...     TensorDictModule(torch.nn.Linear(3, 4), ["obs"], ["logits"]),
        ...     in_keys=["logits"], distribution_class=Categorical, return_log_prob=True)
        >>> critic = ValueOperator(torch.nn.Linear(3, 1), in_keys=["obs"])
        >>> loss = make_worker_a2c_loss(actor, critic, gae_lambda=0.9)
        >>> loss.tensor_keys.reward
        'worker_reward'
    """
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must lie in [0, 1], got {gamma}.")
    if not 0.0 <= gae_lambda <= 1.0:
        raise ValueError(f"gae_lambda must lie in [0, 1], got {gae_lambda}.")
    loss = A2CLoss(
        actor_network,
        critic_network,
        entropy_coeff=entropy_coeff,
        critic_coeff=critic_coeff,
        loss_critic_type=loss_critic_type,
    )
    loss.set_keys(
        reward=keys.WORKER_REWARD, done=keys.OPTION_END, terminated=keys.OPTION_TERMINATED
    )
    loss.make_value_estimator(ValueEstimators.GAE, gamma=gamma, lmbda=gae_lambda)
    return loss
