"""The collector-driven training loop of the hierarchical agent."""

from __future__ import annotations

import csv
import json
import time
from dataclasses import asdict
from pathlib import Path

import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs.utils import ExplorationType, set_exploration_type
from tqdm import tqdm

from torchrl_hrl.data import OptionSegmentRelabeler, make_sil_buffer
from torchrl_hrl.modules import completed_options
from torchrl_hrl.modules.registry import EXPLORATION
from torchrl_hrl.objectives import RelabeledValueLoss, SILLoss, make_worker_a2c_loss
from torchrl_hrl.trainers.agent import Agent, build_agent
from torchrl_hrl.trainers.checkpoint import (
    CHECKPOINT_NAME,
    load_checkpoint,
    save_checkpoint,
)
from torchrl_hrl.trainers.config import TrainConfig
from torchrl_hrl.trainers.episodes import EPISODE_FIELDS, EpisodeLog
from torchrl_hrl.trainers.scalar_logger import ScalarLogger
from torchrl_hrl.trainers.summary import summarise

EPISODES_CSV = "episodes.csv"
SUMMARY_JSON = "summary.json"


class HRLTrainer:
    """Trains the manager and the workers from one :class:`~torchrl.collectors.Collector`.

    Per collected batch of ``num_envs x steps_per_batch`` transitions, in this order (the thesis's
    table 4.1 gives the counts): record the episodes that ended; SMDP Q-learning of the manager on
    the options that ended; one A2C update of the workers on the batch (exploration options
    excluded); the batch's option segments, relabelled, into the SIL buffer; ``sil_updates`` SIL
    updates and ``critic_updates`` relabelled critic updates from the buffer. The run stops after
    exactly ``config.episodes`` episodes.

    Everything needed to continue (registry, Q-table, networks, optimiser, buffer, relabeller
    state, env and collector state, counters, RNG) is checkpointed atomically at batch boundaries
    every ``checkpoint_every`` episodes and at the end; ``resume`` continues a run so that it
    ends as the uninterrupted run would.

    Args:
        config: the run's configuration.
        run_dir: where ``episodes.csv``, ``summary.json``, logs and the checkpoint go.

    Examples:
        >>> from torchrl_hrl.trainers import HRLTrainer, TrainConfig
        >>> trainer = HRLTrainer(TrainConfig(episodes=20), run_dir="runs/demo")  # doctest: +SKIP
        >>> trainer.train()["final100_reward"]  # doctest: +SKIP
    """

    def __init__(self, config: TrainConfig, run_dir: str | Path) -> None:
        self.config = config
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        torch.manual_seed(config.seed)
        self.agent = build_agent(config)
        agent, loss_cfg = self.agent, config.loss
        self.a2c = make_worker_a2c_loss(
            agent.workers.actor,
            agent.workers.value,
            gamma=loss_cfg.gamma,
            lmbda=loss_cfg.gae_lambda,
            entropy_coeff=loss_cfg.entropy_coeff,
            critic_coeff=loss_cfg.critic_coeff,
        )
        self.sil = SILLoss(
            agent.workers.actor,
            agent.workers.value,
            policy_coeff=loss_cfg.sil_policy_coeff,
            value_coeff=loss_cfg.sil_value_coeff,
            functional=False,  # the networks are used as they are; no parameter copies needed
        )
        self.critic_loss = RelabeledValueLoss(
            agent.workers.value, gamma=loss_cfg.gamma, lmbda=loss_cfg.critic_lambda
        )
        # fused: one kernel for all parameter tensors (on CPU ~6x faster than the default loop)
        self.optimizer = torch.optim.Adam(
            agent.workers.parameters(), lr=loss_cfg.lr, eps=loss_cfg.adam_eps, fused=True
        )
        self.buffer = make_sil_buffer(
            capacity=config.replay.capacity,
            batch_size=config.replay.batch_size,
            alpha=config.replay.alpha,
            beta=config.replay.beta,
            device=config.device,
        )
        self.relabeler = OptionSegmentRelabeler(
            agent.registry,
            max_option_steps=config.manager.option_max_steps,
            gamma=loss_cfg.gamma,
            rewards=agent.env.transform[-1].rewards,
        )
        self.collector = Collector(
            agent.env,
            agent.policy,
            frames_per_batch=config.env.num_envs * config.collector.steps_per_batch,
            total_frames=-1,
            exploration_type=ExplorationType.RANDOM,
            track_traj_ids=False,  # nothing reads ("collector", "traj_ids"); ~8% of collection
        )
        self.episodes = EpisodeLog(limit=config.episodes)
        self.env_steps = 0
        self.batches = 0
        self.wall_before = 0.0
        self.logger = ScalarLogger(config.logger, self.run_dir)
        if config.resume is not None:
            self.load(Path(config.resume) / CHECKPOINT_NAME)

    # ----------------------------------------------------------------------------- updates
    def _step_optimizer(self, loss: torch.Tensor) -> None:
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if self.config.loss.max_grad_norm > 0:
            # the optimiser's own list of the workers' parameters: no module-tree walk per step
            torch.nn.utils.clip_grad_norm_(
                self.optimizer.param_groups[0]["params"], self.config.loss.max_grad_norm
            )
        self.optimizer.step()

    def _a2c_update(self, batch: TensorDictBase) -> dict[str, float]:
        """GAE over the whole ``[B, T]`` batch, then the A2C loss on the trained options' steps."""
        with torch.no_grad():
            # The critic module holds the very parameters A2CLoss views (no target network), so
            # the estimator calls it as it is: one call on root and "next" stacked, where passing
            # the parameters would vmap over a stacked copy of them (2x slower).
            self.a2c.value_estimator(batch)
        trained = self.agent.registry.kind[batch.get("option")] != EXPLORATION
        if not bool(trained.any()):
            return {}
        # index only what the loss reads (its inputs and the estimator's outputs), not all keys
        estimated = (self.a2c.tensor_keys.advantage, self.a2c.tensor_keys.value_target)
        out = self.a2c(batch.select(*self.a2c.in_keys, *estimated)[trained])
        loss = sum(value for key, value in out.items() if key.startswith("loss_"))
        self._step_optimizer(loss)
        return {"a2c_loss": float(loss.detach()), "entropy": float(out.get("entropy", 0.0))}

    def sil_update(self) -> torch.Tensor:
        """One SIL update from the buffer: sample, loss, backward, (clipped) optimiser step and
        the sample's new priorities. Returns the detached loss."""
        sample = self.buffer.sample()
        out = self.sil(sample)
        loss = out["loss_sil_policy"] + out["loss_sil_value"]
        self._step_optimizer(loss)
        self.buffer.update_priority(sample.get("index"), out["priority"])
        return loss.detach()

    def _replay_updates(self) -> dict[str, float]:
        """SIL updates with priority refresh, then the relabelled critic updates."""
        figures: dict[str, float] = {}
        if len(self.buffer) == 0:
            return figures
        sil_loss = critic_loss = None
        for _ in range(self.config.loss.sil_updates):
            sil_loss = self.sil_update()
        for _ in range(self.config.loss.critic_updates):
            critic_loss = self.critic_loss(self.buffer.sample())["loss_value"]
            self._step_optimizer(critic_loss)
        # the last update's losses are the ones logged
        if sil_loss is not None:
            figures["sil_loss"] = float(sil_loss)
        if critic_loss is not None:
            figures["critic_loss"] = float(critic_loss.detach())
        return figures

    def _process(self, batch: TensorDictBase, wall_s: float) -> list[dict]:
        agent = self.agent
        self.env_steps += batch.numel()
        self.batches += 1
        new_rows = self.episodes.record(batch, wall_s)
        agent.manager.episodes.fill_(self.episodes.count)
        agent.manager.update(**completed_options(batch))
        figures = self._a2c_update(batch)
        transitions = self.relabeler(batch)
        if transitions.numel():
            self.buffer.extend(transitions)
        figures |= self._replay_updates()
        figures |= {
            "epsilon": agent.manager.epsilon,
            "options": float(agent.registry.num_options),
            "episodes": float(self.episodes.count),
        }
        self.logger.log(figures, step=self.env_steps)
        return new_rows

    # ----------------------------------------------------------------------------- loop
    def train(self) -> dict:
        """Run until ``config.episodes`` episodes have finished; returns the summary."""
        episodes_file = self._open_episode_csv()
        progress = tqdm(
            total=self.config.episodes,
            initial=self.episodes.count,
            disable=not self.config.logger.progress,
            desc="episodes",
            unit="ep",
        )
        next_checkpoint = self._next_checkpoint()
        start = time.perf_counter() - self.wall_before
        batches = iter(self.collector)
        try:
            while not self.episodes.full:
                batch = next(batches)
                new_rows = self._process(batch, time.perf_counter() - start)
                self._write_rows(episodes_file, new_rows)
                progress.update(len(new_rows))
                if new_rows:
                    recent = self.episodes.rows[-20:]
                    progress.set_postfix(
                        reward=f"{sum(r['task_reward'] for r in recent) / len(recent):.2f}",
                        steps=f"{sum(r['steps'] for r in recent) / len(recent):.1f}",
                        eps=f"{self.agent.manager.epsilon:.3f}",
                        options=self.agent.registry.num_options,
                    )
                self.wall_before = time.perf_counter() - start
                if self.episodes.count >= next_checkpoint and not self.episodes.full:
                    self.save()
                    next_checkpoint = self._next_checkpoint()
        finally:
            progress.close()
            episodes_file.close()
        self.wall_before = time.perf_counter() - start
        self.save()
        summary = self.summary()
        (self.run_dir / SUMMARY_JSON).write_text(json.dumps(summary, indent=2) + "\n")
        self.logger.close()
        self.collector.shutdown()
        return summary

    def _next_checkpoint(self) -> int:
        every = self.config.checkpoint_every
        if every == 0:
            return self.config.episodes
        return (self.episodes.count // every + 1) * every

    def _open_episode_csv(self):
        """``episodes.csv`` rewritten from the episode log (so a resumed run logs no episode
        twice), then appended to as episodes finish."""
        handle = open(self.run_dir / EPISODES_CSV, "w", newline="")
        writer = csv.DictWriter(handle, fieldnames=EPISODE_FIELDS)
        writer.writeheader()
        writer.writerows(self.episodes.rows)
        handle.flush()
        return handle

    @staticmethod
    def _write_rows(handle, rows: list[dict]) -> None:
        if rows:
            csv.DictWriter(handle, fieldnames=EPISODE_FIELDS).writerows(rows)
            handle.flush()

    def summary(self) -> dict:
        params = self.agent.workers.parameter_count()
        return {
            **summarise(self.episodes, env_steps=self.env_steps, wall_s=self.wall_before),
            "policy_params": params["policy"],
            "value_params": params["value"],
            "options": self.agent.registry.num_options,
            "config": asdict(self.config),
        }

    # ----------------------------------------------------------------------------- checkpoints
    def identity(self) -> dict:
        """What a checkpoint must share with the run that loads it."""
        cfg = self.config
        return {
            "size": cfg.env.size,
            "region_size": cfg.env.region_size,
            "compression": cfg.env.compression,
            "num_envs": cfg.env.num_envs,
            "interaction": cfg.env.interaction,
            "architecture": cfg.worker.architecture,
            "worker": asdict(cfg.worker),
            "capacity": self.agent.registry.capacity,
            "replay_capacity": cfg.replay.capacity,
            "seed": cfg.seed,
        }

    def state_dict(self) -> dict:
        agent = self.agent
        return {
            "identity": self.identity(),
            "config": asdict(self.config),
            "registry": agent.registry.state_dict(),
            "manager": agent.manager.state_dict(),
            "workers": agent.workers.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "buffer": self.buffer.state_dict(),
            "relabeler": self.relabeler.state_dict(),
            "dynamics": agent.base_env.dynamics.state_dict(),
            "carrier": self.collector._carrier.clone(),  # the collector's running tensordict
            "episodes": self.episodes.state_dict(),
            "counters": {
                "env_steps": self.env_steps,
                "batches": self.batches,
                "wall_s": self.wall_before,
            },
            "torch_rng": torch.get_rng_state(),
        }

    def save(self) -> Path:
        return save_checkpoint(self.state_dict(), self.run_dir / CHECKPOINT_NAME)

    def load(self, path: str | Path) -> None:
        """Continue from a checkpoint; :class:`CheckpointError` names what does not match."""
        state = load_checkpoint(path, expected=self.identity())
        agent = self.agent
        agent.registry.load_state_dict(state["registry"])
        agent.manager.load_state_dict(state["manager"])
        agent.workers.load_state_dict(state["workers"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.buffer.load_state_dict(state["buffer"])
        self.relabeler.load_state_dict(state["relabeler"])
        agent.base_env.dynamics.load_state_dict(state["dynamics"])
        self.collector._carrier.update(state["carrier"])
        self.episodes.load_state_dict(state["episodes"])
        self.env_steps = state["counters"]["env_steps"]
        self.batches = state["counters"]["batches"]
        self.wall_before = state["counters"]["wall_s"]
        torch.set_rng_state(state["torch_rng"])
        self.logger.truncate(step=self.env_steps)


def load_agent(run_dir: str | Path, *, num_envs: int) -> tuple[TrainConfig, Agent]:
    """The trained agent of a run's checkpoint, on a fresh env of ``num_envs`` grids with the
    run's layout (it is drawn from the run's seed)."""
    state = load_checkpoint(Path(run_dir) / CHECKPOINT_NAME)
    config = TrainConfig.from_dict(state["config"])
    agent = build_agent(config, num_envs=num_envs)
    agent.registry.load_state_dict(state["registry"])
    agent.manager.load_state_dict(state["manager"])
    agent.workers.load_state_dict(state["workers"])
    return config, agent


def evaluate(run_dir: str | Path, *, episodes: int = 10) -> list[dict]:
    """Greedy episodes (no epsilon, no exploration option, the most likely action) of a run's
    checkpoint, one per grid; returns their episode rows (as in ``episodes.csv``)."""
    config, agent = load_agent(run_dir, num_envs=episodes)
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        rollout = agent.env.rollout(
            config.env.max_steps,
            agent.policy,
            break_when_any_done=False,
            break_when_all_done=True,
        )
    done = rollout.get(("next", "done"))
    first_done = done & (done.cumsum(-2) == 1)  # each grid's first episode only
    rollout.set(("next", "done"), first_done)
    log = EpisodeLog(limit=episodes)
    log.record(rollout, wall_s=0.0)
    return log.rows
