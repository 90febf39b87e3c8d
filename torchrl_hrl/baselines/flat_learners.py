"""One round of learning of a flat baseline: PPO, or A2C with self-imitation.

Both take the same ``[B, T]`` collector batches as :class:`~torchrl_hrl.experiment.HRLUpdater`
and offer the trainer the same hooks, so one :class:`~torchrl_hrl.experiment.Trainer` runs
every agent with the same episode and env-step accounting.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.data import TensorDictReplayBuffer
from torchrl.objectives import A2CLoss, ClipPPOLoss

from torchrl_hrl.baselines.episode_returns import EpisodeReturns
from torchrl_hrl.baselines.flat_agent import FlatActorCritic
from torchrl_hrl.learner import set_replay_batch_size, step_optimizer
from torchrl_hrl.objectives import SILLoss


def _loss_sum(out: TensorDictBase) -> torch.Tensor:
    return sum(value for key, value in out.items() if key.startswith("loss_"))


class _FlatUpdater:
    """What both flat updaters share: the networks, the optimiser, the trainer's hooks."""

    def __init__(
        self, agent: FlatActorCritic, optimizer: torch.optim.Optimizer, *, max_grad_norm: float
    ) -> None:
        self.agent = agent
        self.optimizer = optimizer
        self.max_grad_norm = max_grad_norm

    def discover(self, batch: TensorDictBase) -> None:
        """A flat agent has no options to discover."""

    def reset_running(self) -> None:
        """Nothing of a flat PPO agent belongs to the running episodes."""

    def progress_figures(self) -> dict:
        return {}

    def summary_figures(self) -> dict:
        params = self.agent.parameter_count()
        return {"policy_params": params["policy"], "value_params": params["value"], "options": 0}

    def state_dict(self) -> dict:
        return {"agent": self.agent.state_dict(), "optimizer": self.optimizer.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.agent.load_state_dict(state["agent"])
        self.optimizer.load_state_dict(state["optimizer"])

    def apply_settings(self, config: Any) -> None:
        """The learning rate of ``config`` (``agent.lr`` of a
        :class:`~torchrl_hrl.experiment.TrainConfig`) over a loaded optimiser's (a resumed
        run)."""
        for group in self.optimizer.param_groups:
            group["lr"] = config.agent.lr

    def _step(self, loss: torch.Tensor, update: str) -> None:
        step_optimizer(self.optimizer, loss, update, max_grad_norm=self.max_grad_norm)


class PPOUpdater(_FlatUpdater):
    """PPO as TorchRL's tutorial writes it: per pass over the batch, GAE with the current
    critic, then ``minibatches`` shuffled minibatches of the flattened batch through
    ``ClipPPOLoss``, ``epochs`` passes in all.

    Args:
        agent: the actor and critic.
        loss: a ``ClipPPOLoss`` over them with its GAE value estimator.
        optimizer: over the agent's parameters.

    Keyword Args:
        epochs, minibatches, max_grad_norm: see :class:`~torchrl_hrl.experiment.AgentConfig`.
    """

    def __init__(
        self,
        agent: FlatActorCritic,
        loss: ClipPPOLoss,
        optimizer: torch.optim.Optimizer,
        *,
        epochs: int,
        minibatches: int,
        max_grad_norm: float,
    ) -> None:
        super().__init__(agent, optimizer, max_grad_norm=max_grad_norm)
        self.loss = loss
        self.epochs = epochs
        self.minibatches = minibatches

    def learn(self, batch: TensorDictBase, *, episodes: int) -> dict[str, float]:
        out = None
        for _ in range(self.epochs):
            with torch.no_grad():
                self.loss.value_estimator(batch)
            flat = batch.reshape(-1)
            for index in torch.randperm(flat.numel(), device=flat.device).chunk(self.minibatches):
                out = self.loss(flat[index])
                self._step(_loss_sum(out), "ppo")
        return {
            "ppo_loss": float(_loss_sum(out).detach()),
            "entropy": float(out.get("entropy", 0.0)),
        }


class FlatSILUpdater(_FlatUpdater):
    """A2C with self-imitation on the flat MDP: one A2C update (GAE) on the batch, the batch's
    finished episodes with their returns into the prioritised buffer, then ``sil_updates``
    SIL updates from it with the priorities refreshed.

    Args:
        agent: the actor and critic.
        a2c: an ``A2CLoss`` over them with its GAE value estimator.
        sil: a :class:`~torchrl_hrl.objectives.SILLoss` over them.
        optimizer: over the agent's parameters.
        buffer: the prioritised buffer of finished episodes' transitions.
        returns: cuts batches into finished episodes with their returns.

    Keyword Args:
        sil_updates, max_grad_norm: see :class:`~torchrl_hrl.experiment.AgentConfig`.
    """

    def __init__(
        self,
        agent: FlatActorCritic,
        a2c: A2CLoss,
        sil: SILLoss,
        optimizer: torch.optim.Optimizer,
        buffer: TensorDictReplayBuffer,
        returns: EpisodeReturns,
        *,
        sil_updates: int,
        max_grad_norm: float,
    ) -> None:
        super().__init__(agent, optimizer, max_grad_norm=max_grad_norm)
        self.a2c = a2c
        self.sil = sil
        self.buffer = buffer
        self.returns = returns
        self.sil_updates = sil_updates

    def reset_running(self) -> None:
        """Forget the running episodes' staged steps (their returns will never be known)."""
        self.returns.reset()

    def state_dict(self) -> dict:
        return super().state_dict() | {
            "buffer": self.buffer.state_dict(),
            "returns": self.returns.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.buffer.load_state_dict(state["buffer"])
        self.returns.load_state_dict(state["returns"])

    def apply_settings(self, config: Any) -> None:
        """``agent.lr``, ``replay.batch_size`` and ``replay.beta`` of ``config`` over the
        loaded optimiser's and buffer's (a resumed run)."""
        super().apply_settings(config)
        set_replay_batch_size(self.buffer, config.replay.batch_size)
        self.buffer.sampler.beta = config.replay.beta

    def learn(self, batch: TensorDictBase, *, episodes: int) -> dict[str, float]:
        with torch.no_grad():
            self.a2c.value_estimator(batch)
        out = self.a2c(batch.reshape(-1))
        a2c_loss = _loss_sum(out)
        self._step(a2c_loss, "a2c")
        figures = {"a2c_loss": float(a2c_loss.detach()), "entropy": float(out.get("entropy", 0.0))}
        finished = self.returns(batch)
        if finished.shape[0]:  # (TensorDict.numel() of an empty batch is not 0)
            self.buffer.extend(finished)
        if len(self.buffer) == 0:
            return figures
        sil_loss = None
        for _ in range(self.sil_updates):
            sample = self.buffer.sample()
            sil_out = self.sil(sample)
            sil_loss = sil_out["loss_sil_policy"] + sil_out["loss_sil_value"]
            self._step(sil_loss, "sil")
            self.buffer.update_priority(sample.get("index"), sil_out["priority"])
        if sil_loss is not None:  # the last update's loss is the one logged
            figures["sil_loss"] = float(sil_loss.detach())
        return figures
