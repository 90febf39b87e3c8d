"""Runs nested in an experiment's directory, trained one after the other in one process: the
tasks of a transfer run (:mod:`~torchrl_hrl.experiment.transfer`) and the seeds of a seed group
(:mod:`~torchrl_hrl.experiment.seed_group`). What both need: removing a nested run's files, the
first key in which a resumed experiment's settings differ from those it was started with, and
an atomic JSON write; and, for the transfer run's tasks, the trainer of a nested run that
continues its own checkpoint on resume."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
from pathlib import Path
from typing import Any

from torchrl_hrl.experiment.checkpoint import CHECKPOINT_NAME
from torchrl_hrl.experiment.config import TrainConfig
from torchrl_hrl.experiment.run_directory import remove_run_files
from torchrl_hrl.experiment.trainer import Trainer


def nested_trainer(config: TrainConfig, run_dir: Path, *, resume: bool) -> tuple[Trainer, bool]:
    """The trainer of one nested run and whether it continues a checkpoint: on resume, a run
    that wrote one continues from it (a finished one ends at once); a run stopped before its
    first is started again from nothing, as is every run of a fresh experiment."""
    if resume and (run_dir / CHECKPOINT_NAME).is_file():
        continued = dataclasses.replace(config, resume=str(run_dir))
        return Trainer.from_config(continued, run_dir), True
    remove_nested_run(run_dir)
    return Trainer.from_config(config, run_dir), False


def remove_nested_run(run_dir: Path) -> None:
    """The files one nested run wrote, and ``run_dir`` if that empties it: a file of the user's
    there stays."""
    if run_dir.is_dir():
        remove_run_files(run_dir)
        with contextlib.suppress(OSError):
            run_dir.rmdir()


def first_difference(saved: Any, current: Any, path: str = "") -> str | None:
    """The dotted key of the first entry where ``saved`` and ``current`` differ, or None (a
    ``config.`` prefix is left out)."""
    if isinstance(saved, dict) and isinstance(current, dict):
        for key in sorted(saved.keys() | current.keys()):
            found = first_difference(saved.get(key), current.get(key), f"{path}{key}.")
            if found is not None:
                return found
        return None
    return None if saved == current else path.rstrip(".").removeprefix("config.")


def write_json(path: Path, data: dict) -> None:
    """``data`` as indented JSON at ``path``, written atomically (a temporary file, renamed)."""
    tmp = path.parent / f".{path.name}.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)
