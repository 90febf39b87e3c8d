"""Recipe commands as processes of their own, forked from a process that imported torch once.

A fresh ``python recipes/train.py`` spends 4-7 s of the 2-core machine importing torch,
tensordict and torchrl before it reads its command line, and the tests run dozens of
such commands. :func:`start` runs the command in a new process forked from a multiprocessing
fork server that has those packages imported already: the command keeps its own process id,
exit code, signals, working directory, environment and output streams, and runs the recipe's
file as ``python`` runs a script, as ``__main__``. What is left out: the interpreter's
start-up, and the recipe's directory on the import path (no recipe imports a sibling). A test
that needs either (a signal while torch imports, an env family loaded from the environment at
import) starts a fresh interpreter instead.
"""

from __future__ import annotations

import atexit
import multiprocessing
import os
import runpy
import signal
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

from recipe_modules import RECIPES

#: what the fork server imports once: what the recipes import
WARM_MODULES = [
    "torch",
    "tensordict",
    "torchrl",
    "hydra",
    "torchrl_hrl.experiment",
    "torchrl_hrl.experiment.cli.recipe",
    "torchrl_hrl.experiment.cli.config_store",
    "torchrl_hrl.experiment.seed_group",
    "torchrl_hrl.experiment.transfer",
    __name__,
]

_CONTEXT = multiprocessing.get_context("forkserver")
_CONTEXT.set_forkserver_preload(WARM_MODULES)


def _command(script: str, args: list[str], cwd: str, environ: dict, out: str, err: str) -> None:
    """The child: ``python <script> <args>`` started in ``cwd`` with ``environ``, its standard
    output and error written to the files ``out`` and ``err``."""
    for fd, path in ((1, out), (2, err)):
        target = os.open(path, os.O_WRONLY)
        os.dup2(target, fd)
        os.close(target)
    os.chdir(cwd)
    os.environ.clear()
    os.environ.update(environ)
    sys.argv = [script, *args]
    try:
        runpy.run_path(script, run_name="__main__")
    finally:  # the interpreter's exit, which a forked child skips: threads, then atexit
        threading._shutdown()
        atexit._run_exitfuncs()


class RecipeProcess:
    """A started recipe command, read as :class:`subprocess.Popen` is."""

    def __init__(self, script: str, args: list[str], cwd: Path):
        self._streams = tempfile.TemporaryDirectory(prefix="recipe-streams-")
        self._out = os.path.join(self._streams.name, "stdout")
        self._err = os.path.join(self._streams.name, "stderr")
        for path in (self._out, self._err):
            Path(path).touch()
        self._process = _CONTEXT.Process(  # the environment this process has now
            target=_command,
            args=(str(RECIPES / script), [str(a) for a in args], str(cwd), dict(os.environ)),
            kwargs={"out": self._out, "err": self._err},
        )
        self._process.start()
        self.pid = self._process.pid
        self.returncode: int | None = None

    def send_signal(self, number: int) -> None:
        if self.poll() is None:
            os.kill(self.pid, number)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)

    def poll(self) -> int | None:
        if self.returncode is None and not self._process.is_alive():
            self._process.join()
            self.returncode = self._process.exitcode
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        self._process.join(timeout)
        if self.poll() is None:
            raise subprocess.TimeoutExpired(self._process.name, timeout)
        return self.returncode

    def output(self) -> tuple[str, str]:
        """What it has written so far to its standard output and error."""
        return tuple(Path(path).read_text(errors="replace") for path in (self._out, self._err))

    def communicate(self, timeout: float | None = None) -> tuple[str, str]:
        self.wait(timeout)
        return self.output()


def start(script: str, *args: object, cwd: Path) -> RecipeProcess:
    """``python recipes/<script> args...`` started in ``cwd``, with this process's
    environment."""
    return RecipeProcess(script, list(args), cwd)


def run(script: str, *args: object, cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess:
    """``python recipes/<script> args...`` run to its end, as :func:`subprocess.run` with
    ``capture_output=True, text=True`` gives it."""
    process = start(script, *args, cwd=cwd)
    try:
        out, err = process.communicate(timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
        raise
    return subprocess.CompletedProcess(
        [sys.executable, str(RECIPES / script), *map(str, args)], process.returncode, out, err
    )
