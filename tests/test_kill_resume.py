"""kill -9 at random moments, then resume: the run ends exactly as the uninterrupted one.

The kill moments are drawn afresh every time (the failure message prints them, so a failing
draw can be replayed with ``KILL_AT=<s>,<s>,...``). The default suite kills one run; the slow
one kills five, and a multisync run three times: ``pytest --runslow -m slow
tests/test_kill_resume.py``.
"""

from __future__ import annotations

import csv
import json
import os
import random
import signal
import subprocess
import time
from pathlib import Path

import forked_recipes
import pytest

ARGS = [
    "episodes=24",
    "env.num_envs=3",
    "replay.batch_size=32",
    "logger.progress=false",
    "checkpoint_every=3",
]


def episode_rows(run_dir: Path) -> list[dict]:
    with open(run_dir / "episodes.csv", newline="") as handle:
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(handle)]


def outcome(run_dir: Path) -> dict:
    summary = json.loads((run_dir / "summary.json").read_text())
    return {k: v for k, v in summary.items() if k not in ("wall_s", "config", "changes")}


def run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return forked_recipes.run("train.py", *args, cwd=cwd)


#: the same run with two multisync collector workers (two grids each)
MULTISYNC = [arg for arg in ARGS if not arg.startswith("env.num_envs=")] + [
    "env.num_envs=4",
    "collector.kind=multisync",
]


def kill_then_resume(run_dir: Path, kill_at: float, cwd: Path, args: list[str]) -> None:
    """Start the run, SIGKILL it after ``kill_at`` seconds, then continue it to the end."""
    process = forked_recipes.start("train.py", *args, f"hydra.run.dir={run_dir}", cwd=cwd)
    time.sleep(kill_at)
    process.send_signal(signal.SIGKILL)
    process.wait()
    if (run_dir / "checkpoint.pt").is_file():
        finish = run(*args, f"resume={run_dir}", cwd=cwd)
    else:  # killed before its first checkpoint: nothing to continue, start it again
        finish = run(*args, f"hydra.run.dir={run_dir}", "overwrite=true", cwd=cwd)
    assert finish.returncode == 0, f"killed at {kill_at:.2f} s: {finish.stderr[-2000:]}"


def kill_moments(count: int, duration: float) -> list[float]:
    if "KILL_AT" in os.environ:
        return [float(s) for s in os.environ["KILL_AT"].split(",")]
    return [random.uniform(0.2, duration) for _ in range(count)]


def check_kills(tmp_path: Path, count: int, args: list[str] = ARGS) -> None:
    start = time.monotonic()
    reference = run(*args, f"hydra.run.dir={tmp_path / 'reference'}", cwd=tmp_path)
    duration = time.monotonic() - start
    assert reference.returncode == 0, reference.stderr[-2000:]
    moments = kill_moments(count, duration)
    for i, kill_at in enumerate(moments):
        run_dir = tmp_path / f"killed{i}"
        kill_then_resume(run_dir, kill_at, tmp_path, args)
        replay = f"KILL_AT={','.join(f'{m:.2f}' for m in moments)}"
        assert episode_rows(run_dir) == episode_rows(tmp_path / "reference"), replay
        assert outcome(run_dir) == outcome(tmp_path / "reference"), replay
        assert not list(run_dir.glob(".checkpoint.pt.*.tmp")) and not (run_dir / ".lock").exists()


def test_a_run_killed_at_a_random_moment_resumes_identically(tmp_path: Path):
    check_kills(tmp_path, count=1)


@pytest.mark.slow
def test_runs_killed_at_five_random_moments_resume_identically(tmp_path: Path):
    check_kills(tmp_path, count=5)


@pytest.mark.slow
def test_multisync_runs_killed_at_three_random_moments_resume_identically(tmp_path: Path):
    """The learner is killed; its workers end by themselves (their pipes close), and the
    resumed run's new workers continue the saved episodes."""
    check_kills(tmp_path, count=3, args=MULTISYNC)


def test_a_finished_run_extended_ends_as_the_longer_run(tmp_path: Path):
    """A finished run resumed with more episodes: the episodes that ended in its last batch
    past its budget are counted first, so it ends as the longer run does from the start."""
    run_dir, longer = tmp_path / "run", tmp_path / "longer"
    # 20-step episodes: the grids' episodes often end at one step, past the budget too
    args = [arg for arg in ARGS if not arg.startswith("episodes=")] + ["env.max_steps=20"]
    assert run(*args, "episodes=7", f"hydra.run.dir={run_dir}", cwd=tmp_path).returncode == 0
    assert len(episode_rows(run_dir)) == 7
    grown = run(*args, "episodes=13", f"resume={run_dir}", cwd=tmp_path)
    assert grown.returncode == 0, grown.stderr[-2000:]
    assert run(*args, "episodes=13", f"hydra.run.dir={longer}", cwd=tmp_path).returncode == 0
    assert episode_rows(run_dir) == episode_rows(longer)
    assert outcome(run_dir) == outcome(longer)
