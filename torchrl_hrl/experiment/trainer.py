"""The training loop: collect, learn, and the hooks around it."""

from __future__ import annotations

import json
import signal
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict
from pathlib import Path
from typing import Any, Protocol

import torch
from tensordict import TensorDictBase
from torchrl.collectors import BaseCollector, MultiAsyncCollector, MultiCollector
from torchrl.envs import EnvBase

from torchrl_hrl import keys
from torchrl_hrl.experiment.acting_state import MultiSyncCollectorState, SingleCollectorState
from torchrl_hrl.experiment.build import (
    make_collector,
    make_compression,
    make_env,
    most_task_reward,
)
from torchrl_hrl.experiment.checkpoint import (
    CHECKPOINT_NAME,
    RUN_OF_A_GROUP,
    CheckpointError,
    load_checkpoint,
    remove_stale_temp_files,
    save_checkpoint,
)
from torchrl_hrl.experiment.config import TrainConfig, TrainRunConfig
from torchrl_hrl.experiment.episodes import EpisodeLog
from torchrl_hrl.experiment.hooks import (
    STOP_SIGNALS,
    Checkpointer,
    EpisodeCSV,
    Hook,
    ProgressBar,
    ScalarLogger,
    SignalStop,
)
from torchrl_hrl.experiment.resume_policy import resume_changes
from torchrl_hrl.experiment.summary import summarise
from torchrl_hrl.experiment.warmup import needs_warm_up, warm_up, with_saved_regions
from torchrl_hrl.learner import NonFiniteUpdateError

__all__ = [
    "EPISODES_CSV",
    "STAGES",
    "STOP_SIGNALS",
    "SUMMARY_JSON",
    "HRLTrainer",
    "Trainer",
    "TrainingInterrupted",
    "Updater",
]

EPISODES_CSV = "episodes.csv"
SUMMARY_JSON = "summary.json"
#: The stages of the loop hooks register at, in the order they run (see
#: :mod:`~torchrl_hrl.experiment.hooks`).
STAGES = ("setup", "pre_steps_log", "post_steps_log", "post_batch", "shutdown")


class TrainingInterrupted(RuntimeError):
    """SIGINT or SIGTERM stopped the run at a batch boundary; its checkpoint is written (when
    the trainer has a checkpoint file)."""

    def __init__(self, signal_number: int, episodes: int, checkpoint: Path | None) -> None:
        self.signal_number, self.episodes, self.checkpoint = signal_number, episodes, checkpoint
        name = signal.Signals(signal_number).name
        written = (
            f"checkpoint {checkpoint} written (resume={checkpoint.parent} continues the run)"
            if checkpoint is not None
            else "no checkpoint (the trainer has no checkpoint file)"
        )
        super().__init__(f"{name}: stopped after {episodes} episodes; {written}")


class Stateful(Protocol):
    def state_dict(self) -> Any: ...

    def load_state_dict(self, state: Any) -> None: ...


class Updater(Stateful, Protocol):
    """Every method the trainer calls on a learner (:class:`HRLUpdater`, and the flat
    baselines' :class:`~torchrl_hrl.baselines.flat_learners.PPOUpdater` and
    ``FlatSILUpdater``)."""

    def discover(self, batch: TensorDictBase) -> None:
        """Register what a collected part reveals (the hierarchy's new options)."""

    def learn(self, batch: TensorDictBase, *, episodes: int) -> dict[str, float]:
        """All updates of one learning batch; returns the figures to log."""

    def reset_running(self) -> None:
        """Drop what belongs to the running episodes (a resume that starts fresh ones)."""

    def apply_settings(self, config: TrainConfig) -> None:
        """The continuable settings of ``config`` over those a loaded optimiser and buffer
        brought back (:meth:`Trainer.from_config` on resume)."""

    def progress_figures(self) -> dict:
        """Shown on the progress bar."""

    def summary_figures(self) -> dict:
        """``policy_params``, ``value_params`` and ``options`` of ``summary.json``."""


def _check_env_rows(collector: BaseCollector) -> None:
    """A ``MultiAsyncCollector`` yields one worker's rows at a time: its envs must write
    ``env_row`` (:class:`~torchrl_hrl.envs.EnvRowIndex`), which tells the learner whose rows a
    batch holds. Each env factory is called once to read its spec (torch's random state is
    kept: a factory may seed it)."""
    if not isinstance(collector, MultiAsyncCollector):
        return
    factories = collector.create_env_fn
    kwargs = getattr(collector, "create_env_kwargs", None) or [{}] * len(factories)
    for index, (factory, factory_kwargs) in enumerate(zip(factories, kwargs)):
        built = not isinstance(factory, EnvBase)
        with torch.random.fork_rng(devices=[]):
            env = factory(**(factory_kwargs or {})) if built else factory
        try:
            has_rows = keys.ENV_ROW in env.observation_spec.keys(True, True)
        finally:
            if built:
                env.close()
        if not has_rows:
            raise ValueError(
                f"MultiAsyncCollector: the env of worker {index} has no {keys.ENV_ROW!r}; end "
                "each worker's env with torchrl_hrl.envs.EnvRowIndex(first_row=worker * B), "
                "which tells the learner whose rows an asynchronous batch holds"
            )


def _shut_down(collector: BaseCollector) -> None:
    """Shut ``collector`` down with its weight sync schemes. torchrl 0.15.0's
    ``MultiCollector.shutdown()`` leaves the schemes open; a scheme whose queues never carried
    weights (a run stopped before its first sync) is then closed by its ``__del__`` during the
    interpreter's exit, which starts a queue thread there and hangs the exit for good. No
    public API lists a collector's schemes: ``_weight_sync_schemes`` is read here, only here."""
    collector.shutdown()
    for scheme in (getattr(collector, "_weight_sync_schemes", None) or {}).values():
        scheme.shutdown()


def _rows_by_time(part: TensorDictBase) -> TensorDictBase:
    """A collected part as ``[rows, T]``: a stock ``MultiSyncCollector`` stacks its workers'
    ``[B, T]`` parts into ``[W, B, T]``; an unbatched env's part is ``[T]``."""
    if part.ndim == 2:
        return part
    return part.reshape(-1, part.shape[-1])


def _shares_storage(part: TensorDictBase, earlier: TensorDictBase) -> bool:
    """Whether ``part``'s first leaf lies in ``earlier``'s memory: the collector yields one
    buffer every time. torchrl's collectors clone or concatenate what they yield unless
    ``return_same_td=True``, so their parts can be kept until the batch is whole."""
    key = next(iter(part.keys(True, True)))
    return part.get(key).untyped_storage().data_ptr() == (
        earlier.get(key).untyped_storage().data_ptr()
    )


class _ActingSide:
    """The ``acting`` component: the collector's exact state when the trainer has one,
    otherwise (or when the checkpoint holds none) fresh episodes, whose option segments the
    learner then drops; either way a multi-process collector's workers get the loaded
    weights."""

    def __init__(self, trainer: Trainer) -> None:
        self.trainer = trainer

    def state_dict(self) -> dict | None:
        acting = self.trainer.acting_state
        return None if acting is None else acting.state_dict()

    def load_state_dict(self, state: dict | None) -> None:
        trainer = self.trainer
        if trainer.acting_state is not None and state is not None:
            trainer.acting_state.load_state_dict(state)
        else:  # fresh episodes: what the updater holds of the old ones is dropped
            trainer.updater.reset_running()
        if trainer.syncs_weights:
            trainer.collector.update_policy_weights_()


class _Counters:
    """The ``counters`` component: the trainer's env steps, batches and wall time."""

    def __init__(self, trainer: Trainer) -> None:
        self.trainer = trainer

    def state_dict(self) -> dict:
        trainer = self.trainer
        return {
            "env_steps": trainer.env_steps,
            "batches": trainer.batches,
            "wall_s": trainer.wall_before,
        }

    def load_state_dict(self, state: dict) -> None:
        trainer = self.trainer
        trainer.env_steps = state["env_steps"]
        trainer.batches = state["batches"]
        trainer.wall_before = state["wall_s"]


class _TorchRNG:
    """The ``torch_rng`` component: torch's global CPU random state."""

    def state_dict(self) -> torch.Tensor:
        return torch.get_rng_state()

    def load_state_dict(self, state: torch.Tensor) -> None:
        torch.set_rng_state(state)


class Trainer:
    """Runs a collector and an :class:`Updater` (the hierarchy's :class:`HRLUpdater` or a flat
    baseline's) until ``episodes`` episodes have finished or ``env_steps`` are spent. Its loop
    collects and learns; everything else is a hook
    (:mod:`~torchrl_hrl.experiment.hooks`) registered at a stage of the loop, as TorchRL's
    ``Trainer.register_op`` does.

    The collector yields ``[B, T]`` parts (a stock ``MultiSyncCollector``'s ``[W, B, T]`` are
    taken as ``[W * B, T]``); after each the updater discovers the options it reveals (and a
    multi-process collector's workers get the new weights, registry and Q-table included), so
    a new option is usable ``T`` steps after it was seen. Every ``steps_per_batch`` steps the
    parts form one learning batch: record the episodes that ended (the ``pre_steps_log``
    hooks get them), one round of updates, the weight sync, the figures to the
    ``post_steps_log`` hooks, then the ``post_batch`` hooks at the batch boundary.

    Everything needed to continue is a named checkpoint component (:meth:`register_module`):
    ``learner`` (the updater), ``acting`` (the acting side's ``acting_state``, when given),
    ``episodes`` (the episode log), ``counters``, ``torch_rng`` and the hooks' own (the scalar
    logger's ``logger``), next to the ``record`` entries. With a checkpoint file (``run_dir``)
    it is written atomically at the end, when SIGINT or SIGTERM arrive (:class:`SignalStop`:
    the run then stops at the batch boundary and raises :class:`TrainingInterrupted`) and as
    the :class:`Checkpointer` schedules; :meth:`load` continues a run. A non-finite loss or
    gradient stops the run before its optimiser step (:class:`NonFiniteUpdateError`, naming
    the update and the batch) with the last checkpoint untouched. With ``acting_state`` (one
    process, or ``MultiSyncCollector`` workers, over an env that saves its episodes) a resumed
    run ends exactly as the uninterrupted one would; without it the resumed run starts fresh
    episodes and drops the unfinished option segments of the old ones.

    Args:
        collector: yields ``[B, T]`` (or ``[W, B, T]``) batches from the policy of
            ``updater.agent``. A ``MultiAsyncCollector`` whose envs do not write ``env_row``
            (:class:`~torchrl_hrl.envs.EnvRowIndex`) is refused (``ValueError``).
        updater: learns from each batch.
        steps_per_batch: steps of a learning batch, a multiple of the collector's ``T``;
            ``None``: the collector's batches as they are.

    Keyword Args:
        episodes: the run stops after exactly this many finished episodes; ``None``: when
            ``env_steps`` are spent.
        env_steps: the run stops at the end of the batch that reaches this many env steps
            (whichever of the two budgets is spent first); ``None``: no env-step budget.
        run_dir: where ``episodes.csv`` (:class:`EpisodeCSV`), ``summary.json`` and the
            checkpoint go; ``None``: none of them.
        checkpoint_every: with ``run_dir``, episodes between checkpoints (a
            :class:`Checkpointer`; one at the end in any case); 0 = end only.
        logger: per-batch scalars: any torchrl logger (``CSVLogger``, ``TensorboardLogger``,
            ``WandbLogger``: anything with ``log_scalar``), a
            :class:`~torchrl_hrl.experiment.LoggerConfig` (its backend under ``run_dir``) or a
            :class:`ScalarLogger` hook; ``None`` logs nothing.
        progress: show a progress bar over episodes (:class:`ProgressBar`).
        stop_on_signals: SIGINT and SIGTERM stop the run at the next batch boundary
            (:class:`SignalStop`).
        hooks: more hooks, registered after those above.
        acting_state: the collector's exact state, e.g.
            :class:`~torchrl_hrl.experiment.acting_state.SingleCollectorState` or
            :class:`~torchrl_hrl.experiment.acting_state.MultiSyncCollectorState`; its
            ``state_dict()`` may return ``None`` (nothing to continue: fresh episodes).
        record: extra entries of ``summary.json`` and of the checkpoint (the recipe puts the
            config and the resume changes there).
        most_task_reward: the most task reward of an episode (the env's task events), which
            ``summary.json``'s ``env_steps_to_reward90`` takes 90% of; ``None`` leaves that
            figure out.

    Examples:
        >>> from torchrl_hrl.experiment import Trainer, TrainConfig
        >>> trainer = Trainer.from_config(  # doctest: +SKIP
        ...     TrainConfig(episodes=20), "runs/demo")
        >>> trainer.train()["final100_reward"]  # doctest: +SKIP

        Built from objects, with a torchrl logger:

        >>> from torchrl.record.loggers import CSVLogger
        >>> trainer = Trainer(  # doctest: +SKIP
        ...     collector, learner, episodes=200, logger=CSVLogger("run", log_dir="logs"))
    """

    def __init__(
        self,
        collector: BaseCollector,
        updater: Updater,
        *,
        steps_per_batch: int | None = None,
        episodes: int | None = None,
        env_steps: int | None = None,
        run_dir: str | Path | None = None,
        checkpoint_every: int = 250,
        logger: Any = None,
        progress: bool = True,
        stop_on_signals: bool = True,
        hooks: Iterable[Hook] = (),
        acting_state: Stateful | None = None,
        record: dict | None = None,
        most_task_reward: int | None = None,
    ) -> None:
        if episodes is None and env_steps is None:
            raise ValueError("a run needs a budget: episodes, env_steps or both.")
        for name, value in (("episodes", episodes), ("env_steps", env_steps)):
            if value is not None and value < 1:
                raise ValueError(f"{name} must be >= 1 or None, got {value}.")
        if checkpoint_every < 0:
            raise ValueError(f"checkpoint_every must be >= 0, got {checkpoint_every}.")
        _check_env_rows(collector)
        self.collector = collector
        self.updater = updater
        self.steps_per_batch = steps_per_batch
        self.run_dir = None if run_dir is None else Path(run_dir)
        self.checkpoint_path = None if run_dir is None else self.run_dir / CHECKPOINT_NAME
        self.acting_state = acting_state
        self.record = record or {}
        self.most_task_reward = most_task_reward
        self.syncs_weights = isinstance(collector, MultiCollector)
        self.episodes = EpisodeLog(limit=episodes)
        self.env_step_budget = env_steps
        self.env_steps = 0
        self.batches = 0
        self.wall_before = 0.0
        self.stop_signal: int | None = None
        self._ops: dict[str, list[tuple[Callable, dict]]] = {stage: [] for stage in STAGES}
        self._modules: dict[str, Stateful] = {}
        for name, module in (
            ("learner", updater),
            ("acting", _ActingSide(self)),
            ("episodes", self.episodes),
            ("counters", _Counters(self)),
            ("torch_rng", _TorchRNG()),
        ):
            self.register_module(name, module)
        if self.run_dir is not None:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            self._add(EpisodeCSV(self.run_dir / EPISODES_CSV))
            if checkpoint_every > 0:
                self._add(Checkpointer(every=checkpoint_every))
        if logger is not None:
            if not isinstance(logger, ScalarLogger):  # a LoggerConfig's writes under run_dir
                logger = ScalarLogger(logger, self.run_dir)
            self._add(logger)
        if progress:
            self._add(ProgressBar())
        if stop_on_signals:
            self._add(SignalStop())
        for hook in hooks:
            self._add(hook)

    # ----------------------------------------------------------------------------- hooks
    def register_op(self, stage: str, op: Callable, **kwargs) -> None:
        """Run ``op`` at ``stage`` (one of :data:`STAGES`), after the ops registered there
        before it, with ``kwargs`` after the stage's own arguments."""
        if stage not in self._ops:
            raise ValueError(f"unknown stage {stage!r}; the stages are {', '.join(STAGES)}")
        self._ops[stage].append((op, kwargs))

    def _add(self, hook: Hook) -> None:
        hook.register(self)  # the hook registers its ops and its state, as torchrl's do

    def register_module(self, name: str, module: Stateful) -> None:
        """Save ``module``'s ``state_dict()`` under ``name`` in every checkpoint and restore it
        with ``load_state_dict`` on load, in the order of registration."""
        if name in self._modules or name in self.record:
            raise RuntimeError(f"{name} is already registered, choose a different name.")
        for method in ("state_dict", "load_state_dict"):
            if not callable(getattr(module, method, None)):
                raise TypeError(f"checkpoint component {name!r} has no {method}()")
        self._modules[name] = module

    @property
    def modules(self) -> dict[str, Stateful]:
        """The named checkpoint components, in the order they are loaded."""
        return dict(self._modules)

    def _run(self, stage: str, *args) -> None:
        for op, kwargs in self._ops[stage]:
            op(*args, **kwargs)

    def request_stop(self, signal_number: int) -> None:
        """Stop at the next batch boundary, writing the checkpoint, and raise
        :class:`TrainingInterrupted` for ``signal_number``."""
        self.stop_signal = signal_number

    @classmethod
    def from_config(cls, config: TrainConfig, run_dir: str | Path) -> Trainer:
        """The recipe's run: every part built once from ``config``, by its env family and its
        agent kind. With ``config.resume`` the checkpoint there is read and its config compared
        first (a change :mod:`~torchrl_hrl.experiment.resume_policy` refuses raises before
        anything is built), then loaded, with the continuable changes applied and recorded."""
        if getattr(config, "seeds", None) is not None:
            raise ValueError(
                "seeds: a seed group is trained by torchrl_hrl.experiment.seed_group.run_group, "
                "one trainer per seed"
            )
        if isinstance(config, TrainRunConfig):  # the train recipe's: its run's part
            config = config.train_config()
        saved, changes, warm, warmup_record = None, [], None, {}
        if config.resume is not None:
            path = Path(config.resume) / CHECKPOINT_NAME
            saved = load_checkpoint(path)
            if RUN_OF_A_GROUP in saved:
                raise CheckpointError(
                    f"{path}: the agent of a run of a batched seed group, which evaluates but "
                    "does not resume alone; resume=<the group's directory> continues the group"
                )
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
        updater = learner.updater
        # one process, or multisync workers, over an env that saves its running episodes
        # (Key-Door-Treasure's): a resumed run continues them; MiniGrid and gymnasium runs, and
        # multiasync ones, resume with fresh episodes
        acting_state = SingleCollectorState.of(collector) or MultiSyncCollectorState.of(collector)
        trainer = cls(
            collector,
            updater,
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
            most_task_reward=most_task_reward(config),
        )
        if warm is not None:
            trainer.start_after(warm.rollout, wall_s=warm.wall_s)
        if saved is not None:
            trainer.load_state_dict(saved)
            # the loaded optimiser and buffer carry the old settings: the new ones win
            updater.apply_settings(config)
        return trainer

    def start_after(self, rollout: TensorDictBase, *, wall_s: float) -> None:
        """Count a warm-up ``rollout`` (``[B, T]``, before the learner acted) as the run's first
        env steps and episodes: its finished episodes are the first rows of the episode log."""
        self.episodes.record(rollout, wall_s, env_steps=self.env_steps)
        self.env_steps += rollout.numel()
        self.wall_before += wall_s

    # ----------------------------------------------------------------------------- loop
    def train(self) -> dict:
        """Run until the budget is spent; returns the summary. However it ends, the collector
        (a multi-process one's workers) is shut down.

        Raises:
            TrainingInterrupted: a stop was requested (SIGINT or SIGTERM); the checkpoint at
                the batch boundary after it is written.
            NonFiniteUpdateError: a loss or gradient was not finite; nothing of that batch was
                applied or saved.
        """
        if self.checkpoint_path is not None:
            remove_stale_temp_files(self.checkpoint_path.parent, self.checkpoint_path.name)
        start = time.perf_counter() - self.wall_before
        parts = iter(self.collector)
        try:
            try:
                self._run("setup")
                while not self.budget_spent:
                    if self.stop_signal is not None:
                        self.wall_before = time.perf_counter() - start
                        checkpoint = self.save()
                        raise TrainingInterrupted(self.stop_signal, self.episodes.count, checkpoint)
                    batch = self.collect_batch(parts)
                    self._process(batch, time.perf_counter() - start)
                    self.wall_before = time.perf_counter() - start
                    if not self.budget_spent:
                        self._run("post_batch")
            finally:
                self._run("shutdown")
            self.wall_before = time.perf_counter() - start
            self.save()
            summary = self.write_summary()
        finally:  # however the run ended: a multi-process collector's workers are shut down
            _shut_down(self.collector)
        return summary

    @property
    def budget_spent(self) -> bool:
        """The episode budget, or the env-step budget, is spent."""
        budget = self.env_step_budget
        return self.episodes.full or (budget is not None and self.env_steps >= budget)

    def collect_batch(self, parts) -> TensorDictBase:
        """One learning batch from the collector's parts, discovering after each part."""
        collected, steps = [], 0
        while True:
            part = _rows_by_time(next(parts))
            self.updater.discover(part)
            if getattr(self.collector, "return_same_td", False):
                part = part.clone()  # the collector writes its next part into this one
            elif collected and _shares_storage(part, collected[-1]):
                raise RuntimeError(
                    "the collector yielded its last part's memory again: a collector that "
                    "writes every part into one buffer must say so with return_same_td=True"
                )
            collected.append(part)
            steps += part.shape[-1]
            last = self.steps_per_batch is None or steps >= self.steps_per_batch
            if last:
                # one part is used as it is; several are joined in one pass (a cat per key
                # costs a quarter of writing each part into a preallocated batch)
                return collected[0] if len(collected) == 1 else torch.cat(collected, dim=-1)
            if self.syncs_weights:  # after the last part, the updates come first
                self.collector.update_policy_weights_()

    def _record(self, batch: TensorDictBase, wall_s: float) -> list:
        """The episodes that ended in ``batch``, into the episode log; returns the new rows."""
        return self.episodes.record(batch, wall_s, env_steps=self.env_steps)

    def _learn(self, batch: TensorDictBase) -> dict[str, float]:
        """One round of updates on ``batch``; returns the figures to log."""
        return self.updater.learn(batch, episodes=self.episodes.ended)

    def _process(self, batch: TensorDictBase, wall_s: float) -> list:
        """Record the batch's episodes, learn from it, sync the workers; the log hooks run."""
        new_rows = self._record(batch, wall_s)
        self.env_steps += batch.numel()
        self.batches += 1
        self._run("pre_steps_log", new_rows)
        try:
            figures = self._learn(batch)
        except NonFiniteUpdateError as error:
            if self.checkpoint_path is None:
                kept = "this trainer writes no checkpoint"
            elif self.checkpoint_path.is_file():
                kept = f"the last checkpoint in {self.run_dir} is from before it"
            else:
                kept = f"it came before the first checkpoint: {self.run_dir} holds none"
            raise NonFiniteUpdateError(
                f"batch {self.batches} (env steps {self.env_steps}): {error}; {kept}"
            ) from None
        if self.syncs_weights:
            self.collector.update_policy_weights_()
        self._run("post_steps_log", figures)
        return new_rows

    def write_summary(self) -> dict:
        """The run's :meth:`summary`, written as ``summary.json`` when the trainer has a
        run directory; returned."""
        summary = self.summary()
        if self.run_dir is not None:
            (self.run_dir / SUMMARY_JSON).write_text(json.dumps(summary, indent=2) + "\n")
        return summary

    def summary(self) -> dict:
        return {
            **summarise(
                self.episodes,
                env_steps=self.env_steps,
                wall_s=self.wall_before,
                most_task_reward=self.most_task_reward,
            ),
            **self.updater.summary_figures(),
            **self.record,
        }

    # ----------------------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict:
        """The ``record`` entries and each component's state under its name."""
        return {
            **self.record,
            **{name: module.state_dict() for name, module in self._modules.items()},
        }

    def save(self) -> Path | None:
        """Write :meth:`state_dict` to the checkpoint file (``None``: the trainer has none)."""
        if self.checkpoint_path is None:
            return None
        return save_checkpoint(self.state_dict(), self.checkpoint_path)

    def load(self, path: str | Path) -> None:
        """Continue from a checkpoint file (:class:`CheckpointError`: one line on why not)."""
        self.load_state_dict(load_checkpoint(path))

    def load_state_dict(self, state: dict) -> None:
        """Continue from :meth:`state_dict`'s output, component by component in the order of
        registration. A checkpoint written before hooks had named components (format 2, this
        layout less the hooks') loads as well: each such hook supplies its state from it
        (``state_before_hooks``). A component missing otherwise raises
        :class:`CheckpointError`."""
        for name, module in self._modules.items():
            if name in state:
                module_state = state[name]
            elif callable(getattr(module, "state_before_hooks", None)):
                module_state = module.state_before_hooks(state)
            else:
                saved = sorted(key for key in state if key != "format_version")
                raise CheckpointError(
                    f"checkpoint has no {name!r} component (it holds {', '.join(saved)})"
                )
            module.load_state_dict(module_state)


#: The name before the trainer ran every agent.
HRLTrainer = Trainer
