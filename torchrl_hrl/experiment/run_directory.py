"""One run per directory: a lock naming its writer, and no run replaced by accident.

A run directory holds ``episodes.csv``, ``summary.json``, ``checkpoint.pt``, ``config.yaml`` and
``logs/``. :func:`open_run_directory` is the only way the recipe starts writing into one: it
takes the directory's lock (a second writer, on this host or another, stops with one line; the
lock of a process that died is taken over), refuses a directory that already holds a run unless
the run is resumed or ``overwrite`` is asked for, and removes the temporary files a killed save
left behind.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import socket
import time
from pathlib import Path
from typing import Any

from torchrl_hrl.experiment.checkpoint import CHECKPOINT_NAME, remove_stale_temp_files

LOCK_NAME = ".lock"
CONFIG_YAML = "config.yaml"
#: What a run writes into its directory; ``overwrite`` removes exactly these.
RUN_ENTRIES = ("episodes.csv", "summary.json", CHECKPOINT_NAME, CONFIG_YAML, "logs")
#: Config keys that do not change what a run computes, left out of its digest.
UNDIGESTED_KEYS = ("resume", "overwrite", "logger.progress")


class RunDirectoryError(RuntimeError):
    """A run directory is locked by another writer, or holds a run this command would replace."""


def config_digest(config: dict[str, Any]) -> str:
    """Eight hex digits of the SHA-256 of a config (as nested dicts), without
    :data:`UNDIGESTED_KEYS`: runs that differ in any other value get different digests."""
    pruned = json.loads(json.dumps(config, default=str))
    for dotted in UNDIGESTED_KEYS:
        *parents, leaf = dotted.split(".")
        node = pruned
        for parent in parents:
            node = node.get(parent, {})
        node.pop(leaf, None)
    text = json.dumps(pruned, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:8]


def holds_run(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds anything a run writes."""
    return any((run_dir / entry).exists() for entry in RUN_ENTRIES)


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, owned by someone else
        return True
    return True


class RunLock:
    """``<run_dir>/.lock``: the pid, host and start time of the process writing the run.

    Created with ``O_EXCL``, so of two processes starting at once exactly one gets it. A lock
    whose process is gone from this host is stale and taken over; a lock from another host
    cannot be checked from here, so it is refused with the command that clears it.
    """

    def __init__(self, run_dir: Path) -> None:
        self.path = Path(run_dir) / LOCK_NAME
        self.held = False
        self.took_over: dict | None = None  # the stale lock replaced, if any

    def acquire(self) -> RunLock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        owner = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.time()}
        for _ in range(2):  # a second try after removing a stale lock
            try:
                handle = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                holder = self._read()
                if holder is None or not self._is_stale(holder):
                    raise RunDirectoryError(self._held_message(holder)) from None
                self.took_over = holder
                self.path.unlink(missing_ok=True)
                continue
            with os.fdopen(handle, "w") as lock_file:
                json.dump(owner, lock_file)
            self.held = True
            return self
        raise RunDirectoryError(self._held_message(self._read()))

    def release(self) -> None:
        if self.held:
            self.path.unlink(missing_ok=True)
            self.held = False

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc_info) -> None:
        self.release()

    def _read(self) -> dict | None:
        try:
            holder = json.loads(self.path.read_text())
        except (OSError, ValueError):
            return None  # being written right now, or unreadable: treat as held
        return holder if isinstance(holder, dict) else None

    @staticmethod
    def _is_stale(holder: dict) -> bool:
        return holder.get("host") == socket.gethostname() and not _process_alive(
            int(holder.get("pid", -1))
        )

    def _held_message(self, holder: dict | None) -> str:
        run_dir = self.path.parent
        if holder is None:
            return f"{run_dir}: another process is starting a run here ({self.path} exists)"
        started = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(holder.get("started", 0)))
        return (
            f"{run_dir}: in use by pid {holder.get('pid')} on host {holder.get('host')} since "
            f"{started} (if that process is gone, remove {self.path})"
        )


def open_run_directory(run_dir: Path, *, resume: bool, overwrite: bool) -> RunLock:
    """Lock ``run_dir`` for one run and make it ready to write; the caller releases the lock.

    ``resume``: the directory must hold a checkpoint. Otherwise a directory holding a run is
    refused unless ``overwrite``, which removes that run's files. Stale checkpoint temporaries
    are removed either way. Raises :class:`RunDirectoryError` (one line) and leaves the
    directory as it was, apart from the lock taken over from a dead process.
    """
    run_dir = Path(run_dir)
    lock = RunLock(run_dir).acquire()
    try:
        if resume and not (run_dir / CHECKPOINT_NAME).is_file():
            raise RunDirectoryError(f"{run_dir}: no {CHECKPOINT_NAME} to resume from")
        if not resume and not overwrite and holds_run(run_dir):
            state = "a finished run" if (run_dir / "summary.json").exists() else "a run"
            raise RunDirectoryError(
                f"{run_dir}: holds {state}; resume={run_dir} continues it, overwrite=true "
                "replaces it, or choose another hydra.run.dir"
            )
        if overwrite:
            for entry in RUN_ENTRIES:
                path = run_dir / entry
                if path.is_dir():
                    shutil.rmtree(path)
                else:
                    path.unlink(missing_ok=True)
        remove_stale_temp_files(run_dir)
    except BaseException:
        lock.release()
        raise
    return lock
