"""What a run does besides collecting and learning, as hooks on a :class:`Trainer`.

Each hook registers its operations at stages of the trainer's loop (as TorchRL's
``torchrl.trainers.Trainer.register_op`` does; the names are TorchRL's where they mean the
same) and owns its state; a hook with state that must survive a resume registers itself as a
named checkpoint component (``trainer.register_module(name, hook)``). The stages, per batch:

======================  =====================================================================
``setup``               before the first batch (also of a resumed run)
``pre_steps_log``       ``op(rows)``: the episodes that ended in the batch, before the updates
``post_steps_log``      ``op(figures)``: the learner's figures, after the updates and the sync
``post_batch``          at the batch boundary, after the logs (what a checkpoint then holds
                        has been logged); not after the last batch
``shutdown``            in a ``finally`` after the loop, however it ended
======================  =====================================================================

:class:`EpisodeCSV` writes ``episodes.csv``, :class:`ScalarLogger` the learner's figures to
any torchrl logger, :class:`ProgressBar` shows the episodes, :class:`Checkpointer` is the
checkpoint schedule and :class:`SignalStop` turns SIGINT / SIGTERM into a stop at the next
batch boundary. A multi-process collector's workers leave those signals to the learner
(:func:`ignore_stop_signals`, started under :func:`stop_signals_held`): a Ctrl-C reaches the
whole process group, and a worker that ended on it would fail the collector before the
learner could checkpoint.
"""

from __future__ import annotations

import csv
import math
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from tqdm import tqdm

from torchrl_hrl.experiment.episodes import EPISODE_FIELDS, EpisodeLog
from torchrl_hrl.experiment.scalar_logger import make_logger, truncate_scalars

if TYPE_CHECKING:
    from torchrl_hrl.experiment.trainer import Trainer

__all__ = [
    "STOP_SIGNALS",
    "Checkpointer",
    "EpisodeCSV",
    "Hook",
    "ProgressBar",
    "ScalarLogger",
    "SignalStop",
    "ignore_stop_signals",
    "stop_signals_held",
]

#: Signals that stop a run at the next batch boundary, with a checkpoint.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def ignore_stop_signals() -> None:
    """A collector worker's ``init_fn``: it ignores :data:`STOP_SIGNALS` (and drops one held
    back while it started), which are the learner's to act on."""
    for number in STOP_SIGNALS:
        signal.signal(number, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)


@contextmanager
def stop_signals_held() -> Iterator[None]:
    """:data:`STOP_SIGNALS` held back (blocked, not lost) in this thread while it starts
    collector workers: a worker starts with them blocked, so one that comes while it imports
    torch cannot end it, until :func:`ignore_stop_signals` ignores them; one that reaches this
    process meanwhile is delivered at the end."""
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


class Hook(Protocol):
    """What :meth:`Trainer.register_hook` asks of a hook."""

    def register(self, trainer: Trainer) -> None:
        """Register the hook's operations at their stages (and its state, if any)."""


class SupportsLogScalar(Protocol):
    """A torchrl logger (``torchrl.record.loggers.CSVLogger``, ``TensorboardLogger``,
    ``WandbLogger``, ...)."""

    def log_scalar(self, name: str, value: float, step: int | None = None) -> None: ...


class EpisodeCSV:
    """Writes ``path`` (the run's ``episodes.csv``): at setup, rewritten from the trainer's
    episode log (so a resumed run logs no episode twice), then each batch's finished episodes
    as they end. Its rows are the trainer's episode log (or ``log``, one run's of a batched
    seed group): it holds no state of its own."""

    def __init__(self, path: str | Path, log: EpisodeLog | None = None) -> None:
        self.path = Path(path)
        self.log = log
        self._handle = None
        self._trainer: Trainer | None = None

    def register(self, trainer: Trainer) -> None:
        self._trainer = trainer
        trainer.register_op("setup", self.open)
        trainer.register_op("pre_steps_log", self.write)
        trainer.register_op("shutdown", self.close)

    def open(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._handle = open(self.path, "w", newline="")
        writer = csv.DictWriter(self._handle, fieldnames=EPISODE_FIELDS)
        writer.writeheader()
        writer.writerows((self._trainer.episodes if self.log is None else self.log).rows)
        self._handle.flush()

    def write(self, rows: list[dict]) -> None:
        if rows:
            csv.DictWriter(self._handle, fieldnames=EPISODE_FIELDS).writerows(rows)
            self._handle.flush()

    def close(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None


class ScalarLogger:
    """The learner's figures of each batch, and the episodes so far, to a torchrl logger, keyed
    by env steps.

    Args:
        logger: any torchrl logger (anything with ``log_scalar(name, value, step)``), or a
            :class:`~torchrl_hrl.experiment.LoggerConfig`, whose backend is then built under
            ``run_dir`` (``csv`` writes ``<run_dir>/logs/scalars/<name>.csv``; ``tensorboard``
            and ``wandb`` need their package, and a clear error says which is missing; ``none``
            logs nothing).
        run_dir: where a ``LoggerConfig``'s logger writes.

    Its state is the env step it has logged up to: a resumed run first drops, from a csv
    logger's files, the rows logged after the checkpoint (a run killed after its last
    checkpoint logged them), so no batch is logged twice.

    Examples:
        >>> from torchrl.record.loggers import CSVLogger
        >>> from torchrl_hrl.experiment.hooks import ScalarLogger
        >>> hook = ScalarLogger(CSVLogger("demo", log_dir="runs/logs"))  # doctest: +SKIP
    """

    def __init__(self, logger: SupportsLogScalar | Any | None, run_dir: str | Path | None = None):
        if logger is not None and not callable(getattr(logger, "log_scalar", None)):
            if not hasattr(logger, "backend"):
                raise TypeError(
                    f"logger: a torchrl logger (with log_scalar) or a LoggerConfig, got "
                    f"{type(logger).__name__}"
                )
            if run_dir is None:
                raise ValueError("ScalarLogger(LoggerConfig, run_dir): run_dir is needed")
            logger = make_logger(logger, Path(run_dir))
        self.logger = logger
        self.step = 0
        self._trainer: Trainer | None = None

    def register(self, trainer: Trainer, name: str = "logger") -> None:
        self._trainer = trainer
        trainer.register_op("post_steps_log", self.log_figures)
        trainer.register_op("shutdown", self.close)
        trainer.register_module(name, self)

    def log_figures(self, figures: dict[str, float]) -> None:
        trainer = self._trainer
        self.log({**figures, "episodes": float(trainer.episodes.count)}, step=trainer.env_steps)

    def log(self, scalars: dict[str, float], *, step: int) -> None:
        if self.logger is not None:
            for name, value in scalars.items():
                self.logger.log_scalar(name, float(value), step=step)
        self.step = step

    def truncate(self, *, step: int) -> None:
        """Keep, in each csv file of the logger, only the well-formed rows logged at or before
        ``step`` (:func:`~torchrl_hrl.experiment.scalar_logger.truncate_scalars`)."""
        truncate_scalars(self.logger, step=step)
        self.step = step

    def close(self) -> None:
        experiment = getattr(self.logger, "experiment", None)
        for handle in getattr(experiment, "files", {}).values():
            handle.close()

    def state_dict(self) -> dict:
        return {"step": self.step}

    def load_state_dict(self, state: dict) -> None:
        self.truncate(step=state["step"])

    @staticmethod
    def state_before_hooks(checkpoint: dict) -> dict:
        """This hook's state in a checkpoint written before hooks had names (which logged up
        to the checkpoint's env steps)."""
        return {"step": checkpoint["counters"]["env_steps"]}


class ProgressBar:
    """A tqdm bar over the episode budget, with the recent episodes' reward and steps and the
    learner's :meth:`~torchrl_hrl.experiment.trainer.Updater.progress_figures`."""

    def __init__(self, *, recent: int = 20) -> None:
        self.recent = recent
        self._bar = None
        self._new = 0
        self._trainer: Trainer | None = None

    def register(self, trainer: Trainer) -> None:
        self._trainer = trainer
        trainer.register_op("setup", self.open)
        trainer.register_op("pre_steps_log", self.count)
        trainer.register_op("post_steps_log", self.show)
        trainer.register_op("shutdown", self.close)

    def open(self) -> None:
        episodes = self._trainer.episodes
        self._bar = tqdm(total=episodes.limit, initial=episodes.count, desc="episodes", unit="ep")

    def count(self, rows: list[dict]) -> None:
        self._new = len(rows)

    def show(self, figures: dict[str, float]) -> None:
        self._bar.update(self._new)
        if self._new:
            recent = self._trainer.episodes.rows[-self.recent :]
            self._bar.set_postfix(
                {
                    "reward": f"{sum(r['task_reward'] for r in recent) / len(recent):.2f}",
                    "steps": f"{sum(r['steps'] for r in recent) / len(recent):.1f}",
                    **self._trainer.updater.progress_figures(),
                }
            )

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


class Checkpointer:
    """The checkpoint schedule: a checkpoint every ``every`` finished episodes, at the first
    batch boundary past each multiple (the trainer itself writes one at the end and when it
    stops on a signal). Its schedule follows the episode count, so it holds no state."""

    def __init__(self, every: int) -> None:
        if every < 1:
            raise ValueError(f"Checkpointer: every must be >= 1 (episodes), got {every}")
        self.every = every
        self._next = math.inf
        self._trainer: Trainer | None = None

    def register(self, trainer: Trainer) -> None:
        self._trainer = trainer
        trainer.register_op("setup", self.plan)
        trainer.register_op("post_batch", self.maybe_save)

    def plan(self) -> None:
        self._next = (self._trainer.episodes.count // self.every + 1) * self.every

    def maybe_save(self) -> None:
        if self._trainer.episodes.count >= self._next:
            self._trainer.save()
            self.plan()


class SignalStop:
    """SIGINT / SIGTERM stop the run at the next batch boundary (:meth:`Trainer.request_stop`),
    which writes the checkpoint and raises
    :class:`~torchrl_hrl.experiment.TrainingInterrupted`. Main thread only: a trainer run in
    another thread keeps the process's handlers. A second signal while stopping is left to the
    previous handler, so a hung run can still be killed. The previous handlers come back at
    shutdown."""

    def __init__(self, signals: tuple[int, ...] = STOP_SIGNALS) -> None:
        self.signals = signals
        self._previous: dict[int, Any] = {}
        self._trainer: Trainer | None = None

    def register(self, trainer: Trainer) -> None:
        self._trainer = trainer
        trainer.register_op("setup", self.install)
        trainer.register_op("shutdown", self.restore)

    def install(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        self._previous = {number: signal.getsignal(number) for number in self.signals}
        for number in self.signals:
            signal.signal(number, self._stop)

    def _stop(self, number: int, frame: Any) -> None:
        if self._trainer.stop_signal is not None:
            signal.signal(number, self._previous[number])
            signal.raise_signal(number)
        self._trainer.request_stop(number)

    def restore(self) -> None:
        for number, handler in self._previous.items():
            signal.signal(number, handler)
        self._previous = {}
