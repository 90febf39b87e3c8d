"""Runs nested in an experiment's directory, trained one after the other in one process: the
tasks of a transfer run (:mod:`~torchrl_hrl.experiment.transfer`) and the seeds of a seed group
(:mod:`~torchrl_hrl.experiment.seed_group`). What both need: opening the experiment's directory
(:func:`open_nested_directory`, by the experiment's :class:`NestedLayout`), removing a nested
run's files, the first key in which a resumed experiment's settings differ from those it was
started with, and an atomic JSON write."""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from torchrl_hrl.experiment.run_directory import (
    RunDirectoryError,
    RunLock,
    refuse_links,
    remove_run_files,
)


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


@dataclass(frozen=True)
class NestedLayout:
    """How an experiment files its nested runs."""

    what: str  # the experiment, as its messages name it: "transfer run", "seed group"
    manifest: str  # the file of what it was started with, which its resume must match
    result: str  # the file written once every run is done
    folders: str  # the glob of its nested runs' folders: "task[0-9]*", "seed[0-9]*"
    sub_runs: tuple[str, ...] = ()  # runs inside each folder, besides the folder's own
    own_files: tuple[str, ...] = ()  # its other files (a batched seed group's checkpoint)

    def nested(self, directory: Path) -> list[str]:
        """The names of the nested runs' folders in ``directory``."""
        return sorted(path.name for path in directory.glob(self.folders))

    def holds(self, directory: Path) -> bool:
        """Whether ``directory`` holds anything such an experiment writes."""
        written = [directory / name for name in (self.result, self.manifest, *self.own_files)]
        return any(path.exists() for path in written) or bool(self.nested(directory))

    def remove(self, directory: Path) -> None:
        """The experiment's files and its runs' own: a file of the user's stays."""
        for name in (self.result, self.manifest, *self.own_files):
            (directory / name).unlink(missing_ok=True)
        for folder in self.nested(directory):
            for sub_run in self.sub_runs:
                remove_nested_run(directory / folder / sub_run)
            remove_nested_run(directory / folder)


def open_nested_directory(
    directory: Path,
    layout: NestedLayout,
    started_with: dict,
    *,
    overwrite: bool,
    resume: bool,
    check_resumable: Callable[[Path, dict], None],
    occupied: Callable[[Path], str],
) -> RunLock:
    """Locks ``directory`` (:class:`~torchrl_hrl.experiment.run_directory.RunLock`) for one
    experiment of ``layout``.

    Nested folders without the experiment's manifest, and symlinks among its files, are refused
    either way. A resumed experiment is checked by ``check_resumable(directory,
    started_with)``. A fresh one refuses a directory holding such an experiment unless
    ``overwrite``, which removes it (:meth:`NestedLayout.remove`); ``occupied(directory)`` says
    what it holds. Then ``started_with`` is written as the manifest. Raises
    :class:`~torchrl_hrl.experiment.RunDirectoryError` (one line); the caller releases the lock.
    """
    directory = Path(directory)
    if resume and not directory.is_dir():  # a mistyped path: refused, not created
        raise RunDirectoryError(f"{directory}: no such {layout.what} directory to resume")
    lock = RunLock(directory).acquire()
    try:
        folders = layout.nested(directory)
        refuse_links(directory, [layout.result, layout.manifest, *layout.own_files, *folders])
        if folders and not (directory / layout.manifest).is_file():
            raise RunDirectoryError(
                f"{directory}: holds {', '.join(folders)} but no {layout.manifest}, so they are "
                f"not a {layout.what}'s; move them away or choose another hydra.run.dir"
            )
        if resume:
            check_resumable(directory, started_with)
            return lock
        if layout.holds(directory):
            if not overwrite:
                raise RunDirectoryError(
                    f"{directory}: holds {occupied(directory)}; overwrite=true replaces it, or "
                    "choose another hydra.run.dir"
                )
            layout.remove(directory)
        write_json(directory / layout.manifest, started_with)
    except BaseException:
        lock.release()
        raise
    return lock
