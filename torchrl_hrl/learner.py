"""One round of learning on a collected batch: discovery, the manager, and the workers' losses."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.data import ReplayBuffer, TensorDictReplayBuffer
from torchrl.objectives import A2CLoss

from torchrl_hrl.data import OptionSegmentRelabeler
from torchrl_hrl.errors import NonFiniteUpdateError, check_finite
from torchrl_hrl.objectives import RelabeledValueLoss, SILLoss
from torchrl_hrl.options import (
    HierarchicalPolicy,
    OptionDiscovery,
    OptionRegistry,
    OptionWorkers,
    TabularManager,
    WorkerReward,
)
from torchrl_hrl.options.registry import EXPLORATION


@dataclass
class Agent:
    """The learner's parts: the registry that owns discovery, the policy, and the two batch
    labellers that need the registry (discovery and the worker reward)."""

    registry: OptionRegistry
    manager: TabularManager
    workers: OptionWorkers
    policy: HierarchicalPolicy
    discovery: OptionDiscovery
    worker_reward: WorkerReward


@dataclass
class Losses:
    """The three worker losses, all over the same networks."""

    a2c: A2CLoss
    sil: SILLoss
    critic: RelabeledValueLoss


def step_optimizer(
    optimizer: torch.optim.Optimizer, loss: torch.Tensor, update: str, *, max_grad_norm: float
) -> None:
    """Backward, clip and step; raises :class:`NonFiniteUpdateError` naming ``update``
    instead of the step when the loss or the gradient norm is not finite."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    # the optimiser's own list of the parameters: no module-tree walk per step; an infinite
    # max_norm measures without clipping
    max_norm = max_grad_norm if max_grad_norm > 0 else float("inf")
    norm = torch.nn.utils.clip_grad_norm_(optimizer.param_groups[0]["params"], max_norm)
    try:  # the step would have made every parameter non-finite
        check_finite(f"{update} update", ("loss", loss.detach()), ("gradient norm", norm))
    except NonFiniteUpdateError:
        optimizer.zero_grad(set_to_none=True)
        raise
    optimizer.step()


def set_replay_batch_size(buffer: ReplayBuffer, batch_size: int) -> None:
    """Make ``buffer.sample()`` draw ``batch_size`` items.

    torchrl 0.15.0 has no public way: ``ReplayBuffer.batch_size`` is a read-only property,
    ``load_state_dict`` restores the saved ``_batch_size`` over the constructor's, and
    ``sample(batch_size=n)`` warns (once) whenever ``n`` differs from the constructor's. So the
    attribute behind the property is set here, the one place that does it.
    """
    buffer._batch_size = batch_size


class HRLUpdater:
    """Learns from ``[B, T]`` collector batches, in this order (the thesis's table 4.1 gives the
    counts): discover the options the batch reveals and write its worker reward; SMDP
    Q-learning of the manager on the options that ended; one A2C update of the workers on the
    batch (exploration options excluded); the batch's option segments, relabelled, into the SIL
    buffer; ``sil_updates`` SIL updates and ``critic_updates`` relabelled critic updates from
    the buffer. Everything it changes lives in the learner process.

    Args:
        agent: registry, manager, workers and the batch labellers.
        losses: the A2C, SIL and relabelled critic losses over the workers.
        optimizer: over the workers' parameters.
        buffer: the prioritised SIL buffer.
        relabeler: cuts batches into option segments for ``buffer``.

    Keyword Args:
        sil_updates, critic_updates, max_grad_norm: see
            :class:`~torchrl_hrl.experiment.LossConfig`.
    """

    def __init__(
        self,
        agent: Agent,
        losses: Losses,
        optimizer: torch.optim.Optimizer,
        buffer: TensorDictReplayBuffer,
        relabeler: OptionSegmentRelabeler,
        *,
        sil_updates: int = 4,
        critic_updates: int = 1,
        max_grad_norm: float = 0.5,
    ) -> None:
        self.agent = agent
        self.losses = losses
        self.optimizer = optimizer
        self.buffer = buffer
        self.relabeler = relabeler
        self.sil_updates = sil_updates
        self.critic_updates = critic_updates
        self.max_grad_norm = max_grad_norm
        # episodes finished before this run's first: the manager's epsilon continues from
        # there (a transfer run that keeps the manager; torchrl_hrl.experiment.transfer)
        self.episode_offset = 0
        # the workers' layers the optimiser's state was last fitted to
        self._fitted_layers = agent.workers.layers_held

    def state_dict(self) -> dict:
        """The learner's state, component by component."""
        agent = self.agent
        return {
            "registry": agent.registry.state_dict(),
            "manager": agent.manager.state_dict(),
            "workers": agent.workers.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "buffer": self.buffer.state_dict(),
            "relabeler": self.relabeler.state_dict(),
            "episode_offset": self.episode_offset,
        }

    def load_state_dict(self, state: dict) -> None:
        agent = self.agent
        agent.registry.load_state_dict(state["registry"])
        agent.manager.load_state_dict(state["manager"])
        agent.workers.load_state_dict(state["workers"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.fit_option_storage(loaded=True)
        self.buffer.load_state_dict(state["buffer"])
        self.relabeler.load_state_dict(state["relabeler"])
        self.episode_offset = state.get("episode_offset", 0)  # absent before transfer runs

    def apply_settings(self, config: Any) -> None:
        """The settings a loaded optimiser and buffer state bring back from a checkpoint,
        replaced by those of ``config`` (a resumed run's continuable changes): of a
        :class:`~torchrl_hrl.experiment.TrainConfig` it reads ``loss.lr``, ``loss.adam_eps``,
        ``replay.batch_size`` and ``replay.beta``."""
        for group in self.optimizer.param_groups:
            group["lr"], group["eps"] = config.loss.lr, config.loss.adam_eps
        set_replay_batch_size(self.buffer, config.replay.batch_size)
        self.buffer.sampler.beta = config.replay.beta

    def discover(self, batch: TensorDictBase) -> None:
        """Registers the options a collected batch (or part of one) reveals; the registry makes
        the workers hold their layers before anything acts on them."""
        self.agent.discovery(batch)

    def fit_option_storage(self, *, loaded: bool = False) -> None:
        """The workers hold the registered options' layers and the optimiser's state has as
        many rows (:meth:`~torchrl_hrl.options.OptionWorkers.fit_optimizer_state`). Options are
        registered by discovery and by relabelling, and the registry makes the workers grow;
        this runs before every optimiser step and costs nothing unless they grew. ``loaded``:
        the workers or the optimiser were just loaded, fit whatever their shapes."""
        workers = self.agent.workers
        if loaded:  # e.g. a whole-capacity run's storage loading a state saved on demand
            workers.hold_options(self.agent.registry.num_options)
        if loaded or workers.layers_held != self._fitted_layers:
            workers.fit_optimizer_state(self.optimizer)
            self._fitted_layers = workers.layers_held

    def reset_running(self) -> None:
        """Drop what belongs to the running episodes (a resumed run that starts fresh ones):
        the option segments held over for relabelling."""
        self.relabeler.reset()

    def progress_figures(self) -> dict:
        """Shown on the progress bar besides the episodes' reward and steps."""
        agent = self.agent
        return {"eps": f"{agent.manager.epsilon:.3f}", "options": agent.registry.num_options}

    def summary_figures(self) -> dict:
        """``summary.json``'s entries about the agent: its size and its options."""
        params = self.agent.workers.parameter_count()
        return {
            "policy_params": params["policy"],
            "value_params": params["value"],
            "options": self.agent.registry.num_options,
        }

    def update(self, batch: TensorDictBase, *, episodes: int) -> dict[str, float]:
        """All updates of one collected batch; ``episodes`` finished so far drive epsilon.
        Returns the figures to log."""
        self.discover(batch)
        return self.learn(batch, episodes=episodes)

    def learn(self, batch: TensorDictBase, *, episodes: int) -> dict[str, float]:
        """The updates of :meth:`update` after discovery (the batch's options are known)."""
        # nothing to learn from, every loss of it would be nan (TensorDict.numel() is 1 for [B, 0])
        if batch.batch_size.numel() == 0:
            return {}
        agent = self.agent
        agent.worker_reward(batch)
        agent.manager.set_episodes(episodes + self.episode_offset)
        agent.manager.count_env_steps(batch.numel())
        agent.manager.update(**agent.manager.completed_options(batch))
        figures = self._a2c_update(batch)
        transitions = self.relabeler(batch)
        if transitions.batch_size.numel():  # TensorDict.numel() is 1 for an empty batch
            self.buffer.extend(transitions)
        figures |= self._replay_updates()
        return figures | {
            "epsilon": agent.manager.epsilon,
            "options": float(agent.registry.num_options),
            # option steps whose continuation an asynchronous collector dropped
            "relabel_dropped_steps": float(self.relabeler.dropped_steps),
        }

    def _step_optimizer(self, loss: torch.Tensor, update: str) -> None:
        self.fit_option_storage()
        step_optimizer(self.optimizer, loss, update, max_grad_norm=self.max_grad_norm)

    def _a2c_update(self, batch: TensorDictBase) -> dict[str, float]:
        """GAE over the whole ``[B, T]`` batch, then the A2C loss on the trained options' steps."""
        a2c = self.losses.a2c
        with torch.no_grad():
            # The critic module holds the very parameters A2CLoss views (no target network), so
            # the estimator calls it as it is: one call on root and "next" stacked, where passing
            # the parameters would vmap over a stacked copy of them (2x slower).
            a2c.value_estimator(batch)
        option = batch.get(self.agent.workers.tensor_keys.option)
        trained = self.agent.registry.kind[option] != EXPLORATION
        if not bool(trained.any()):
            return {}
        # index only what the loss reads (its inputs and the estimator's outputs), not all keys
        estimated = (a2c.tensor_keys.advantage, a2c.tensor_keys.value_target)
        out = a2c(batch.select(*a2c.in_keys, *estimated)[trained])
        loss = sum(value for key, value in out.items() if key.startswith("loss_"))
        self._step_optimizer(loss, "a2c")
        return {"a2c_loss": float(loss.detach()), "entropy": float(out.get("entropy", 0.0))}

    def sil_update(self) -> torch.Tensor:
        """One SIL update from the buffer: sample, loss, backward, (clipped) optimiser step and
        the sample's new priorities. Returns the detached loss."""
        sample = self.buffer.sample()
        out = self.losses.sil(sample)
        loss = out["loss_sil_policy"] + out["loss_sil_value"]
        self._step_optimizer(loss, "sil")
        self.buffer.update_priority(sample.get("index"), out["priority"])
        return loss.detach()

    def _replay_updates(self) -> dict[str, float]:
        """SIL updates with priority refresh, then the relabelled critic updates."""
        figures: dict[str, float] = {}
        if len(self.buffer) == 0:
            return figures
        sil_loss = critic_loss = None
        for _ in range(self.sil_updates):
            sil_loss = self.sil_update()
        for _ in range(self.critic_updates):
            critic_loss = self.losses.critic(self.buffer.sample())["loss_value"]
            self._step_optimizer(critic_loss, "critic")
        # the last update's losses are the ones logged
        if sil_loss is not None:
            figures["sil_loss"] = float(sil_loss)
        if critic_loss is not None:
            figures["critic_loss"] = float(critic_loss.detach())
        return figures
