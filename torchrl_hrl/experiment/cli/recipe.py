"""What the recipes share around a run: one-line stops with their exit codes (naming the job in
a sweep), removing the directories Hydra made for a refused run, the run directory's lock, and
writing ``config.yaml``.

Exit codes of ``recipes/train.py`` and ``recipes/transfer.py``:

====== ==================================================================================
0      done
1      a non-finite number stopped the run (its last checkpoint, if it wrote one, resumes)
2      refused before anything was written (one line on stderr: a bad value or key, a
       missing package, a machine too small, a locked or occupied directory, a checkpoint
       that cannot be resumed, a config that cannot transfer)
3      the file system refused a write (read-only, full, a file too large, no permission:
       one line naming the file; a checkpoint already written stays whole)
128+N  stopped by signal N after writing a checkpoint (``resume=<dir>`` continues)
====== ==================================================================================

A job of a sweep (``-m``) that is refused or stopped prints its line prefixed
``job #<n> (<overrides>):``; the other jobs run to the end and the sweep exits 1 with that line
again (a signal: the running jobs checkpoint, none other starts, exit 128 + N; sweep_stop.py).
"""

from __future__ import annotations

import errno
import os
import signal
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path
from typing import NoReturn

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchrl_hrl.experiment.checkpoint import CheckpointError
from torchrl_hrl.experiment.cli.command_line import (
    check_command_line,
    check_machine_once,
    unwritable_directory,
    validated_config,
)
from torchrl_hrl.experiment.cli.process_exit import leave_after
from torchrl_hrl.experiment.cli.sweep_jobs import JobFailed, job_label
from torchrl_hrl.experiment.cli.sweep_stop import (
    JobSignals,
    job_stop_directory,
    record_stopped_job,
    run_sweep,
)
from torchrl_hrl.experiment.config import TrainConfig, TrainRunConfig
from torchrl_hrl.experiment.resume_policy import ResumeRefusedError
from torchrl_hrl.experiment.run_directory import CONFIG_YAML, RunDirectoryError, open_run_directory
from torchrl_hrl.experiment.seed_group import MANIFEST_JSON as GROUP_MANIFEST
from torchrl_hrl.experiment.seed_group import started_batched
from torchrl_hrl.experiment.trainer import TrainingInterrupted
from torchrl_hrl.learner import NonFiniteUpdateError


def stop(message: str, code: int) -> None:
    """One line on stderr, then exit with ``code``. In a job of a sweep the line names the job,
    and a refusal or a failed run (``code`` under 128) raises :class:`JobFailed` instead: the
    sweep's other jobs run on, then the sweep exits 1 repeating the line. A job stopped by a
    signal (``code`` 128 + N) under the joblib, fork or basic launcher does the same and stops
    the sweep (torchrl_hrl/experiment/cli/sweep_stop.py); under another launcher it exits with
    ``code``."""
    label = job_label()
    line = f"{label}{message}"
    print(line, file=sys.stderr, flush=True)
    if label and code >= 128 and job_stop_directory() is not None:
        record_stopped_job(line, code - 128)
        raise JobFailed(line)
    if label and code < 128:
        raise JobFailed(line)
    sys.exit(code)


def refuse(message: str) -> None:
    stop(message, 2)


#: What a file system says when it cannot take the run's files: one line, exit 3, not a
#: traceback (checkpoints are written atomically, so the last one stays whole).
FILE_SYSTEM_ERRORS = frozenset(
    {errno.EROFS, errno.ENOSPC, errno.EFBIG, errno.EDQUOT, errno.EACCES, errno.EPERM}
)


def stop_on_file_system_error(error: OSError, cfg: DictConfig) -> None:
    """Stops with exit code 3 and one line naming the run directory (and the file, when the
    error names one) for :data:`FILE_SYSTEM_ERRORS`; re-raises any other ``OSError``."""
    if error.errno not in FILE_SYSTEM_ERRORS:
        raise error
    run_dir = cfg.get("resume") or HydraConfig.get().runtime.output_dir
    where = f"{error.filename}: " if error.filename else ""
    stop(f"file system error in {run_dir}: {where}{error.strerror}", 3)


def remove_if_empty(directory: Path) -> None:
    """Hydra creates the run directory (and its parents) before the job starts: a refused run,
    or one resumed elsewhere, leaves none of them behind. Stops at the working directory."""
    top = Path.cwd().resolve()
    directory = directory.resolve()
    while directory != top and top in directory.parents:
        try:
            directory.rmdir()
        except OSError:  # missing or holding something: not ours to remove
            return
        directory = directory.parent


def write_config(run_dir: Path, config: TrainConfig) -> None:
    """``config.yaml``: the config the run continues with, written atomically."""
    tmp = run_dir / f".{CONFIG_YAML}.{os.getpid()}.tmp"
    tmp.write_text(OmegaConf.to_yaml(OmegaConf.create(asdict(config))))
    os.replace(tmp, run_dir / CONFIG_YAML)


def start(main: Callable[[], object], argv: list[str], **check: object) -> NoReturn:
    """The recipe's ``__main__``: the whole command line checked (every job of a sweep) and
    refused in one line, exit 2, or an unwritable run directory, exit 3, before Hydra runs
    ``main``; then ``main`` under the sweep's signal handling; the process ends through
    :func:`~torchrl_hrl.experiment.cli.process_exit.leave`."""

    def checked_then_run() -> None:
        refusal = check_command_line(argv, **check)
        if refusal is not None:
            refuse(refusal)
        unwritable = unwritable_directory(argv)
        if unwritable is not None:
            stop(unwritable, 3)
        run_sweep(main)

    leave_after(checked_then_run)


@contextmanager
def job(cfg: DictConfig) -> Iterator[JobSignals]:
    """One run, or one job of a sweep: a signal while it is checked and built stops its trainer
    at the first batch (:class:`JobSignals`; the sweep's stop watches it too); a file system
    that refuses a write stops it in one line with exit code 3."""
    with JobSignals() as signals:
        try:
            yield signals
        except OSError as error:
            stop_on_file_system_error(error, cfg)


def hydra_directory() -> Path:
    """The directory Hydra made for this job."""
    return Path(HydraConfig.get().runtime.output_dir)


def accepted_config(cfg: DictConfig, root: type = TrainRunConfig, check=check_machine_once):
    """The composed config, validated (as ``root``) and checked against this machine (``check``);
    a bad value is refused in one line, and Hydra's directory for the job is removed."""
    try:
        config = validated_config(cfg, root)
        check(config)
    except ValueError as error:
        remove_if_empty(hydra_directory())
        refuse(f"config error: {error}")
    return config


@contextmanager
def run_directory(config: TrainConfig) -> Iterator[Path]:
    """The run's directory (``resume=``'s, else Hydra's), locked while the run writes it; an
    occupied or locked one is refused in one line, leaving no directory behind."""
    hydra_dir = hydra_directory()
    run_dir = Path(config.resume) if config.resume else hydra_dir
    try:
        lock = open_run_directory(
            run_dir, resume=config.resume is not None, overwrite=config.overwrite
        )
    except RunDirectoryError as error:
        remove_if_empty(hydra_dir)
        remove_if_empty(run_dir)
        refuse(f"run directory error: {error}")
    if hydra_dir != run_dir:
        remove_if_empty(hydra_dir)
    try:
        yield run_dir
    finally:
        lock.release()


@contextmanager
def stops_in_one_line() -> Iterator[None]:
    """A run's ends other than done as their one line and exit code: a checkpoint or resume
    refused (2), a non-finite number (1), a signal (128 + N)."""
    try:
        yield
    except CheckpointError as error:  # missing, corrupt or damaged checkpoint
        refuse(f"checkpoint error: {error}")
    except ResumeRefusedError as error:
        refuse(f"config error: {error}")
    except TrainingInterrupted as interrupted:
        stop(str(interrupted), 128 + interrupted.signal_number)
    except NonFiniteUpdateError as error:
        stop(f"training error: {error}", 1)


def announce(run_dir: Path, labels: list, job: JobSignals):
    """The ``on_start`` hook of a transfer run: one line per run as it starts (with its task's
    label), and the run's trainer handed to the sweep's stop."""

    def on_start(position: int, variant: str, trainer) -> None:
        job.watch(trainer)
        where = trainer.run_dir.relative_to(run_dir)
        print(f"task {position} (env task {labels[position]}, {variant}): {where}", flush=True)

    return on_start


def resumes_a_group(config: TrainRunConfig) -> bool:
    """Whether ``config.resume`` names a seed group's directory (it holds the group's
    manifest), which ``resume=`` alone continues with the group's seeds."""
    return config.resume is not None and (Path(config.resume) / GROUP_MANIFEST).is_file()


def refuse_a_batched_groups_run(config: TrainRunConfig) -> None:
    """Refuses, in one line, a ``resume=`` that names one run of a batched seed group: one
    learner holds all of its runs, so the group resumes as a group (its run's own checkpoint
    holds the agent alone, for evaluation)."""
    if config.resume is None or config.seeds is not None:
        return
    group = Path(config.resume).parent
    if (group / GROUP_MANIFEST).is_file() and started_batched(group):
        remove_if_empty(hydra_directory())
        refuse(
            f"{config.resume}: a run of the batched seed group {group}, which resumes as a "
            f"group: resume={group}"
        )


def announce_seed(group_dir: Path, job: JobSignals):
    """The ``on_start`` hook of a seed group: one line per run as it starts, the run's trainer
    handed to the sweep's stop, and the run's ``config.yaml`` written."""

    def on_start(seed: int, config: TrainConfig, trainer) -> None:
        job.watch(trainer)
        write_config(trainer.run_dir, config)
        print(f"seed {seed}: {trainer.run_dir.relative_to(group_dir)}", flush=True)

    return on_start


@contextmanager
def nested_stops_in_one_line(run_dir: Path, what: str) -> Iterator[None]:
    """The ends other than done of an experiment of nested runs (``what``: "transfer run",
    "seed group") as their one line and exit code: its directory, or a run's checkpoint,
    refused (2), a non-finite number (1), a signal (128 + N, naming the run it stopped in)."""
    try:
        yield
    except RunDirectoryError as error:
        remove_if_empty(run_dir)
        refuse(f"run directory error: {error}")
    except CheckpointError as error:
        refuse(f"checkpoint error: {error}")
    except TrainingInterrupted as interrupted:
        name = signal.Signals(interrupted.signal_number).name
        stopped = interrupted.checkpoint.parent
        stop(
            f"{name}: stopped in {stopped.relative_to(run_dir)} after {interrupted.episodes} "
            f"episodes; its checkpoint is written (resume={run_dir} continues the {what})",
            128 + interrupted.signal_number,
        )
    except NonFiniteUpdateError as error:
        stop(f"training error: {error}", 1)
