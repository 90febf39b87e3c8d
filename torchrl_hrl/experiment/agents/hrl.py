"""The hierarchy (``agent=hrl``): this package's agent, whose settings are the worker, manager,
loss, replay and collector groups of the run."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from torchrl_hrl.experiment.agents import AgentConfig, Learner, register_agent

if TYPE_CHECKING:
    from torchrl.data import Composite

    from torchrl_hrl.compression.base import StateCompression
    from torchrl_hrl.experiment.config import TrainConfig


@dataclass
class HRLAgentConfig(AgentConfig):
    """The options over the compression: a tabular manager, option workers, SIL and the
    relabelled critic (:class:`~torchrl_hrl.learner.HRLUpdater`). It has no field of its own."""

    kind: str = "hrl"  # the kind

    uses_options = True

    def build(
        self,
        config: TrainConfig,
        compression: StateCompression | None = None,
        spec: Composite | None = None,
    ) -> Learner:
        from torchrl_hrl.experiment.build import (
            make_agent,
            make_losses,
            make_optimizer,
            make_replay,
        )
        from torchrl_hrl.learner import HRLUpdater

        agent = make_agent(config, compression, spec)
        updater = HRLUpdater(
            agent,
            make_losses(config, agent),
            make_optimizer(config, agent),
            *make_replay(config, agent),
            sil_updates=config.loss.sil_updates,
            critic_updates=config.loss.critic_updates,
            max_grad_norm=config.loss.max_grad_norm,
        )
        return Learner(updater, agent.policy, config.collector.steps_per_batch)

    def collected_steps(self, config: TrainConfig) -> int:
        """Steps between two option discoveries (``collector.steps_per_discovery``)."""
        return config.collector.discovery_steps

    def preflight(self, config: TrainConfig) -> None:
        """The option capacity and the memory of the tables, from the compression's regions
        (after a warm-up for a fitted compression: not checked here)."""
        from torchrl_hrl.experiment.preflight import check_tables

        check_tables(config)

    def resumed_settings(self, config: TrainConfig) -> dict[str, Any]:
        return {
            "lr": config.loss.lr,
            "adam_eps": config.loss.adam_eps,
            "batch_size": config.replay.batch_size,
            "beta": config.replay.beta,
        }

    def check_transfer(self) -> None:
        return None

    @classmethod
    def run_label(cls, choice: str, worker: str) -> str:
        """The worker architecture (``separate``, ``multihead``)."""
        return str(worker)


register_agent(HRLAgentConfig, {"hrl": HRLAgentConfig()})
