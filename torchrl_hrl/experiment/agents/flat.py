"""The flat baselines on the same env and budget (``agent=flat_ppo``, ``agent=flat_sil``).

"flat_ppo" is TorchRL's ``ClipPPOLoss`` with GAE; "flat_sil" is TorchRL's ``A2CLoss`` plus
:class:`~torchrl_hrl.objectives.SILLoss` over the prioritised buffer of ``replay`` filled with
whole episodes' returns (the flat baseline of Steccanella et al.). A flat agent acts on a one-hot
encoding of ``input_keys`` with an MLP actor and critic, collecting ``steps_per_batch`` steps of
every grid per update with one process. The PPO defaults are the PPO recipe of TorchRL's
tutorials, the SIL ones A2C's short rollouts and learning rate (the SIL paper's A2C settings;
docs/RESULTS.md has the tuning sweeps).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any, ClassVar

from torchrl_hrl.envs.family import check
from torchrl_hrl.experiment.agents import AgentConfig, Learner, register_agent

if TYPE_CHECKING:
    from torchrl.data import Composite

    from torchrl_hrl.baselines.flat_agent import FlatActorCritic
    from torchrl_hrl.compression.base import StateCompression
    from torchrl_hrl.experiment.config import TrainConfig


@dataclass
class FlatAgentConfig(AgentConfig):
    """The fields of both flat baselines."""

    # observations the flat agent sees, one-hot encoded and concatenated; empty: the env
    # family's default (cell and stage, on MiniGrid also direction: what the hierarchy sees)
    input_keys: list[str] = field(default_factory=list)
    hidden_size: int = 64  # width of the actor's and the critic's hidden layers
    num_layers: int = 2  # hidden layers of each
    lr: float = 3e-4  # Adam learning rate
    gamma: float = 0.99  # discount
    gae_lambda: float = 0.95  # GAE lambda
    entropy_coeff: float = 0.01  # entropy bonus
    critic_coeff: float = 0.5  # value-loss weight
    max_grad_norm: float = 0.5  # gradient clipping per update (0 disables it)
    steps_per_batch: int = 128  # steps of every grid per update (frames: env.num_envs * this)

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("hidden_size", "num_layers", "steps_per_batch"):
            check(getattr(self, name) >= 1, f"agent.{name}", "must be >= 1", getattr(self, name))
        check(0 < self.lr <= 1, "agent.lr", "must be in (0, 1]", self.lr)
        for name in ("gamma", "gae_lambda"):
            value = getattr(self, name)
            check(0.0 <= value <= 1.0, f"agent.{name}", "must be in [0, 1]", value)
        for name in ("entropy_coeff", "critic_coeff", "max_grad_norm"):
            value = getattr(self, name)
            check(value >= 0, f"agent.{name}", "must be >= 0", value)

    def check_run(self, config: TrainConfig) -> None:
        """The hierarchy's groups: a flat agent would ignore them, so a change is refused."""
        from torchrl_hrl.experiment.config import CollectorConfig

        for name in self.ignored:
            group = getattr(config, name)
            default = type(group)()
            for item in fields(group):
                value = getattr(group, item.name)
                check(
                    value == getattr(default, item.name),
                    f"{name}.{item.name}",
                    f"is not read with agent.kind={self.kind} (its settings are agent.*); it "
                    f"must stay {getattr(default, item.name)!r}",
                    value,
                )
        check(
            config.collector.steps_per_batch == CollectorConfig().steps_per_batch,
            "collector.steps_per_batch",
            f"is the hierarchy's; with agent.kind={self.kind} set agent.steps_per_batch",
            config.collector.steps_per_batch,
        )
        check(
            config.collector.kind == "single",
            "collector.kind",
            f"must be 'single' with agent.kind={self.kind} (a flat agent collects with one "
            "process)",
            config.collector.kind,
        )

    #: The run's groups of the hierarchy that this kind does not read (a change is refused).
    ignored: ClassVar[tuple[str, ...]] = ("worker", "manager", "loss")

    def build(
        self,
        config: TrainConfig,
        compression: StateCompression | None = None,
        spec: Composite | None = None,
    ) -> Learner:
        """The actor and critic (:func:`~torchrl_hrl.experiment.flat_build.make_flat_agent`) and
        the kind's updater; a collected part is one learning batch."""
        from torchrl_hrl.experiment.flat_build import make_flat_agent

        agent = make_flat_agent(config, spec)
        return Learner(self.build_updater(config, agent), agent.actor, None)

    def build_updater(self, config: TrainConfig, agent: FlatActorCritic) -> Any:
        raise NotImplementedError(f"{type(self).__name__}.build_updater")

    def _losses_common(self) -> dict[str, Any]:
        return {
            "entropy_coeff": self.entropy_coeff,
            "critic_coeff": self.critic_coeff,
            "loss_critic_type": "l2",
        }

    def _optimizer(self, agent: FlatActorCritic):
        import torch

        # fused: one kernel for all parameter tensors, as the hierarchy's optimiser
        return torch.optim.Adam(agent.parameters(), lr=self.lr, fused=True)

    def collected_steps(self, config: TrainConfig) -> int:
        return self.steps_per_batch

    def preflight(self, config: TrainConfig) -> None:
        """Its env and its input keys (it has no tables to size)."""
        from torchrl_hrl.experiment.flat_build import make_flat_agent

        make_flat_agent(config)

    def resumed_settings(self, config: TrainConfig) -> dict[str, Any]:
        return {"lr": self.lr}


@dataclass
class FlatPPOConfig(FlatAgentConfig):
    """TorchRL's ``ClipPPOLoss`` with GAE."""

    kind: str = "flat_ppo"  # the kind
    epochs: int = 4  # passes over each batch
    minibatches: int = 4  # minibatches per pass
    clip_epsilon: float = 0.2  # the ratio clip

    ignored = ("worker", "manager", "loss", "replay")

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("epochs", "minibatches"):
            check(getattr(self, name) >= 1, f"agent.{name}", "must be >= 1", getattr(self, name))
        check(
            0 < self.clip_epsilon < 1, "agent.clip_epsilon", "must be in (0, 1)", self.clip_epsilon
        )

    def build_updater(self, config: TrainConfig, agent: FlatActorCritic) -> Any:
        from torchrl.objectives import ClipPPOLoss
        from torchrl.objectives.utils import ValueEstimators

        from torchrl_hrl.baselines.flat_learners import PPOUpdater

        optimizer = self._optimizer(agent)
        loss = ClipPPOLoss(
            agent.actor,
            agent.value,
            clip_epsilon=self.clip_epsilon,
            normalize_advantage=True,
            **self._losses_common(),
        )
        loss.make_value_estimator(ValueEstimators.GAE, gamma=self.gamma, lmbda=self.gae_lambda)
        return PPOUpdater(
            agent,
            loss,
            optimizer,
            epochs=self.epochs,
            minibatches=self.minibatches,
            max_grad_norm=self.max_grad_norm,
        )


@dataclass
class FlatSILConfig(FlatAgentConfig):
    """TorchRL's ``A2CLoss`` plus SIL over a prioritised buffer (the ``replay`` group) of whole
    episodes' returns; A2C's short rollouts and learning rate."""

    kind: str = "flat_sil"  # the kind
    lr: float = 7e-4  # Adam learning rate (the SIL paper's A2C)
    steps_per_batch: int = 5  # steps of every grid per update (A2C's short rollouts)
    sil_updates: int = 4  # SIL updates per batch
    sil_value_coeff: float = 0.01  # SIL value-loss weight

    def __post_init__(self) -> None:
        super().__post_init__()
        check(self.sil_updates >= 0, "agent.sil_updates", "must be >= 0", self.sil_updates)
        check(
            self.sil_value_coeff >= 0,
            "agent.sil_value_coeff",
            "must be >= 0",
            self.sil_value_coeff,
        )

    def build_updater(self, config: TrainConfig, agent: FlatActorCritic) -> Any:
        from torchrl.objectives import A2CLoss
        from torchrl.objectives.utils import ValueEstimators

        from torchrl_hrl import keys
        from torchrl_hrl.baselines import EpisodeReturns
        from torchrl_hrl.baselines.flat_learners import FlatSILUpdater
        from torchrl_hrl.data import make_sil_buffer
        from torchrl_hrl.objectives import SILLoss

        optimizer = self._optimizer(agent)
        a2c = A2CLoss(agent.actor, agent.value, **self._losses_common())
        a2c.make_value_estimator(ValueEstimators.GAE, gamma=self.gamma, lmbda=self.gae_lambda)
        return FlatSILUpdater(
            agent,
            a2c,
            SILLoss(agent.actor, agent.value, value_coeff=self.sil_value_coeff, functional=False),
            optimizer,
            make_sil_buffer(
                capacity=config.replay.capacity,
                batch_size=config.replay.batch_size,
                alpha=config.replay.alpha,
                beta=config.replay.beta,
                device=config.device,
            ),
            EpisodeReturns(
                [*agent.input_keys, keys.ACTION], gamma=self.gamma, max_steps=config.env.max_steps
            ),
            sil_updates=self.sil_updates,
            max_grad_norm=self.max_grad_norm,
        )

    def resumed_settings(self, config: TrainConfig) -> dict[str, Any]:
        return {"lr": self.lr, "batch_size": config.replay.batch_size, "beta": config.replay.beta}


register_agent(FlatPPOConfig, {"flat_ppo": FlatPPOConfig()})
register_agent(FlatSILConfig, {"flat_sil": FlatSILConfig()})
