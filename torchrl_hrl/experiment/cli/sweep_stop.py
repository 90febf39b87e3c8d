"""Ctrl-C or SIGTERM of a sweep run on this machine (the joblib, fork or basic launcher): the
running jobs checkpoint at their next batch boundary, the jobs not yet started do not start,
and the sweep exits 128 + N listing them.

joblib's loky workers start in the sweep's process group and run each job in their main
thread. Ctrl-C would reach them all: an idle worker dies of KeyboardInterrupt, and the sweep's
process, where joblib answers KeyboardInterrupt by killing every worker before it
checkpoints. So a job run in a worker moves the worker into a process group of its own and
registers its pid in ``<sweep dir>/.sweep_stop/<host>-<pid of the sweep>/`` (the sweep run's
own: two sweeps sharing a sweep directory never share stop state); :class:`SweepStop` catches
the first signal in the sweep's process, writes the stop marker there and sends the signal
on to each registered job, whose trainer checkpoints and stops as a single run does (SIGTERM
from ``kill`` reaches the sweep's process only, and goes the same way). A job of the fork
launcher (hydra_plugins/torchrl_hrl_fork_launcher/fork_launcher.py) is a child of the sweep's
process as a worker is, and goes the same way. :class:`JobSignals` keeps a signal that
arrives before the trainer catches signals for the trainer (in a single run too), and refuses
a job that starts once the marker is written. A second signal is left to the previous
handlers: joblib kills its workers, as before, and the fork launcher its running jobs.
:func:`run_sweep` turns the sweep's exit into 128 + N.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import DictConfig

from torchrl_hrl.experiment.cli.sweep_jobs import JobFailed, job_label
from torchrl_hrl.experiment.trainer import STOP_SIGNALS, Trainer

#: The directory in a sweep's directory that holds each sweep run's stop directory
#: (:func:`stop_directory`): the stop marker, the pids of the jobs running in workers and the
#: lines of the stopped jobs; each is removed when its sweep ends.
STOP_DIR = ".sweep_stop"
#: The stop marker: the number of the signal that stopped the sweep.
SIGNAL_FILE = "signal"
#: Set by :class:`SweepStop` in the sweep's process, inherited by joblib's workers and forked jobs.
SWEEP_PID = "TORCHRL_HRL_SWEEP_PID"
#: The launchers whose jobs run on this machine as the sweep's process or its children.
LOCAL_LAUNCHERS = frozenset({"basic", "fork", "joblib"})


def release_held_signals() -> None:
    """Deliver the :data:`STOP_SIGNALS` a recipe held back (blocked) from its first line, while
    it imported torch, to the handlers now in place: a Ctrl-C then is never a traceback."""
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)


def stop_directory(sweep_dir: Path, sweep_pid: int | str) -> Path:
    """The stop directory of the sweep run by process ``sweep_pid`` of this host in
    ``sweep_dir``: a second sweep in the same directory has its own."""
    return Path(sweep_dir) / STOP_DIR / f"{socket.gethostname()}-{sweep_pid}"


def _remove_stale_stop_directories(sweep_dir: Path) -> None:
    """The stop directories of this host's sweeps in ``sweep_dir`` whose process is gone
    (killed): another sweep's, still running, is left alone."""
    prefix = f"{socket.gethostname()}-"
    for directory in (Path(sweep_dir) / STOP_DIR).glob(f"{prefix}*"):
        pid = directory.name.removeprefix(prefix)
        if not pid.isdigit() or _parent_of(int(pid)) == -1:
            shutil.rmtree(directory, ignore_errors=True)


def stop_signal(directory: Path) -> int | None:
    """The signal that stopped the sweep, or ``None`` while it runs."""
    try:
        return int((directory / SIGNAL_FILE).read_text())
    except FileNotFoundError:
        return None


def mark_stopped(directory: Path, number: int) -> None:
    """Write the stop marker (once: the first signal is the one reported)."""
    if stop_signal(directory) is None:
        tmp = directory / f".{SIGNAL_FILE}.{os.getpid()}.tmp"
        tmp.write_text(str(number))
        os.replace(tmp, directory / SIGNAL_FILE)


def running_jobs(directory: Path) -> list[int]:
    """The pids of the jobs that run in the sweep's child processes now."""
    pids = [int(path.stem) for path in directory.glob("*.pid")]
    return [pid for pid in pids if _parent_of(pid) in (os.getpid(), None)]


def _parent_of(pid: int) -> int | None:
    """``pid``'s parent from /proc (``None`` where there is no /proc), -1 if it has exited:
    a pid left by a job killed outright is never signalled once reused."""
    if not Path("/proc").is_dir():
        return None
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return -1
    return int(stat.rsplit(")", 1)[1].split()[1])


def job_stop_directory() -> Path | None:
    """The stop directory of the sweep this job belongs to; ``None`` outside a sweep that
    :class:`SweepStop` watches."""
    if SWEEP_PID not in os.environ or not HydraConfig.initialized():
        return None
    hydra = HydraConfig.get()
    if hydra.mode != RunMode.MULTIRUN:
        return None
    return stop_directory(Path(str(hydra.sweep.dir)), os.environ[SWEEP_PID])


def record_stopped_job(line: str, number: int) -> None:
    """Mark the sweep stopped by signal ``number`` and keep the job's line for its listing."""
    directory = job_stop_directory()
    if directory is None:
        return
    mark_stopped(directory, number)
    (directory / f"job-{HydraConfig.get().job.num:06d}.txt").write_text(line + "\n")


class SweepStop(Callback):
    """Catches the first SIGINT or SIGTERM of a sweep in its process (see the module's text).

    >>> import os, signal, tempfile
    >>> from pathlib import Path
    >>> from omegaconf import OmegaConf
    >>> from torchrl_hrl.experiment.cli.sweep_stop import (STOP_DIR, SweepStop, stop_directory,
    ...     stop_signal)
    >>> sweep = tempfile.mkdtemp()
    >>> runtime = {"choices": {"hydra/launcher": "joblib"}}
    >>> config = OmegaConf.create({"hydra": {"sweep": {"dir": sweep}, "runtime": runtime}})
    >>> catcher = SweepStop()
    >>> catcher.on_multirun_start(config)
    >>> signal.raise_signal(signal.SIGTERM)  # caught: the sweep goes on to its end
    >>> stop_signal(stop_directory(Path(sweep), os.getpid())) == signal.SIGTERM
    True
    >>> catcher.on_multirun_end(config)
    >>> (Path(sweep) / STOP_DIR).exists(), signal.getsignal(signal.SIGTERM) == signal.SIG_DFL
    (False, True)
    """

    #: The stop directory of the sweep this process runs, read by :func:`run_sweep`.
    active: Path | None = None

    def __init__(self) -> None:
        self.previous: dict[int, Any] = {}  # each signal's handler before the sweep

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        launcher = str(config.hydra.runtime.choices["hydra/launcher"])
        in_main_thread = threading.current_thread() is threading.main_thread()
        if launcher not in LOCAL_LAUNCHERS or not in_main_thread:
            release_held_signals()  # that launcher's own handling, as without this callback
            return
        sweep_dir = Path(str(config.hydra.sweep.dir))
        _remove_stale_stop_directories(sweep_dir)  # left by sweeps that were killed
        directory = stop_directory(sweep_dir, os.getpid())
        shutil.rmtree(directory, ignore_errors=True)  # a killed sweep's that had this pid
        directory.mkdir(parents=True)
        SweepStop.active = directory
        os.environ[SWEEP_PID] = str(os.getpid())
        self.previous = {number: signal.getsignal(number) for number in STOP_SIGNALS}
        for number in STOP_SIGNALS:
            signal.signal(number, self._stop)
        release_held_signals()  # one that came while the sweep started stops it now

    def _stop(self, number: int, frame: Any) -> None:
        directory = SweepStop.active
        if stop_signal(directory) is not None:  # the second signal: as if we were not here
            signal.signal(number, self.previous[number])
            signal.raise_signal(number)
            return
        mark_stopped(directory, number)
        for pid in running_jobs(directory):
            try:
                os.kill(pid, number)
            except ProcessLookupError:  # the job ended meanwhile
                pass

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        for number, handler in self.previous.items():
            signal.signal(number, handler)
        if SweepStop.active is not None:
            _remove_stop_directory(SweepStop.active)
            SweepStop.active = None
            os.environ.pop(SWEEP_PID, None)


class JobSignals:
    """A job's signals, a context manager around the job (a run, or a job of a sweep): a
    SIGINT or SIGTERM that comes before the trainer catches signals (while the run is checked
    and built) is kept and handed to the trainer (:meth:`watch`), which stops at its first
    batch boundary with a checkpoint, as it does later. A second signal is left to the previous
    handler, as the trainer's :class:`~torchrl_hrl.experiment.hooks.SignalStop` does. In a
    sweep that :class:`SweepStop` watches it is also the job's side of that stop (see the
    module's text)."""

    def __init__(self) -> None:
        self.installed = False  # the job's handlers are in place (main thread only)
        self.directory: Path | None = None  # the sweep's stop directory
        self.in_worker = False  # the job runs in a child (joblib's worker, a forked job)
        self.signal: int | None = None  # a signal that came before a trainer caught it
        self.trainer: Trainer | None = None  # the trainer that trains now
        self.previous: dict[int, Any] = {}  # each signal's handler before the job

    def __enter__(self) -> JobSignals:
        if threading.current_thread() is not threading.main_thread():
            return self
        directory = job_stop_directory()
        self.directory = directory
        self.in_worker = directory is not None and os.getpid() != int(os.environ[SWEEP_PID])
        if self.in_worker and os.getpgrp() != os.getpid():
            os.setpgid(0, 0)  # the terminal's Ctrl-C now reaches the sweep's process only
        self.previous = {number: signal.getsignal(number) for number in STOP_SIGNALS}
        for number in STOP_SIGNALS:
            signal.signal(number, self._signalled)
        self.installed = True
        release_held_signals()  # a signal held back while the recipe started comes now
        if directory is None:
            return self
        if self.in_worker:
            (directory / f"{os.getpid()}.pid").touch()
        number = stop_signal(directory)
        if number is not None:
            self._leave()
            try:  # the directory Hydra made for the job, still empty
                Path(HydraConfig.get().runtime.output_dir).rmdir()
            except OSError:
                pass
            name = signal.Signals(number).name
            line = f"{job_label()}not started: the sweep was stopped by {name}"
            print(line, file=sys.stderr, flush=True)
            record_stopped_job(line, number)
            raise JobFailed(line)
        return self

    def _signalled(self, number: int, frame: Any) -> None:
        stopping = self.trainer is not None and self.trainer.stop_signal is not None
        if self.signal is not None or stopping:  # the second signal: as if we were not here
            if self.directory is not None:
                mark_stopped(self.directory, number)
            signal.signal(number, self.previous[number])
            signal.raise_signal(number)
            return
        self.signal = number
        if self.trainer is not None:
            self.trainer.stop_signal = number

    def watch(self, trainer: Trainer) -> None:
        """``trainer`` trains next: a signal caught before it was built stops it at once."""
        self.trainer = trainer
        if self.signal is not None:
            trainer.stop_signal = self.signal

    def _leave(self) -> None:
        if self.in_worker:
            (self.directory / f"{os.getpid()}.pid").unlink(missing_ok=True)
        for number, handler in self.previous.items():
            # a worker between jobs ignores them: only a running job is sent the sweep's signal
            signal.signal(number, signal.SIG_IGN if self.in_worker else handler)
        self.installed = False

    def __exit__(self, *exc_info: object) -> None:
        if self.installed:
            self._leave()


def run_sweep(main: Callable[[], object]) -> None:
    """Run a recipe's Hydra ``main``; a sweep stopped by a signal prints its stopped jobs'
    lines and exits 128 + N instead of Hydra's 1."""
    try:
        main()
    except SystemExit:
        directory = SweepStop.active
        number = None if directory is None else stop_signal(directory)
        if number is None:
            raise
        print(
            f"{signal.Signals(number).name}: the sweep stopped; its jobs that did not finish:",
            file=sys.stderr,
        )
        for line in sorted(directory.glob("job-*.txt")):
            sys.stderr.write(line.read_text())
        _remove_stop_directory(directory)
        sys.exit(128 + number)


def _remove_stop_directory(directory: Path) -> None:
    """A sweep's own stop directory, and :data:`STOP_DIR` if no other sweep's is left in it."""
    shutil.rmtree(directory, ignore_errors=True)
    try:
        directory.parent.rmdir()
    except OSError:  # another sweep's stop directory is there
        pass
