"""Sweeps under Hydra's launchers: the joblib, fork and submitit launchers give the basic launcher's
runs episode for episode, a refused job is named while the others finish, resume works in a
job, two jobs never get one directory, and the launcher configs compose.

Each sweep is a few tiny runs in fresh processes; most of a test's time (35-55 s each on the
shared 2-core machine at load 7) is those processes importing torch, so the basic launcher's
runs are made once and shared by the tests that compare with them.
"""

from __future__ import annotations

import csv
import doctest
import json
import shutil
import subprocess
from pathlib import Path

import forked_recipes
import pytest
from hydra import compose, initialize_config_dir
from tiny_runs import TINY

from torchrl_hrl.experiment.cli import sweep_jobs
from torchrl_hrl.experiment.cli.command_line import CONFIG_DIR, check_command_line
from torchrl_hrl.experiment.cli.config_store import register_configs

register_configs()


def sweep(launcher: str, directory: Path, *overrides: str) -> subprocess.CompletedProcess:
    """``recipes/train.py -m`` with ``launcher`` into ``directory`` (at most two jobs at once)."""
    parallel = ["hydra.launcher.n_jobs=2"] if launcher in ("joblib", "fork") else []
    command = ["-m", f"hydra/launcher={launcher}", *parallel, *TINY, *overrides]
    return forked_recipes.run(
        "train.py", *command, f"hydra.sweep.dir={directory}", cwd=directory.parent, timeout=300
    )


def runs_of(directory: Path) -> dict[str, list[list[str]]]:
    """Each run directory's name and its episodes.csv rows without the wall_s column."""
    runs = {}
    for episodes in sorted(directory.glob("*/episodes.csv")):
        with episodes.open(newline="") as handle:
            rows = list(csv.reader(handle))
        wall = rows[0].index("wall_s")
        runs[episodes.parent.name] = [row[:wall] + row[wall + 1 :] for row in rows]
    return runs


def launcher_of(directory: Path) -> str:
    return json.loads((directory / sweep_jobs.SWEEP_JSON).read_text())["launcher"]


@pytest.fixture(scope="module")
def basic_sweep(tmp_path_factory) -> Path:
    """Seeds 0, 1 and 2, one after the other: the runs every launcher must reproduce."""
    directory = tmp_path_factory.mktemp("basic") / "sweep"
    result = sweep("basic", directory, "episodes=4", "seed=0,1,2")
    assert result.returncode == 0, result.stderr[-2000:]
    assert launcher_of(directory) == "basic"
    return directory


def run_of(sweep_dir: Path, seed: int) -> Path:
    (run,) = sweep_dir.glob(f"kdt8-separate-seed{seed}-*")
    return run


# ----------------------------------------------------------------------------- joblib, fork
@pytest.mark.parametrize("launcher", ["joblib", "fork"])
def test_a_parallel_launcher_gives_the_basic_launchers_runs_and_names_a_refused_job(
    basic_sweep: Path, tmp_path: Path, launcher: str
):
    """Two jobs at once, the third refused: its directory holds a finished run already."""
    directory = tmp_path / "sweep"
    occupied = directory / run_of(basic_sweep, 2).name
    shutil.copytree(run_of(basic_sweep, 2), occupied)
    result = sweep(launcher, directory, "episodes=4", "seed=0,1,2")
    assert result.returncode == 1
    # the job's own line as it stops, and Hydra's at the end of the sweep
    named = [line for line in result.stderr.splitlines() if line.startswith("job #2 (")]
    assert len(named) == 2 and all("seed=2): run directory error: " in line for line in named)
    assert named[0].endswith(
        "holds a finished run; resume=" + f"{occupied} continues it, "
        "overwrite=true replaces it, or choose another hydra.run.dir"
    )
    expected = runs_of(basic_sweep)
    assert len(expected) == 3 and all(len(rows) == 5 for rows in expected.values())
    assert (
        runs_of(directory) == expected
    )  # the first two run beside each other, episode for episode
    assert not (directory / sweep_jobs.SWEEP_JSON).exists()  # a sweep that failed has none


# ----------------------------------------------------------------------------- submitit
def test_submitit_resumes_the_runs_of_a_sweep_locally(basic_sweep: Path, tmp_path: Path):
    """Two jobs, each continuing a copy of the finished 4-episode seed-0 run to 6 episodes."""
    copies = [tmp_path / name for name in ("a", "b")]
    for copy in copies:
        shutil.copytree(run_of(basic_sweep, 0), copy)
    directory = tmp_path / "sweep"
    result = sweep("submitit_local", directory, "episodes=6", f"resume={copies[0]},{copies[1]}")
    assert result.returncode == 0, result.stderr[-2000:]
    resumed = runs_of(tmp_path)
    assert sorted(resumed) == ["a", "b"] and resumed["a"] == resumed["b"]
    assert (
        len(resumed["a"]) == 7
        and resumed["a"][:5] == runs_of(basic_sweep)[run_of(basic_sweep, 0).name]
    )
    for copy in copies:
        assert json.loads((copy / "summary.json").read_text())["episodes"] == 6
    # the jobs' own directories of the sweep are removed: each wrote its resumed run
    assert sorted(p.name for p in directory.iterdir()) == [
        ".submitit",
        "multirun.yaml",
        "sweep.json",
    ]
    assert launcher_of(directory) == "submitit_local"


@pytest.mark.slow
def test_submitit_gives_the_basic_launchers_runs_in_a_four_job_sweep(
    basic_sweep: Path, tmp_path: Path
):
    directory = tmp_path / "sweep"
    result = sweep("submitit_local", directory, "episodes=4", "seed=0,1,2,3")
    assert result.returncode == 0, result.stderr[-2000:]
    runs = runs_of(directory)
    assert len(runs) == 4 and all(len(rows) == 5 for rows in runs.values())
    assert {name: runs[name] for name in runs_of(basic_sweep)} == runs_of(basic_sweep)


# ----------------------------------------------------------------------------- directories
@pytest.mark.parametrize(
    ("overrides", "repeated"),
    [
        (["seed=0,0"], "seed=0"),
        (["logger.progress=true,false"], "logger.progress=False"),  # not in the digest
    ],
)
def test_two_jobs_with_one_run_directory_are_refused_before_anything_runs(
    overrides: list[str], repeated: str
):
    refusal = check_command_line(["-m", *overrides])
    assert refusal is not None and refusal.startswith("config error: jobs #0 (")
    assert f"and #1 ({repeated}) would write the same run directory" in refusal
    assert check_command_line(["-m", "seed=0,1", "worker=separate,multihead"]) is None
    assert check_command_line(["-m", "resume=runs/a,runs/b"]) is None


# ----------------------------------------------------------------------------- configs
def composed_hydra(config_name: str, *overrides: str):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name, overrides=list(overrides), return_hydra_config=True).hydra


@pytest.mark.parametrize("config_name", ["train", "transfer"])
def test_a_sweep_runs_on_every_core_with_joblib_and_records_its_wall_time(config_name: str):
    hydra = composed_hydra(config_name)
    assert hydra.launcher._target_.endswith("JoblibLauncher") and hydra.launcher.n_jobs == -1
    assert (
        hydra.callbacks.sweep_clock._target_ == "torchrl_hrl.experiment.cli.sweep_jobs.SweepClock"
    )
    assert composed_hydra(config_name, "hydra/launcher=basic").launcher._target_.endswith(
        "BasicLauncher"
    )


def test_the_slurm_config_asks_one_core_per_job():
    launcher = composed_hydra(
        "train", "hydra/launcher=slurm", "hydra.launcher.partition=cpu"
    ).launcher
    assert launcher._target_.endswith("SlurmLauncher")
    assert (launcher.cpus_per_task, launcher.tasks_per_node, launcher.partition) == (1, 1, "cpu")


def test_the_sweep_clock_example_runs():
    results = doctest.testmod(sweep_jobs, globs={})
    assert results.attempted > 0 and results.failed == 0
