"""A recipe's process ends through ``process_exit.leave``: the same exit code and output as
``sys.exit``, the ``atexit`` handlers run, a running non-daemon thread waited for."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

from torchrl_hrl.experiment.cli.process_exit import exit_code


def run(body: str, *, first: str = "") -> subprocess.CompletedProcess:
    """``body`` in a fresh interpreter after importing ``leave``; ``first`` before that import
    (an ``atexit`` handler registered there runs after those of the libraries it imports)."""
    source = (
        textwrap.dedent(first)
        + "from torchrl_hrl.experiment.cli.process_exit import leave, leave_after\n"
        + textwrap.dedent(body)
    )
    # buffered streams, as a terminal-less run has them (PYTHONUNBUFFERED would hide a lost flush)
    env = {name: value for name, value in os.environ.items() if name != "PYTHONUNBUFFERED"}
    return subprocess.run(
        [sys.executable, "-c", source], capture_output=True, text=True, timeout=120, env=env
    )


@pytest.mark.parametrize(("code", "status"), [(None, 0), (0, 0), (3, 3), (130, 130), ("x", 1)])
def test_exit_code_is_what_sys_exit_gives(code, status):
    assert exit_code(code) == status


def test_leave_runs_the_atexit_handlers_then_flushes_the_streams():
    done = run(
        """
        atexit.register(lambda: print("a handler ran"))
        leave(4)
        """,
        # the last handler to run writes without a newline: only a flush after it keeps that
        first="""
        import atexit, sys
        atexit.register(lambda: sys.stderr.write("written by the last handler"))
        """,
    )
    assert done.returncode == 4
    assert (done.stdout, done.stderr) == ("a handler ran\n", "written by the last handler")


def test_leave_after_ends_with_mains_exit_code_and_message():
    done = run(
        """
        import sys
        def main():
            sys.exit("config error: a bad value")
        leave_after(main)
        """
    )
    assert (done.returncode, done.stderr) == (1, "config error: a bad value\n")
    assert run("leave_after(lambda: None)").returncode == 0


def test_a_running_non_daemon_thread_is_waited_for():
    done = run(
        """
        import threading, time
        def late():
            time.sleep(1.0)
            print("the thread finished")
        threading.Thread(target=late).start()
        leave(0)
        """
    )
    assert (done.returncode, done.stdout) == (0, "the thread finished\n")


def test_a_profiled_run_still_writes_its_profile(tmp_path):
    """``python -m cProfile -o`` writes the profile after the program: ``leave`` lets it."""
    script, profile = tmp_path / "script.py", tmp_path / "run.prof"
    script.write_text("from torchrl_hrl.experiment.cli.process_exit import leave\nleave(0)\n")
    done = subprocess.run(
        [sys.executable, "-m", "cProfile", "-o", str(profile), str(script)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0 and profile.stat().st_size > 0
