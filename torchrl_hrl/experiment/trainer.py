"""The training loop: collect, learn, log, checkpoint."""

from __future__ import annotations

import csv
import json
import math
import signal
import threading
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any, Protocol

import torch
from tensordict import TensorDictBase
from torchrl.collectors import BaseCollector, Collector, MultiCollector
from tqdm import tqdm

from torchrl_hrl.envs.kdt.dynamics import KeyDoorTreasureDynamics
from torchrl_hrl.experiment.build import make_collector, make_compression, make_env
from torchrl_hrl.experiment.checkpoint import (
    CHECKPOINT_NAME,
    CheckpointError,
    load_checkpoint,
    remove_stale_temp_files,
    save_checkpoint,
)
from torchrl_hrl.experiment.config import TrainConfig
from torchrl_hrl.experiment.episodes import EPISODE_FIELDS, EpisodeLog
from torchrl_hrl.experiment.resume_policy import resume_changes
from torchrl_hrl.experiment.scalar_logger import ScalarLogger
from torchrl_hrl.experiment.summary import summarise
from torchrl_hrl.experiment.warmup import needs_warm_up, warm_up, with_saved_regions
from torchrl_hrl.learner import NonFiniteUpdateError

EPISODES_CSV = "episodes.csv"
SUMMARY_JSON = "summary.json"


#: Signals that stop a run at the next batch boundary, with a checkpoint.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class TrainingInterrupted(RuntimeError):
    """SIGINT or SIGTERM stopped the run at a batch boundary; its checkpoint is written."""

    def __init__(self, signal_number: int, episodes: int, checkpoint: Path) -> None:
        self.signal_number, self.episodes, self.checkpoint = signal_number, episodes, checkpoint
        name = signal.Signals(signal_number).name
        super().__init__(
            f"{name}: stopped after {episodes} episodes; checkpoint {checkpoint} written "
            f"(resume={checkpoint.parent} continues the run)"
        )


class Stateful(Protocol):
    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...


class SingleCollectorState:
    """The acting side's exact state in a one-process ``Collector``: its running tensordict and
    the env's dynamics (grids and random stream), so a resumed run continues its episodes."""

    def __init__(self, collector: Collector, dynamics: KeyDoorTreasureDynamics) -> None:
        self.collector = collector
        self.dynamics = dynamics

    def state_dict(self) -> dict:
        return {"carrier": self.collector._carrier.clone(), "dynamics": self.dynamics.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.collector._carrier.update(state["carrier"])
        self.dynamics.load_state_dict(state["dynamics"])


class Updater(Stateful, Protocol):
    """What the trainer asks of a learner (:class:`HRLUpdater`, and the flat baselines'
    :class:`~torchrl_hrl.baselines.flat_learners.PPOUpdater` and ``FlatSILUpdater``)."""

    def discover(self, batch: TensorDictBase) -> None:
        """Register what a collected part reveals (the hierarchy's new options)."""

    def learn(self, batch: TensorDictBase, *, episodes: int) -> dict[str, float]:
        """All updates of one learning batch; returns the figures to log."""

    def reset_running(self) -> None:
        """Drop what belongs to the running episodes (a resume that starts fresh ones)."""

    def progress_figures(self) -> dict:
        """Shown on the progress bar."""

    def summary_figures(self) -> dict:
        """``policy_params``, ``value_params`` and ``options`` of ``summary.json``."""


class HRLTrainer:
    """Runs a collector and an :class:`Updater` (the hierarchy's :class:`HRLUpdater` or a flat
    baseline's) until ``episodes`` episodes have finished or ``env_steps`` are spent.

    The collector yields ``[B, discovery_steps]`` parts; after each the updater discovers the
    options it reveals (and a multi-process collector's workers get the new weights, registry
    and Q-table included), so a new option is usable ``discovery_steps`` steps after it was
    seen. Every ``steps_per_batch`` steps the parts form one learning batch: record the episodes
    that ended, one round of updates, the figures to the logger. Everything needed to continue
    (the updater's state, the episode log, counters, RNG, and the acting side's
    ``acting_state`` when given) is checkpointed atomically at batch boundaries every
    ``checkpoint_every`` episodes, at the end, and when SIGINT or SIGTERM arrive (the run then
    stops at the batch boundary and raises :class:`TrainingInterrupted`); :meth:`load`
    continues a run. A non-finite loss or gradient stops the run before its optimiser step
    (:class:`NonFiniteUpdateError`, naming the update and the batch) with the last checkpoint
    untouched. With ``acting_state`` (one-process collection) a resumed run ends exactly as the
    uninterrupted one would; without it the resumed run starts fresh
    episodes and drops the unfinished option segments of the old ones.

    Args:
        collector: yields ``[B, T]`` batches from the policy of ``updater.agent``.
        updater: learns from each batch.
        steps_per_batch: steps of a learning batch, a multiple of the collector's ``T``;
            ``None``: the collector's batches as they are.

    Keyword Args:
        run_dir: where ``episodes.csv``, ``summary.json``, logs and the checkpoint go.
        episodes: the run stops after exactly this many finished episodes; ``None``: when
            ``env_steps`` are spent.
        env_steps: the run stops at the end of the batch that reaches this many env steps
            (whichever of the two budgets is spent first); ``None``: no env-step budget.
        checkpoint_every: episodes between checkpoints (and one at the end); 0 = end only.
        logger: per-batch scalars; ``None`` logs nothing.
        progress: show a progress bar over episodes.
        acting_state: the collector's exact state, e.g. :class:`SingleCollectorState`.
        record: extra entries of ``summary.json`` and of the checkpoint (the recipe puts the
            config and the resume changes there).

    Examples:
        >>> from torchrl_hrl.experiment import HRLTrainer, TrainConfig
        >>> trainer = HRLTrainer.from_config(  # doctest: +SKIP
        ...     TrainConfig(episodes=20), "runs/demo")
        >>> trainer.train()["final100_reward"]  # doctest: +SKIP
    """

    def __init__(
        self,
        collector: BaseCollector,
        updater: Updater,
        *,
        steps_per_batch: int | None = None,
        run_dir: str | Path,
        episodes: int | None,
        env_steps: int | None = None,
        checkpoint_every: int = 250,
        logger: ScalarLogger | None = None,
        progress: bool = True,
        acting_state: Stateful | None = None,
        record: dict | None = None,
    ) -> None:
        if episodes is None and env_steps is None:
            raise ValueError("a run needs a budget: episodes, env_steps or both.")
        for name, value in (("episodes", episodes), ("env_steps", env_steps)):
            if value is not None and value < 1:
                raise ValueError(f"{name} must be >= 1 or None, got {value}.")
        if checkpoint_every < 0:
            raise ValueError(f"checkpoint_every must be >= 0, got {checkpoint_every}.")
        self.collector = collector
        self.updater = updater
        self.steps_per_batch = steps_per_batch
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.checkpoint_every = checkpoint_every
        self.logger = logger
        self.progress = progress
        self.acting_state = acting_state
        self.record = record or {}
        self.syncs_weights = isinstance(collector, MultiCollector)
        self.episodes = EpisodeLog(limit=episodes)
        self.env_step_budget = env_steps
        self.env_steps = 0
        self.batches = 0
        self.wall_before = 0.0
        self.stop_signal: int | None = None

    @classmethod
    def from_config(cls, config: TrainConfig, run_dir: str | Path) -> HRLTrainer:
        """The recipe's run: every part built once from ``config``, by its env family and its
        agent kind. With ``config.resume`` the checkpoint there is read and its config compared
        first (a change :mod:`~torchrl_hrl.experiment.resume_policy` refuses raises before
        anything is built), then loaded, with the continuable changes applied and recorded."""
        saved, changes, warm, warmup_record = None, [], None, {}
        if config.resume is not None:
            saved = load_checkpoint(Path(config.resume) / CHECKPOINT_NAME)
            done = len(saved["episodes"]["rows"])
            try:  # the saved config as this version's classes hold it (an older one too)
                saved_config = asdict(TrainConfig.from_dict(saved["config"]))
            except (TypeError, ValueError) as error:
                raise CheckpointError(
                    f"{Path(config.resume) / CHECKPOINT_NAME}: its config does not load ({error})"
                ) from None
            # a fitted compression is reloaded from the saved config, never fitted again
            config = with_saved_regions(config, saved_config)
            warmup_record = saved.get("warmup", {})
            changes = saved.get("changes", []) + resume_changes(
                saved_config, asdict(config), episode=done
            )
        elif needs_warm_up(config):
            warm = warm_up(config)
            config, warmup_record = warm.config, warm.record()
        # ---- the seed: the learner process's torch stream is set here, and only here (the env
        # draws its layout and slips from its own generator seeded from config.seed; collector
        # workers and the warm-up walk seed streams of their own, build.make_env / warmup)
        torch.manual_seed(config.seed)
        # ---- the parts, each built once: the compression (the warm-up's fitted one, or the
        # config's), the one-process collector's env stack (holding that compression; its spec
        # sizes the learner), the learner, the collector (a multi-process one's workers build
        # their own stacks)
        compression = None
        if config.agent.uses_options:
            compression = warm.compression if warm is not None else make_compression(config)
        env = None
        if config.collector.kind == "single":
            env = make_env(config, compression=compression)
        spec = None if env is None else env.observation_spec
        learner = config.agent.build(config, compression, spec)
        collector = make_collector(config, learner.policy, compression=compression, env=env)
        acting_state = None
        # one process and a family whose env state can be saved (Key-Door-Treasure's dynamics):
        # a resumed run continues its episodes; otherwise it resumes with fresh episodes
        if isinstance(collector, Collector):
            base_env = getattr(collector.env, "base_env", collector.env)
            env_state = config.env.env_state(base_env)
            if env_state is not None:
                acting_state = SingleCollectorState(collector, env_state)
        trainer = cls(
            collector,
            learner.updater,
            steps_per_batch=learner.steps_per_batch,
            run_dir=run_dir,
            episodes=config.episodes,
            env_steps=config.budget.env_steps,
            checkpoint_every=config.checkpoint_every,
            logger=ScalarLogger(config.logger, Path(run_dir)),
            progress=config.logger.progress,
            acting_state=acting_state,
            record={"config": asdict(config), "changes": changes}
            | ({"warmup": warmup_record} if warmup_record else {}),
        )
        if warm is not None:
            trainer.start_after(warm.rollout, wall_s=warm.wall_s)
        if saved is not None:
            trainer.load_state_dict(saved)
            # the loaded optimiser and buffer carry the old settings: the new ones win
            learner.updater.apply_settings(**config.agent.resumed_settings(config))
        return trainer

    def start_after(self, rollout: TensorDictBase, *, wall_s: float) -> None:
        """Count a warm-up ``rollout`` (``[B, T]``, before the learner acted) as the run's first
        env steps and episodes: its finished episodes are the first rows of the episode log."""
        self.episodes.record(rollout, wall_s, env_steps=self.env_steps)
        self.env_steps += rollout.numel()
        self.wall_before += wall_s

    # ----------------------------------------------------------------------------- loop
    def train(self) -> dict:
        """Run until the episode budget is spent; returns the summary.

        Raises:
            TrainingInterrupted: SIGINT or SIGTERM arrived; the checkpoint at the batch
                boundary after it is written.
            NonFiniteUpdateError: a loss or gradient was not finite; nothing of that batch was
                applied or saved.
        """
        remove_stale_temp_files(self.run_dir)
        episodes_file = self._open_episode_csv()
        progress = tqdm(
            total=self.episodes.limit,
            initial=self.episodes.count,
            disable=not self.progress,
            desc="episodes",
            unit="ep",
        )
        next_checkpoint = self._next_checkpoint()
        start = time.perf_counter() - self.wall_before
        parts = iter(self.collector)
        previous_handlers = self._catch_stop_signals()
        try:
            while not self.budget_spent:
                if self.stop_signal is not None:
                    self.wall_before = time.perf_counter() - start
                    raise TrainingInterrupted(self.stop_signal, self.episodes.count, self.save())
                batch = self.collect_batch(parts)
                new_rows = self._process(batch, time.perf_counter() - start)
                self._write_rows(episodes_file, new_rows)
                progress.update(len(new_rows))
                if new_rows:
                    progress.set_postfix(self._recent(new_rows))
                self.wall_before = time.perf_counter() - start
                if self.episodes.count >= next_checkpoint and not self.budget_spent:
                    self.save()
                    next_checkpoint = self._next_checkpoint()
        finally:
            for number, handler in previous_handlers.items():
                signal.signal(number, handler)
            progress.close()
            episodes_file.close()
        self.wall_before = time.perf_counter() - start
        self.save()
        summary = self.summary()
        (self.run_dir / SUMMARY_JSON).write_text(json.dumps(summary, indent=2) + "\n")
        if self.logger is not None:
            self.logger.close()
        self.collector.shutdown()
        return summary

    @property
    def budget_spent(self) -> bool:
        """The episode budget, or the env-step budget, is spent."""
        budget = self.env_step_budget
        return self.episodes.full or (budget is not None and self.env_steps >= budget)

    def _catch_stop_signals(self) -> dict[int, Any]:
        """Turn SIGINT / SIGTERM into a stop at the next batch boundary (main thread only: a
        trainer run in another thread keeps the process's handlers). A second signal while
        stopping is left to the previous handler, so a hung run can still be killed."""
        if threading.current_thread() is not threading.main_thread():
            return {}
        previous = {number: signal.getsignal(number) for number in STOP_SIGNALS}

        def stop(number, frame) -> None:
            if self.stop_signal is not None:
                signal.signal(number, previous[number])
                signal.raise_signal(number)
            self.stop_signal = number

        for number in STOP_SIGNALS:
            signal.signal(number, stop)
        return previous

    def collect_batch(self, parts) -> TensorDictBase:
        """One learning batch from the collector's parts, discovering after each part."""
        batch, steps = None, 0
        while True:
            part = next(parts)
            self.updater.discover(part)
            length = part.shape[-1]
            last = self.steps_per_batch is None or steps + length >= self.steps_per_batch
            if not last and self.syncs_weights:  # after the last part, the updates come first
                self.collector.update_policy_weights_()
            if last and batch is None:
                return part  # one part: used as it is, no copy
            if batch is None:  # the collector writes its next part in place: copy each one
                shape = (*part.shape[:-1], self.steps_per_batch)
                batch = part[..., :1].expand(shape).clone()
            batch[..., steps : steps + length] = part
            steps += length
            if last:
                return batch

    def _process(self, batch, wall_s: float) -> list[dict]:
        new_rows = self.episodes.record(batch, wall_s, env_steps=self.env_steps)
        self.env_steps += batch.numel()
        self.batches += 1
        try:
            figures = self.updater.learn(batch, episodes=self.episodes.count)
        except NonFiniteUpdateError as error:
            raise NonFiniteUpdateError(
                f"batch {self.batches} (env steps {self.env_steps}): {error}; the last "
                f"checkpoint in {self.run_dir} is from before it"
            ) from None
        if self.syncs_weights:
            self.collector.update_policy_weights_()
        if self.logger is not None:
            figures["episodes"] = float(self.episodes.count)
            self.logger.log(figures, step=self.env_steps)
        return new_rows

    def _recent(self, new_rows: list[dict]) -> dict:
        recent = self.episodes.rows[-20:]
        return {
            "reward": f"{sum(r['task_reward'] for r in recent) / len(recent):.2f}",
            "steps": f"{sum(r['steps'] for r in recent) / len(recent):.1f}",
            **self.updater.progress_figures(),
        }

    def _next_checkpoint(self) -> int:
        every = self.checkpoint_every
        if every == 0:
            return math.inf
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
        return {
            **summarise(self.episodes, env_steps=self.env_steps, wall_s=self.wall_before),
            **self.updater.summary_figures(),
            **self.record,
        }

    # ----------------------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict:
        return {
            **self.record,
            "learner": self.updater.state_dict(),
            "acting": None if self.acting_state is None else self.acting_state.state_dict(),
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
        """Continue from a checkpoint file (:class:`CheckpointError`: one line on why not)."""
        self.load_state_dict(load_checkpoint(path))

    def load_state_dict(self, state: dict) -> None:
        """Continue from :meth:`state_dict`'s output."""
        self.updater.load_state_dict(state["learner"])
        if self.acting_state is not None and state["acting"] is not None:
            self.acting_state.load_state_dict(state["acting"])
        else:  # fresh episodes: what the updater holds of the old ones is dropped
            self.updater.reset_running()
        if self.syncs_weights:
            self.collector.update_policy_weights_()
        self.episodes.load_state_dict(state["episodes"])
        self.env_steps = state["counters"]["env_steps"]
        self.batches = state["counters"]["batches"]
        self.wall_before = state["counters"]["wall_s"]
        torch.set_rng_state(state["torch_rng"])
        if self.logger is not None:
            self.logger.truncate(step=self.env_steps)
