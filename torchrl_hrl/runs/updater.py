"""The hierarchy's learner over several independent runs at once."""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase
from torch import Tensor, nn

from torchrl_hrl.data import OptionSegmentRelabeler
from torchrl_hrl.errors import NonFiniteUpdateError, check_finite
from torchrl_hrl.learner import Agent, HRLUpdater, Losses
from torchrl_hrl.options.registry import EXPLORATION, UNUSED
from torchrl_hrl.options.workers import OptionNetwork
from torchrl_hrl.runs.layout import RunLayout
from torchrl_hrl.runs.optim import RunAdam
from torchrl_hrl.runs.replay import RunReplayBuffer


def option_row_runs(agent: Agent, layout: RunLayout) -> dict[nn.Parameter, Any]:
    """Per parameter of the workers, how to read the run of each of its rows: a per-option
    stack's row ``l`` is option ``first_option + l`` (run of its start region, ``-1`` while the
    id is unregistered); a trunk per region's row is that region."""
    registry = agent.registry
    readers: dict[nn.Parameter, Any] = {}

    def per_option(network: OptionNetwork):
        known: dict[tuple[int, int], Tensor] = {}  # (rows, options registered): runs

        def runs_of(parameter: nn.Parameter) -> Tensor:
            key = (parameter.shape[0], registry.num_options)
            if key not in known:  # owners change only as options are registered
                # the stacks hold at most capacity - first_option layers: every id is in range
                option = torch.arange(parameter.shape[0], device=parameter.device)
                option = option + network.first_option
                start = registry.start_region[option]
                run = layout.run_of_region(start.clamp_min(0))
                known.clear()
                known[key] = run.masked_fill(registry.kind[option] == UNUSED, -1)
            return known[key]

        return runs_of

    def per_region(parameter: nn.Parameter) -> Tensor:
        return layout.run_of_region(torch.arange(parameter.shape[0], device=parameter.device))

    for network in (agent.workers.policy_network, agent.workers.value_network):
        trunk = per_option(network) if network._trunk_index_source == "separate" else per_region
        for stack, reader in ((network.trunk, trunk), (network.head, per_option(network))):
            for parameter in stack.parameters():
                readers[parameter] = reader
    return readers


class RunUpdater(HRLUpdater):
    """:class:`~torchrl_hrl.learner.HRLUpdater` for ``layout.runs`` independent runs whose env
    rows, regions and options lie apart (:class:`RunLayout`): the same updates in the same
    order, each one call for all runs, with what would couple them done per run:

    - every loss is each run's mean over its own steps or samples, summed over runs
      (the losses are built with ``reduction="none"``);
    - gradients are clipped per run and Adam steps per run (:class:`RunAdam`), only the runs
      with something to learn from in that update;
    - the SIL and critic updates draw ``batch_size`` samples of each run's own buffer
      (:class:`RunReplayBuffer`);
    - the manager's epsilon follows each run's own episodes (``TabularManager(runs=...)``).

    Nothing one run learns is read by another, but the runs share torch's random stream (the
    actions, the manager's choices, the replay draws), so a run in a group is not the same
    trajectory as alone: the same distribution of runs.
    """

    def __init__(
        self,
        agent: Agent,
        losses: Losses,
        optimizer: RunAdam,
        buffer: RunReplayBuffer,
        relabeler: OptionSegmentRelabeler,
        layout: RunLayout,
        **kwargs,
    ) -> None:
        for name, loss in vars(losses).items():
            if loss.reduction != "none":
                raise ValueError(
                    f"RunUpdater needs losses with reduction='none', {name} has {loss.reduction!r}."
                )
        super().__init__(agent, losses, optimizer, buffer, relabeler, **kwargs)
        self.layout = layout
        self.device = device = agent.registry.kind.device
        self.episode_offset = torch.zeros(layout.runs, dtype=torch.long)
        self._row_run = layout.run_of_row(torch.arange(layout.num_grids, device=device))
        self.learning = torch.ones(layout.runs, dtype=torch.bool, device=device)

    @property
    def learning(self) -> Tensor:
        """Bool ``[runs]``: the runs that learn. Only their env rows are discovered from, fed to
        the manager and relabelled, and only they update their workers; a run that has its
        episodes stays as it was at its last update (as its run alone ends there)."""
        return self._learning

    @learning.setter
    def learning(self, learning: Tensor) -> None:
        self._learning = learning.to(self.device, torch.bool)
        # read once per setting (a host read), not at every collected part and batch: the env
        # rows of the learning runs, None while every run learns
        rows = self._learning[self._row_run].nonzero().squeeze(-1)
        self._learning_row_index = None if rows.numel() == self._row_run.numel() else rows

    def _learning_rows(self, batch: TensorDictBase) -> tuple[TensorDictBase, Tensor]:
        """The rows of ``batch`` (``[grids, T]``) of the runs that learn, and each row's run:
        the batch itself while every run learns, else those rows with their ``env_row`` (so
        that the relabeller keeps each row's held-over segment in its place)."""
        rows = self._learning_row_index
        if rows is None:
            return batch, self._row_run
        part = batch[rows]
        part.set(self.relabeler.tensor_keys.env_row, rows.unsqueeze(-1).expand(part.shape))
        return part, self._row_run[rows]

    def discover(self, batch: TensorDictBase) -> None:
        """Registers the options the rows of the learning runs reveal; every run's rows are
        checked against its world."""
        rows = self._learning_row_index
        if rows is None:
            super().discover(batch)
            return
        discovery = self.agent.discovery
        discovery.check_world(batch)
        if rows.numel():
            discovery.observe(batch.select(*discovery.in_keys)[rows])

    def apply_settings(self, config: Any) -> None:
        for group in self.optimizer.param_groups:
            group["lr"], group["eps"] = config.loss.lr, config.loss.adam_eps
        self.buffer.batch_size = config.replay.batch_size
        self.buffer.beta = config.replay.beta

    def option_run(self, option: Tensor) -> Tensor:
        """The run of each option id."""
        return self.layout.run_of_region(self.agent.registry.start_region[option])

    def learn(
        self, batch: TensorDictBase, *, episodes: Tensor, learning: Tensor | None = None
    ) -> dict[str, float]:
        """:meth:`HRLUpdater.learn` with ``episodes`` finished per run (``[runs]``), over the
        rows of the runs that learn (``learning``, bool ``[runs]``, sets :attr:`learning`;
        default: as it is)."""
        if batch.batch_size.numel() == 0:
            return {}
        agent, runs = self.agent, self.layout.runs
        if learning is not None:
            self.learning = learning
        if self._learning_row_index is not None and not self._learning_row_index.numel():
            return {}  # no run learns
        steps_per_run = batch.numel() // runs
        batch, rows_run = self._learning_rows(batch)
        agent.worker_reward(batch)
        manager, learning = agent.manager, self._learning
        # the epsilon clocks of a run that has its episodes stop with it
        episodes = (episodes + self.episode_offset).to(manager.episodes.device)
        manager.set_episodes(torch.where(learning, episodes, manager.episodes))
        manager.count_env_steps(learning.long() * steps_per_run)
        manager.update(**manager.completed_options(batch))
        figures = self._a2c_update(batch, rows_run)
        transitions = self.relabeler(batch)
        if transitions.batch_size.numel():
            option = transitions.get(agent.workers.tensor_keys.option)
            self.buffer.extend(transitions, self.option_run(option))
        figures |= self._replay_updates()
        return figures | {
            "epsilon": agent.manager.epsilon,
            "options": float(agent.registry.num_options),
            "relabel_dropped_steps": float(self.relabeler.dropped_steps),
        }

    def _step_runs(self, loss: Tensor, update: str, stepping: Tensor) -> None:
        self.fit_option_storage()
        optimizer = self.optimizer
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        norms = optimizer.run_grad_norms()
        try:
            check_finite(f"{update} update", ("loss", loss.detach()), ("gradient norm", norms))
        except NonFiniteUpdateError:
            optimizer.zero_grad(set_to_none=True)
            raise
        max_norm = self.max_grad_norm if self.max_grad_norm > 0 else float("inf")
        optimizer.step(stepping, max_norm=max_norm, norms=norms)

    def _a2c_update(
        self, batch: TensorDictBase, rows_run: Tensor | None = None
    ) -> dict[str, float]:
        """The A2C update of ``batch``, rows of learning runs (``rows_run``: each one's run;
        default: the env rows, all of them)."""
        a2c = self.losses.a2c
        with torch.no_grad():
            a2c.value_estimator(batch)
        option = batch.get(self.agent.workers.tensor_keys.option)
        rows_run = (self._row_run if rows_run is None else rows_run).unsqueeze(-1)
        rows_run = rows_run.expand(option.shape)
        trained = self.agent.registry.kind[option] != EXPLORATION
        if not bool(trained.any()):
            return {}
        run = rows_run[trained]
        estimated = (a2c.tensor_keys.advantage, a2c.tensor_keys.value_target)
        out = a2c(batch.select(*a2c.in_keys, *estimated)[trained])
        loss = sum(
            self.layout.run_means(value.reshape(-1), run).sum()
            for key, value in out.items()
            if key.startswith("loss_")
        )
        stepping = torch.bincount(run, minlength=self.layout.runs) > 0
        self._step_runs(loss, "a2c", stepping)
        return {
            "a2c_loss": float(loss.detach()) / int(stepping.sum()),
            "entropy": float(out.get("entropy", 0.0)),
        }

    def _replay_loss(self, out: TensorDictBase, names: tuple[str, ...], sample) -> Tensor:
        run = self.buffer.run_of(sample.get("index"))
        weights = sample.get("priority_weight")
        return sum(
            self.layout.run_means(out[name].reshape(-1), run, weights).sum()
            for name in names
            if name in out.keys()
        )

    def _replay_runs(self) -> Tensor:
        """The runs the replay updates draw for: those learning that hold transitions."""
        return (self.buffer.run_sizes() > 0) & self._learning

    def sil_update(self) -> Tensor:
        sample = self.buffer.sample(self._replay_runs(), keys=self.losses.sil.in_keys)
        out = self.losses.sil(sample)
        loss = self._replay_loss(out, ("loss_sil_policy", "loss_sil_value", "loss_entropy"), sample)
        self._step_runs(loss, "sil", self._replay_runs())
        self.buffer.update_priority(sample.get("index"), out["priority"])
        return loss.detach()

    def _replay_updates(self) -> dict[str, float]:
        figures: dict[str, float] = {}
        sampled = int(self._replay_runs().sum())
        if sampled == 0:
            return figures
        sil_loss = critic_loss = None
        for _ in range(self.sil_updates):
            sil_loss = self.sil_update()
        for _ in range(self.critic_updates):
            sample = self.buffer.sample(self._replay_runs(), keys=self.losses.critic.in_keys)
            critic_loss = self._replay_loss(self.losses.critic(sample), ("loss_value",), sample)
            self._step_runs(critic_loss, "critic", self._replay_runs())
        # per run, as one run's figures
        if sil_loss is not None:
            figures["sil_loss"] = float(sil_loss) / sampled
        if critic_loss is not None:
            figures["critic_loss"] = float(critic_loss.detach()) / sampled
        return figures

    def run_summary_figures(self, run: int) -> dict:
        """``summary.json``'s agent entries of one run: its trained options' parameters (as
        :meth:`~torchrl_hrl.options.OptionNetwork.parameter_count` counts them) and options."""
        registry = self.agent.registry
        ids = torch.arange(registry.capacity, device=self.device)
        mine = registry.active & (self.option_run(ids) == run)
        mine &= registry.kind != UNUSED
        trained = (mine & (registry.kind != EXPLORATION)).nonzero().squeeze(-1)
        counts = {}
        for name, network in (
            ("policy", self.agent.workers.policy_network),
            ("value", self.agent.workers.value_network),
        ):
            trunks = int(network._trunk_index(trained).unique().numel()) if trained.numel() else 0
            counts[f"{name}_params"] = (
                trunks * network.trunk.parameters_per_network
                + trained.numel() * network.head.parameters_per_network
            )
        return counts | {"options": int(mine.sum())}
