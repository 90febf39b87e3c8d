"""Train the hierarchical agent on Key-Door-Treasure.

    python recipes/train.py                                   # 8x8, separate networks, seed 0
    python recipes/train.py env=kdt16 worker=multihead seed=3
    python recipes/train.py -m env=kdt8,kdt16 worker=separate,multihead seed=0,1,2,3,4
    python recipes/train.py resume=runs/kdt8-separate-seed0-1a2b3c4d   # continue a run
    python recipes/train.py collector.kind=multisync collector.workers=2  # two env processes

A run directory is ``runs/<env>-<worker>-seed<seed>-<digest>``, the digest being eight hex
digits of the whole config, so runs that differ in any value never share one (sweeps too, under
``multirun/<time>/``). It gets episodes.csv (one row per episode), summary.json, config.yaml,
logs/ and checkpoint.pt, and a .lock while a process writes it. A directory that holds a run is
refused unless ``resume=<dir>`` (continue it; see torchrl_hrl/trainers/resume_policy.py for
what may change) or ``overwrite=true`` (replace it). Ctrl-C or SIGTERM stop the run at the
next batch with a checkpoint. Config groups: env, worker, manager, loss, replay, collector,
logger (see recipes/config_store.py; every field is documented in
torchrl_hrl/trainers/config.py).

Exit codes: 0 done; 2 refused before anything was written (one line on stderr: a bad value or
key, a missing package, a machine too small, a locked or occupied directory, a checkpoint that
cannot be resumed); 1 a non-finite number stopped the run (its last checkpoint, if it wrote one,
resumes); 3 the file system refused a write (read-only, full, a file too large, no permission:
one line naming the file; a checkpoint already written stays whole); 128 + N stopped by signal
N after writing a checkpoint. A sweep (``-m``) runs its jobs in
parallel, one per core (the joblib launcher; ``hydra/launcher=basic``: one after the other,
``=slurm``, ``=ray_cluster``: on a cluster, recipes/config/hydra/launcher/) and writes
``sweep.json`` (its wall time) into the sweep directory; a job refused or stopped by a
non-finite update prints its line, prefixed ``job #<n> (<overrides>):``, the others run to the
end, and the sweep exits 1 with that line again. Ctrl-C or SIGTERM of a joblib or basic sweep
checkpoints its running jobs, starts no other, and exits 128 + N (recipes/sweep_stop.py).
"""

from __future__ import annotations

import errno
import json
import os
import sys
from dataclasses import asdict
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchrl_hrl.trainers import CheckpointError, HRLTrainer, TrainConfig
from torchrl_hrl.trainers.preflight import check_machine
from torchrl_hrl.trainers.resume_policy import ResumeRefusedError
from torchrl_hrl.trainers.run_directory import (
    CONFIG_YAML,
    RunDirectoryError,
    open_run_directory,
)
from torchrl_hrl.trainers.trainer import TrainingInterrupted
from torchrl_hrl.trainers.updates import NonFiniteUpdateError

sys.path.insert(0, str(Path(__file__).parent))
from command_line import check_command_line, unwritable_directory, validated_config  # noqa: E402
from config_store import register_configs  # noqa: E402
from sweep_jobs import JobFailed, export_recipes_path, job_label  # noqa: E402
from sweep_stop import SweepJob, job_stop_directory, record_stopped_job, run_sweep  # noqa: E402

register_configs()
export_recipes_path()


def stop(message: str, code: int) -> None:
    """One line on stderr, then exit with ``code``. In a job of a sweep the line names the job,
    and a refusal or a failed run (``code`` under 128) raises :class:`JobFailed` instead: the
    sweep's other jobs run on, then the sweep exits 1 repeating the line. A job stopped by a
    signal (``code`` 128 + N) under the joblib or basic launcher does the same and stops the
    sweep (recipes/sweep_stop.py); under another launcher it exits with ``code``."""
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


@hydra.main(version_base="1.3", config_path="config", config_name="train")
def main(cfg: DictConfig) -> dict:
    with SweepJob() as job:
        try:
            return train_run(cfg, job)
        except OSError as error:
            stop_on_file_system_error(error, cfg)


def train_run(cfg: DictConfig, job: SweepJob) -> dict:
    """One run (or one job of a sweep): refused, trained, or stopped with its line."""
    hydra_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        config: TrainConfig = validated_config(cfg)
        check_machine(config)
    except ValueError as error:  # a bad value: stop before anything is built, naming the key
        remove_if_empty(hydra_dir)
        refuse(f"config error: {error}")
    torch.set_num_threads(1)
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
        try:
            trainer = HRLTrainer.from_config(config, run_dir)
        except CheckpointError as error:  # missing, corrupt or damaged checkpoint
            refuse(f"checkpoint error: {error}")
        except ResumeRefusedError as error:
            refuse(f"config error: {error}")
        write_config(run_dir, config)
        job.watch(trainer)
        try:
            summary = trainer.train()
        except TrainingInterrupted as interrupted:
            stop(str(interrupted), 128 + interrupted.signal_number)
        except NonFiniteUpdateError as error:
            stop(f"training error: {error}", 1)
    finally:
        lock.release()
    printed = {k: v for k, v in summary.items() if k != "config"}
    print(json.dumps(printed, indent=2))
    print(f"run directory: {run_dir}")
    return summary


if __name__ == "__main__":
    refusal = check_command_line(sys.argv[1:])
    if refusal is not None:
        refuse(refusal)
    unwritable = unwritable_directory(sys.argv[1:])
    if unwritable is not None:
        stop(unwritable, 3)
    run_sweep(main)
