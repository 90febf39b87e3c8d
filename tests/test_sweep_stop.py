"""Ctrl-C or SIGTERM of a joblib or fork sweep (torchrl_hrl/experiment/cli/sweep_stop.py): each
running job writes its checkpoint, a job not yet started does not start, the sweep exits 128 + N
listing them, and ``resume=`` continues a stopped job.

A real sweep of three long runs, two at a time, in a fresh process, signalled once both
running jobs have written their first episodes. Most of its time is the workers importing
torch; the SIGTERM variant repeats all of it and is marked slow.
"""

from __future__ import annotations

import doctest
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import forked_recipes
import pytest
from omegaconf import OmegaConf
from tiny_runs import TINY

from torchrl_hrl.experiment.cli import sweep_stop

#: far more than the first batch of each job writes before the signal, few enough to resume
EPISODES = 120


def started_sweep(directory: Path, *overrides: str) -> forked_recipes.RecipeProcess:
    command = ["-m", *TINY, *overrides, f"hydra.sweep.dir={directory}"]
    return forked_recipes.start("train.py", *command, cwd=directory.parent)


def wait_for_episodes(directory: Path, runs: int, sweep: forked_recipes.RecipeProcess) -> None:
    """Until ``runs`` jobs have written an episode row (or the sweep has ended)."""
    while sweep.poll() is None:
        written = [
            p for p in directory.glob("*/episodes.csv") if len(p.read_text().splitlines()) > 1
        ]
        if len(written) >= runs:
            return
        time.sleep(0.2)


@pytest.mark.parametrize(
    ("launcher", "number"),
    [
        ("joblib", signal.SIGINT),
        ("fork", signal.SIGINT),
        pytest.param("joblib", signal.SIGTERM, marks=pytest.mark.slow),
        pytest.param("fork", signal.SIGTERM, marks=pytest.mark.slow),
    ],
)
def test_a_signalled_sweep_checkpoints_its_running_jobs(tmp_path: Path, launcher: str, number: int):
    directory = tmp_path / "sweep"
    sweep = started_sweep(
        directory,
        f"hydra/launcher={launcher}",
        "hydra.launcher.n_jobs=2",
        f"episodes={EPISODES}",
        "seed=0,1,2",
    )
    try:
        wait_for_episodes(directory, 2, sweep)
        sweep.send_signal(number)
        _, stderr = sweep.communicate(timeout=240)
    finally:
        sweep.kill()
    name = signal.Signals(number).name
    assert sweep.returncode == 128 + number, stderr[-3000:]
    listing = stderr.split(f"{name}: the sweep stopped; its jobs that did not finish:\n")[1]
    lines = listing.splitlines()
    assert [line.split(" (")[0] for line in lines] == ["job #0", "job #1", "job #2"]
    assert all(f"): {name}: stopped after " in line for line in lines[:2])
    assert lines[2].endswith(f"seed=2): not started: the sweep was stopped by {name}")
    runs = sorted(path for path in directory.iterdir() if path.is_dir())
    assert [run.name.split("-")[2] for run in runs] == ["seed0", "seed1"]  # none for seed 2
    assert all((run / "checkpoint.pt").is_file() for run in runs)
    assert not (directory / ".sweep_stop").exists()
    if number == signal.SIGINT:
        resume = [*TINY, f"episodes={EPISODES}", f"resume={runs[0]}"]
        resumed = forked_recipes.run("train.py", *resume, cwd=tmp_path, timeout=240)
        assert resumed.returncode == 0, resumed.stderr[-2000:]
        assert len((runs[0] / "episodes.csv").read_text().splitlines()) == EPISODES + 1


def test_a_killed_fork_sweeps_running_jobs_checkpoint_and_stop(tmp_path: Path):
    """kill -9 of the sweep's process: each forked job is sent SIGTERM as its parent dies."""
    directory = tmp_path / "sweep"
    sweep = started_sweep(
        directory, "hydra/launcher=fork", "hydra.launcher.n_jobs=2", "episodes=3000", "seed=0,1"
    )
    try:
        wait_for_episodes(directory, 2, sweep)
        sweep.kill()
        deadline = time.monotonic() + 120
        stopped: list[str] = []
        while len(stopped) < 2 and time.monotonic() < deadline:
            time.sleep(0.2)  # the jobs write their lines to the sweep's stderr as they stop
            stopped = [line for line in sweep.output()[1].splitlines() if "SIGTERM: " in line]
    finally:
        sweep.kill()
    assert [line.split(" (")[0] for line in sorted(stopped)] == ["job #0", "job #1"]
    # beside the runs, the killed sweep's stop state, which the next sweep there clears
    runs = sorted(path for path in directory.glob("kdt8-*") if path.is_dir())
    assert [run.name.split("-")[2] for run in runs] == ["seed0", "seed1"]
    for run in runs:
        assert (run / "checkpoint.pt").is_file()
        assert len((run / "episodes.csv").read_text().splitlines()) < 3001


def test_the_sweep_stop_example_runs():
    results = doctest.testmod(sweep_stop, globs={})
    assert results.attempted > 0 and results.failed == 0


def test_two_sweeps_in_one_directory_never_share_stop_state(tmp_path: Path, monkeypatch):
    runtime = {"choices": {"hydra/launcher": "joblib"}}
    config = OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}, "runtime": runtime}})
    first = sweep_stop.SweepStop()
    first.on_multirun_start(config)
    try:
        mine = sweep_stop.stop_directory(tmp_path, os.getpid())
        (mine / "123.pid").touch()  # a job of the first sweep, running
        with monkeypatch.context() as other_process:  # a second sweep starts and ends
            other_process.setattr(sweep_stop.os, "getpid", os.getppid)
            second = sweep_stop.SweepStop()
            second.on_multirun_start(config)
            assert sweep_stop.SweepStop.active != mine
            sweep_stop.mark_stopped(sweep_stop.SweepStop.active, signal.SIGTERM)
            second.on_multirun_end(config)
        assert (mine / "123.pid").exists() and sweep_stop.stop_signal(mine) is None
    finally:
        sweep_stop.SweepStop.active = mine
        first.on_multirun_end(config)
    assert not (tmp_path / sweep_stop.STOP_DIR).exists()  # the last sweep to end removes it


def test_a_killed_sweeps_stop_state_is_cleared_by_the_next_sweep_there(tmp_path: Path):
    runtime = {"choices": {"hydra/launcher": "joblib"}}
    config = OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}, "runtime": runtime}})
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    for pid in (dead.pid, os.getpid()):  # a killed sweep's, and one whose pid is reused
        sweep_stop.mark_stopped(_made(sweep_stop.stop_directory(tmp_path, pid)), signal.SIGINT)
    catcher = sweep_stop.SweepStop()
    catcher.on_multirun_start(config)
    try:
        (mine,) = (tmp_path / sweep_stop.STOP_DIR).iterdir()
        assert mine == sweep_stop.stop_directory(tmp_path, os.getpid())
        assert sweep_stop.stop_signal(mine) is None
    finally:
        catcher.on_multirun_end(config)


def _made(directory: Path) -> Path:
    directory.mkdir(parents=True)
    return directory
