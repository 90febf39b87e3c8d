"""What the recipes share around a run: one-line stops with their exit codes (naming the job in
a sweep), removing the directories Hydra made for a refused run, and writing ``config.yaml``."""

from __future__ import annotations

import errno
import os
import sys
from dataclasses import asdict
from pathlib import Path

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchrl_hrl.experiment.cli.sweep_jobs import JobFailed, job_label
from torchrl_hrl.experiment.cli.sweep_stop import job_stop_directory, record_stopped_job
from torchrl_hrl.experiment.config import TrainConfig
from torchrl_hrl.experiment.run_directory import CONFIG_YAML


def stop(message: str, code: int) -> None:
    """One line on stderr, then exit with ``code``. In a job of a sweep the line names the job,
    and a refusal or a failed run (``code`` under 128) raises :class:`JobFailed` instead: the
    sweep's other jobs run on, then the sweep exits 1 repeating the line. A job stopped by a
    signal (``code`` 128 + N) under the joblib or basic launcher does the same and stops the
    sweep (torchrl_hrl/experiment/cli/sweep_stop.py); under another launcher it exits with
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
