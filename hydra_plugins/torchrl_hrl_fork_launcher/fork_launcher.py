"""A Hydra launcher that runs a sweep's jobs in processes forked from the sweep's own, at most
``n_jobs`` at once (``hydra/launcher=fork``).

A forked job starts with everything the sweep's process has imported (torch, tensordict,
torchrl: 2.5-5 s a process on the 2-core machine) and ends with ``os._exit``, without the
interpreter's second of clean-up: joblib's loky workers pay both, and the sweep's process
waits for them. Each job runs as under the joblib launcher (Hydra's ``run_job`` in the
child's main thread, its result handed back as a pickle); for Ctrl-C and SIGTERM it is a
local launcher (:mod:`~torchrl_hrl.experiment.cli.sweep_stop`): a child moves to a process
group of its own when its job starts, and the sweep's process passes the first signal on to
the running jobs, which checkpoint at their next batch boundary. A second signal kills the
running jobs, as joblib does. On Linux a child is sent SIGTERM if the sweep's process dies,
so a killed sweep leaves its jobs checkpointed rather than running on.

The sweep's process imports this module's code from ``hydra/launcher=fork``
(torchrl_hrl/experiment/cli/config/hydra/launcher/fork.yaml); Hydra finds launchers only under
the ``hydra_plugins`` package.

Fork, not spawn: what the jobs need is already in memory. A fork copies only the calling
thread, so the sweep's process must hold no other when it forks: a recipe's does not (one
thread in ``/proc/<pid>/task`` while its jobs run), and each job then runs one torch thread
(``torch.set_num_threads(1)``).
"""

from __future__ import annotations

import ctypes
import logging
import multiprocessing
import os
import pickle
import signal
import sys
from collections.abc import Sequence
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.core.utils import (
    JobReturn,
    JobStatus,
    configure_log,
    filter_overrides,
    run_job,
    setup_globals,
)
from hydra.plugins.launcher import Launcher
from hydra.types import HydraContext, TaskFunction
from omegaconf import DictConfig, open_dict

# Hydra imports every module under hydra_plugins when it looks for plugins: this one imports
# torchrl_hrl (and so torch) only in a job's process, where it is imported already

log = logging.getLogger(__name__)

#: prctl's option that sends the child a signal when its parent dies (linux/prctl.h).
PR_SET_PDEATHSIG = 1


def usable_cores() -> int:
    """The cores this process may run on (its affinity, where the platform says)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


class ForkLauncher(Launcher):
    """Runs each job of a sweep in a forked process, ``n_jobs`` at a time (``-1``: one per
    usable core); returns the jobs' results in their order, as Hydra's other launchers do.

    >>> from hydra_plugins.torchrl_hrl_fork_launcher.fork_launcher import ForkLauncher, usable_cores
    >>> ForkLauncher(n_jobs=-1).n_jobs == usable_cores(), ForkLauncher(n_jobs=3).n_jobs
    (True, 3)
    """

    def __init__(self, n_jobs: int = -1) -> None:
        if n_jobs == 0 or n_jobs < -1:
            raise ValueError(f"hydra.launcher.n_jobs must be -1 or at least 1, not {n_jobs}")
        self.n_jobs = usable_cores() if n_jobs == -1 else n_jobs
        self.config: DictConfig | None = None
        self.task_function: TaskFunction | None = None
        self.hydra_context: HydraContext | None = None

    def setup(
        self, *, hydra_context: HydraContext, task_function: TaskFunction, config: DictConfig
    ) -> None:
        self.config = config
        self.task_function = task_function
        self.hydra_context = hydra_context

    def launch(
        self, job_overrides: Sequence[Sequence[str]], initial_job_idx: int
    ) -> Sequence[JobReturn]:
        setup_globals()
        configure_log(self.config.hydra.hydra_logging, self.config.hydra.verbose)
        sweep_dir = Path(str(self.config.hydra.sweep.dir))
        sweep_dir.mkdir(parents=True, exist_ok=True)
        log.info(f"Forking {len(job_overrides)} jobs, {self.n_jobs} at a time, into {sweep_dir}")
        for idx, overrides in enumerate(job_overrides):
            log.info(f"\t#{initial_job_idx + idx} : {' '.join(filter_overrides(overrides))}")
        waiting = list(enumerate(job_overrides, start=initial_job_idx))[::-1]
        running: dict[Connection, tuple[int, Sequence[str], multiprocessing.Process]] = {}
        results: dict[int, JobReturn] = {}
        context = multiprocessing.get_context("fork")
        try:
            while waiting or running:
                while waiting and len(running) < self.n_jobs:
                    idx, overrides = waiting.pop()
                    reader, writer = context.Pipe(duplex=False)
                    sys.stdout.flush()  # nothing buffered before the fork is written twice
                    sys.stderr.flush()
                    process = context.Process(
                        target=self._run_in_child, args=(idx, overrides, writer, os.getpid())
                    )
                    process.start()
                    writer.close()
                    running[reader] = (idx, overrides, process)
                for reader in wait(list(running)):
                    idx, overrides, process = running.pop(reader)
                    results[idx] = _result_of(reader, idx, overrides, process)
        except BaseException:  # a second Ctrl-C: the running jobs are killed, as joblib does
            for _, _, process in running.values():
                process.kill()
            for _, _, process in running.values():
                process.join()
            raise
        return [results[idx] for idx in sorted(results)]

    def _run_in_child(
        self, idx: int, overrides: Sequence[str], writer: Connection, sweep_pid: int
    ) -> None:
        """The job, in the forked process: its result (or what stopped it) goes to ``writer``."""
        try:
            _hold_stop_signals(sweep_pid)
            sweep_config = self.hydra_context.config_loader.load_sweep_config(
                self.config, list(overrides)
            )
            with open_dict(sweep_config):
                sweep_config.hydra.job.id = f"{sweep_config.hydra.job.name}_{idx}"
                sweep_config.hydra.job.num = idx
            HydraConfig.instance().set_config(sweep_config)
            result = run_job(
                hydra_context=self.hydra_context,
                config=sweep_config,
                task_function=self.task_function,
                job_dir_key="hydra.sweep.dir",
                job_subdir_key="hydra.sweep.subdir",
            )
        except BaseException as error:  # SystemExit or KeyboardInterrupt: outside run_job's net
            result = _failed(overrides, _failure(idx, overrides, error))
        try:
            payload = pickle.dumps(result)
        except Exception as error:  # a return value that does not pickle
            payload = pickle.dumps(
                _failed(overrides, _failure(idx, overrides, error, "its result does not pickle"))
            )
        writer.send_bytes(payload)
        writer.close()


def _hold_stop_signals(sweep_pid: int) -> None:
    """In the child: SIGINT and SIGTERM held back until the job's own handlers release them
    (:class:`~torchrl_hrl.experiment.cli.sweep_stop.JobSignals`), with Python's handlers, not
    the sweep's, behind them; and SIGTERM when the sweep's process dies (Linux)."""
    from torchrl_hrl.experiment.trainer import STOP_SIGNALS

    signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
        if os.getppid() != sweep_pid:  # the sweep died before prctl: no one waits for this job
            os._exit(128 + signal.SIGTERM)


def _failed(overrides: Sequence[str], error: Exception) -> JobReturn:
    result = JobReturn(overrides=list(overrides), status=JobStatus.FAILED)
    result.return_value = error
    return result


def _failure(
    idx: int, overrides: Sequence[str], error: BaseException | None, what: str = "it stopped"
) -> Exception:
    """A job's end outside ``run_job``'s own result, as the one-line exception its result holds
    (the one Hydra prints when the sweep ends)."""
    from torchrl_hrl.experiment.cli.sweep_jobs import JobFailed

    if isinstance(error, SystemExit):
        how = f"it exited with code {error.code}"
    elif error is None:
        how = what
    else:
        how = f"{what}: {type(error).__name__}: {error}"
    return JobFailed(f"job #{idx} ({' '.join(filter_overrides(overrides))}): {how}")


def _result_of(reader: Connection, idx: int, overrides: Sequence[str], process: Any) -> JobReturn:
    """The result a child sent, or a failed one naming how the child died (or why what it sent
    does not load here: an exception class whose arguments do not survive a pickle)."""
    try:
        payload = reader.recv_bytes()
    except (EOFError, OSError):  # nothing, or part of a message: the child died first
        payload = None
    reader.close()
    process.join()
    if payload is not None:
        try:
            return pickle.loads(payload)
        except Exception as error:
            return _failed(overrides, _failure(idx, overrides, error, "its result does not load"))
    code = process.exitcode
    how = f"signal {signal.Signals(-code).name}" if code < 0 else f"exit code {code}"
    return _failed(overrides, _failure(idx, overrides, None, f"its process ended ({how})"))


__all__ = ["ForkLauncher", "usable_cores"]
