"""``hydra/launcher=fork`` (hydra_plugins/torchrl_hrl_fork_launcher/fork_launcher.py): each job
of a sweep in a process forked from the sweep's, at most ``n_jobs`` at once, and a job that
exits, dies or fails with an exception that does not load again is named in one line while the
others run to the end.

A tiny Hydra app stands in for the recipe (its jobs sleep and write what they saw), in one fresh
process per test that imports what the recipes import, as they do before Hydra starts; the
recipe's own runs under this launcher are compared with the basic launcher's in
tests/test_launchers.py and signalled in tests/test_sweep_stop.py.
"""

from __future__ import annotations

import doctest
import json
import subprocess
import sys
from pathlib import Path

import pytest

from torchrl_hrl.experiment.cli.command_line import CONFIG_DIR

APP = """
import json, os, signal, sys, time
from pathlib import Path

import hydra

import torchrl_hrl.experiment.cli.sweep_jobs  # what a recipe has imported when Hydra starts
import torchrl_hrl.experiment.trainer


class TwoArguments(Exception):  # pickles, but does not load again: args holds one
    def __init__(self, what, why):
        super().__init__(f"{what}: {why}")


@hydra.main(version_base="1.3", config_path=None, config_name=None)
def main(cfg):
    started = time.time()
    if cfg.end == "odd" and cfg.job == 1:
        raise TwoArguments("odd", "on purpose")
    if cfg.end == "kill" and cfg.job == 1:
        os.kill(os.getpid(), signal.SIGKILL)
    if cfg.end == "exit" and cfg.job == 1:
        sys.exit(3)
    time.sleep(cfg.sleep)
    seen = {"pid": os.getpid(), "parent": os.getppid(), "started": started, "ended": time.time()}
    Path(cfg.out, f"{cfg.job}.json").write_text(json.dumps(seen))


if __name__ == "__main__":
    print("sweep", os.getpid(), flush=True)
    main()
"""


def fork_sweep(tmp_path: Path, *overrides: str) -> tuple[subprocess.CompletedProcess, dict]:
    """The app's sweep under the fork launcher; its result and each finished job's record."""
    app, out = tmp_path / "app.py", tmp_path / "out"
    app.write_text(APP)
    out.mkdir()
    command = [
        sys.executable,
        str(app),
        "-m",
        "hydra/launcher=fork",
        f"hydra.searchpath=[file://{CONFIG_DIR}]",
        f"hydra.sweep.dir={tmp_path / 'sweep'}",
        f"+out={out}",
        *overrides,
    ]
    result = subprocess.run(command, capture_output=True, text=True, timeout=240, cwd=tmp_path)
    records = {int(p.stem): json.loads(p.read_text()) for p in out.glob("*.json")}
    return result, records


def sweep_pid(result: subprocess.CompletedProcess) -> int:
    return int(result.stdout.split("sweep ", 1)[1].split()[0])


def test_each_job_runs_in_a_child_of_the_sweep_at_most_n_jobs_at_once(tmp_path: Path):
    result, records = fork_sweep(
        tmp_path, "hydra.launcher.n_jobs=2", "+job=0,1,2,3,4", "+end=none", "+sleep=1.0"
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert sorted(records) == [0, 1, 2, 3, 4]
    pids = {record["pid"] for record in records.values()}
    assert len(pids) == 5 and sweep_pid(result) not in pids
    assert {record["parent"] for record in records.values()} == {sweep_pid(result)}
    # at each job's start, the jobs running then (itself among them) number at most two
    for record in records.values():
        at = record["started"]
        running = [r for r in records.values() if r["started"] <= at < r["ended"]]
        assert len(running) <= 2
    # and the five did not run one after the other: two ran side by side at some point
    overlaps = [
        (a, b)
        for a in records
        for b in records
        if a < b
        and records[a]["started"] < records[b]["ended"]
        and records[b]["started"] < records[a]["ended"]
    ]
    assert overlaps


@pytest.mark.parametrize(
    ("end", "said"),
    [
        ("exit", "+job=1 +end=exit +sleep=0.2): it exited with code 3"),
        ("kill", "+job=1 +end=kill +sleep=0.2): its process ended (signal SIGKILL)"),
        ("odd", "+job=1 +end=odd +sleep=0.2): its result does not load: TypeError: "),
    ],
)
def test_a_job_that_exits_dies_or_fails_oddly_is_named_while_the_others_finish(
    tmp_path: Path, end: str, said: str
):
    result, records = fork_sweep(
        tmp_path, "hydra.launcher.n_jobs=2", "+job=0,1,2", f"+end={end}", "+sleep=0.2"
    )
    assert result.returncode == 1
    assert sorted(records) == [0, 2]
    (line,) = [line for line in result.stderr.splitlines() if line.startswith("job #1 (+out=")]
    assert said in line


def test_n_jobs_must_be_minus_one_or_positive(tmp_path: Path):
    result, records = fork_sweep(
        tmp_path, "hydra.launcher.n_jobs=0", "+job=0,1", "+end=none", "+sleep=0"
    )
    assert result.returncode == 1 and not records
    assert "hydra.launcher.n_jobs must be -1 or at least 1, not 0" in result.stderr


def test_the_fork_launcher_example_runs():
    from hydra_plugins.torchrl_hrl_fork_launcher import fork_launcher

    results = doctest.testmod(fork_launcher, globs={})
    assert results.attempted > 0 and results.failed == 0
