"""One run per directory: a lock naming its writer, and no run replaced by accident.

A run directory holds ``episodes.csv``, ``summary.json``, ``checkpoint.pt``, ``config.yaml`` and
``logs/``, and the manifest ``.run_files.json`` listing them, written when the run starts: only
what a manifest lists is ever removed (``overwrite``) or rewritten (resume). A directory holding
such files without a manifest (a user's own ``config.yaml``) is refused, unless it is a run from
before the manifest (it has ``checkpoint.pt``, ``config.yaml`` and ``episodes.csv``). A symlink
among the run's files is refused: a run writes and removes only inside its directory.
:func:`open_run_directory` is the only way the recipe starts writing into one: it takes the
directory's lock (a second writer, on this host or another, stops with one line; the lock of a
process that died is taken over), refuses a directory that already holds a run unless the run
is resumed or ``overwrite`` is asked for, and removes the temporary files a killed save left
behind.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import socket
import sys
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from torchrl_hrl.experiment.checkpoint import CHECKPOINT_NAME, remove_stale_temp_files

LOCK_NAME = ".lock"
CONFIG_YAML = "config.yaml"
#: What a run writes into its directory; ``overwrite`` removes at most these.
RUN_ENTRIES = ("episodes.csv", "summary.json", CHECKPOINT_NAME, CONFIG_YAML, "logs")
#: The manifest: the entries of :data:`RUN_ENTRIES` the run in the directory wrote.
MANIFEST_NAME = ".run_files.json"
#: What every run from before the manifest left once it had checkpointed: its manifest.
LEGACY_RUN = (CHECKPOINT_NAME, CONFIG_YAML, "episodes.csv")
#: Config keys that do not change what a run computes, left out of its digest.
UNDIGESTED_KEYS = ("resume", "overwrite", "logger.progress", "preflight")
#: Keys added to the train recipe's config after runs were named, left out of the digest while
#: null, so that a run's directory name and digest are those it had before they existed.
UNDIGESTED_WHEN_NULL = ("seeds",)
#: Likewise, left out while they hold the value they stand for when absent.
UNDIGESTED_WHEN_DEFAULT = {"seed_group": "in_turn"}


class RunDirectoryError(RuntimeError):
    """A run directory is locked by another writer, or holds a run this command would replace."""


def digested(config: dict[str, Any]) -> dict[str, Any]:
    """A copy of a config (as nested dicts) without :data:`UNDIGESTED_KEYS`, and without the
    keys of :data:`UNDIGESTED_WHEN_NULL` that are null and of :data:`UNDIGESTED_WHEN_DEFAULT`
    that hold their default: what tells two runs apart."""
    pruned = json.loads(json.dumps(config, default=str))
    for dotted in UNDIGESTED_KEYS:
        *parents, leaf = dotted.split(".")
        node = pruned
        for parent in parents:
            node = node.get(parent, {})
        node.pop(leaf, None)
    for key in UNDIGESTED_WHEN_NULL:
        if key in pruned and pruned[key] is None:
            del pruned[key]
    for key, default in UNDIGESTED_WHEN_DEFAULT.items():
        if pruned.get(key, default) == default:
            pruned.pop(key, None)
    return pruned


def config_digest(config: dict[str, Any]) -> str:
    """Eight hex digits of the SHA-256 of a config (as nested dicts) as :func:`digested` keeps
    it: runs that differ in any other value get different digests."""
    text = json.dumps(digested(config), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:8]


def holds_run(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds anything a run writes."""
    return bool(_present(run_dir, RUN_ENTRIES))


def _present(run_dir: Path, entries: Iterable[str]) -> list[str]:
    """The ``entries`` of ``run_dir`` that exist (a dangling link counts)."""
    return [
        entry for entry in entries if (run_dir / entry).is_symlink() or (run_dir / entry).exists()
    ]


def run_files(run_dir: Path) -> tuple[str, ...] | None:
    """The entries the run in ``run_dir`` wrote: its manifest's, or :data:`RUN_ENTRIES` for a
    run from before the manifest; None when no run is recorded there. A manifest that is not
    one (or names anything but :data:`RUN_ENTRIES`) raises :class:`RunDirectoryError`."""
    manifest = run_dir / MANIFEST_NAME
    if manifest.is_symlink():
        raise RunDirectoryError(f"{manifest}: is a symlink; a run directory holds no links")
    if not manifest.exists():
        legacy = len(_present(run_dir, LEGACY_RUN)) == len(LEGACY_RUN)
        return RUN_ENTRIES if legacy else None
    try:
        entries = json.loads(manifest.read_text())["files"]
    except (OSError, ValueError, KeyError, TypeError):
        entries = None
    if not isinstance(entries, list) or not set(entries) <= set(RUN_ENTRIES):
        raise RunDirectoryError(
            f"{manifest}: not a run manifest (a list of files among {list(RUN_ENTRIES)})"
        )
    return tuple(entries)


def write_manifest(run_dir: Path) -> None:
    """``run_dir``'s manifest, listing every entry a run writes (:data:`RUN_ENTRIES`), written
    atomically."""
    tmp = run_dir / f"{MANIFEST_NAME}.{os.getpid()}.tmp"
    tmp.write_text(json.dumps({"files": list(RUN_ENTRIES)}) + "\n")
    os.replace(tmp, run_dir / MANIFEST_NAME)


def refuse_links(run_dir: Path, entries: Iterable[str]) -> None:
    """:class:`RunDirectoryError` naming the first symlink among ``run_dir``'s ``entries`` or
    anywhere under those that are directories: following one would write or remove files
    outside the run."""
    for entry in entries:
        path = run_dir / entry
        inside = [path]
        if path.is_dir() and not path.is_symlink():
            for parent, dirs, files in os.walk(path):
                inside += [Path(parent) / name for name in (*dirs, *files)]
        for link in filter(Path.is_symlink, inside):
            raise RunDirectoryError(
                f"{link}: is a symlink; a run writes only inside its directory (replace the link "
                "by the file or choose another directory)"
            )


def remove_run_files(run_dir: Path, entries: Sequence[str] = RUN_ENTRIES) -> None:
    """Removes ``entries`` of ``run_dir`` (files, or directories with all they hold) and its
    manifest, after :func:`refuse_links`; nothing else in ``run_dir`` is touched."""
    refuse_links(run_dir, entries)
    for entry in entries:
        path = run_dir / entry
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink(missing_ok=True)
    (run_dir / MANIFEST_NAME).unlink(missing_ok=True)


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
    whose process is gone from this host is stale, and so is one that is empty or not a lock
    (a start that died between creating and writing it) once it is :data:`WRITE_GRACE_S` old:
    a stale lock is taken over with a one-line note on stderr. A lock from another host cannot
    be checked from here, so it is refused with the command that clears it. A lock whose write
    fails (a full disk) is removed, so no lock outlives a failed start.
    """

    #: Seconds an unreadable lock may be another start's, between its creation and its write.
    WRITE_GRACE_S = 2.0

    def __init__(self, run_dir: Path) -> None:
        self.path = Path(run_dir) / LOCK_NAME
        self.held = False
        self.took_over: dict | None = None  # the stale lock replaced, if any

    def acquire(self) -> RunLock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        owner = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.time()}
        for _ in range(3):  # tries after a stale lock is removed or a held one released
            try:
                handle = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                holder, stale = self._inspect()
                if stale is None:
                    raise RunDirectoryError(self._held_message(holder)) from None
                if stale:
                    print(
                        f"{self.path.parent}: took over a stale lock ({stale})",
                        file=sys.stderr,
                        flush=True,
                    )
                    self.took_over = holder or {}
                    self.path.unlink(missing_ok=True)
                continue
            try:
                with os.fdopen(handle, "w") as lock_file:
                    json.dump(owner, lock_file)
            except BaseException:
                self.path.unlink(missing_ok=True)
                raise
            self.held = True
            return self
        raise RunDirectoryError(self._held_message(self._inspect()[0]))

    def release(self) -> None:
        if self.held:
            self.path.unlink(missing_ok=True)
            self.held = False

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc_info) -> None:
        self.release()

    def _inspect(self) -> tuple[dict | None, str | None]:
        """The lock's holder (None if unreadable) and why it is stale: ``None`` while it may be
        held, ``""`` when it is gone already (released: try again)."""
        try:
            text = self.path.read_text()
            age = time.time() - self.path.stat().st_mtime
        except FileNotFoundError:
            return None, ""
        except (OSError, UnicodeDecodeError):
            return None, None  # unreadable from here: another user's, treat as held
        holder = _lock_holder(text)
        if holder is None:
            if age < self.WRITE_GRACE_S:
                return None, None  # being written right now
            return None, "it is empty" if not text.strip() else "it is not a lock file"
        if holder["host"] == socket.gethostname() and not _process_alive(holder["pid"]):
            return holder, f"pid {holder['pid']} is gone"
        return holder, None

    def _held_message(self, holder: dict | None) -> str:
        run_dir = self.path.parent
        if holder is None:
            return f"{run_dir}: another process is starting a run here ({self.path} exists)"
        started = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(holder.get("started", 0)))
        return (
            f"{run_dir}: in use by pid {holder.get('pid')} on host {holder.get('host')} since "
            f"{started} (if that process is gone, remove {self.path})"
        )


def _lock_holder(text: str) -> dict | None:
    """The holder a lock file names, or None if it is not a lock (empty, not JSON, or without a
    positive pid and a host)."""
    try:
        holder = json.loads(text)
    except ValueError:
        return None
    if not isinstance(holder, dict):
        return None
    pid, host = holder.get("pid"), holder.get("host")
    if type(pid) is not int or pid <= 0 or not isinstance(host, str):
        return None
    started = holder.get("started")
    return holder if isinstance(started, (int, float)) or started is None else None


def open_run_directory(run_dir: Path, *, resume: bool, overwrite: bool) -> RunLock:
    """Lock ``run_dir`` for one run and make it ready to write; the caller releases the lock.

    ``resume``: the directory must hold a checkpoint. Otherwise a directory holding a run is
    refused unless ``overwrite``, which removes that run's files (those of its manifest). Run
    files that no manifest lists, and symlinks among the run's files, are refused either way.
    A resumed run from before the manifest gets one; a fresh run writes its own. Stale
    checkpoint temporaries are removed either way. Raises :class:`RunDirectoryError` (one line)
    and leaves the directory as it was, apart from the lock taken over from a dead process.
    """
    run_dir = Path(run_dir)
    if resume and not run_dir.is_dir():  # a mistyped path: refused, not created
        raise RunDirectoryError(f"{run_dir}: no such run directory to resume")
    lock = RunLock(run_dir).acquire()
    try:
        owned = run_files(run_dir)
        foreign = [entry for entry in _present(run_dir, RUN_ENTRIES) if entry not in (owned or ())]
        if foreign:
            raise RunDirectoryError(
                f"{run_dir}: holds {', '.join(foreign)} but no run manifest ({MANIFEST_NAME}) "
                "lists them, so they are not a run's; move them away or choose another "
                "hydra.run.dir"
            )
        refuse_links(run_dir, RUN_ENTRIES)
        checkpointed = (run_dir / CHECKPOINT_NAME).is_file()
        if resume and not checkpointed:
            if holds_run(run_dir):  # stopped before its first checkpoint: nothing to continue
                raise RunDirectoryError(
                    f"{run_dir}: holds a run stopped before its first checkpoint, so nothing "
                    f"to resume; the command without resume= and with hydra.run.dir={run_dir} "
                    "overwrite=true starts it again"
                )
            raise RunDirectoryError(f"{run_dir}: no {CHECKPOINT_NAME} to resume from")
        if not resume and not overwrite and holds_run(run_dir):
            if (run_dir / "summary.json").exists():
                offer = f"a finished run; resume={run_dir} continues it, overwrite=true replaces it"
            elif checkpointed:
                offer = f"a run; resume={run_dir} continues it, overwrite=true replaces it"
            else:
                offer = "a run stopped before its first checkpoint; overwrite=true starts it again"
            raise RunDirectoryError(f"{run_dir}: holds {offer}, or choose another hydra.run.dir")
        if overwrite and owned is not None:
            remove_run_files(run_dir, owned)
        write_manifest(run_dir)  # the files this run writes (a resumed old run: its own)
        remove_stale_temp_files(run_dir)
    except BaseException:
        lock.release()
        raise
    return lock
