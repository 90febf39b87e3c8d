"""The train recipe as a careful user meets it: refused commands write nothing and exit 2 with
one line, runs never share a directory by accident, a second writer is stopped, and resume
refuses what it cannot honour."""

from __future__ import annotations

import importlib.util
import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import forked_recipes
import pytest
import torch

from torchrl_hrl.envs.family import FLOAT32_MAX
from torchrl_hrl.experiment.cli.command_line import check_command_line, unwritable_directory
from torchrl_hrl.experiment.run_directory import LOCK_NAME

ROOT = Path(__file__).resolve().parent.parent
TRAIN = str(ROOT / "recipes" / "train.py")
TINY = [
    "episodes=6",
    "env.num_envs=3",
    "replay.batch_size=32",
    "logger.progress=false",
    "checkpoint_every=2",
]


def train(*args: str, cwd: Path, fresh: bool = False) -> subprocess.CompletedProcess:
    """``python recipes/train.py args...`` in ``cwd``: forked from a warm process
    (tests/forked_recipes.py), or with ``fresh`` in a fresh interpreter."""
    if not fresh:
        return forked_recipes.run("train.py", *args, cwd=cwd, timeout=300)
    return subprocess.run(
        [sys.executable, TRAIN, *args],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        cwd=cwd,
    )


def snapshot(directory: Path) -> dict[str, bytes]:
    """Every file under ``directory`` and its bytes."""
    return {
        str(p.relative_to(directory)): p.read_bytes() for p in directory.rglob("*") if p.is_file()
    }


def last_line(result: subprocess.CompletedProcess) -> str:
    lines = [line for line in result.stderr.splitlines() if "[torchrl][INFO]" not in line]
    assert len(lines) == 1, result.stderr[-2000:]
    return lines[0]


REFUSALS = [
    ("seed=-1", "seed must be in [0, 4294967295]"),
    ("seed=18446744073709551616", "seed must be in [0, 4294967295]"),
    ("seed=2^64", "cannot parse the override"),
    ("loss.lr=inf", "loss.lr must be a finite number"),
    ("loss.lr=1e30", "loss.lr must be in (0, 1]"),
    ("manager.task_success_reward=nan", "manager.task_success_reward must be a finite number"),
    ("manager.success_reward=1e308", "manager.success_reward must be a finite number within"),
    (
        "manager.task_success_reward=1e39",
        "manager.task_success_reward must be a finite number within float32",
    ),
    ("~seed", "~seed: a config key cannot be deleted; set it instead (seed=<value>)"),
    ("seed=null", "seed=null field 'seed' is not Optional"),
    ("manager.capacity=1", "manager.capacity must be >= 8"),
    ("manager.exploration=ucb", "manager.exploration must be one of ['epsilon', 'count']"),
    ("device=cuda:7", "CUDA device"),
    ("device=foo", "device must be one of ('cpu', 'cuda')"),
    ("+foo=1", "foo is not a config key (allowed: env, worker"),
    ("+loss.lrr=0.5", "loss.lrr is not a config key (allowed: lr, adam_eps"),
    ("loss.lrr=0.5", "loss.lrr is not a config key"),
    ("worker=transformer", "'worker/transformer' (allowed for 'worker': multihead, separate)"),
    ("env.size=4000", "needs about"),
    ("episodes=0", "episodes must be >= 1"),
    ("env.slip=0.1,0.3", "needs -m"),
    ("resume=/tmp/é", "Hydra reads this value only quoted; pass \"resume='/tmp/é'\""),
    ("hydra.run.dir=/tmp/run!", "pass \"hydra.run.dir='/tmp/run!'\""),
    ("worker.hidden=100000", "past preflight.first_episode_s=120"),
    ("preflight.first_episode_s=0", "preflight.first_episode_s must be > 0 or null"),
    (
        "collector.workers=3",
        "collector.workers=3: collector.workers is read only by collector.kind=multisync or "
        "multiasync; this run has collector.kind=single",
    ),
]


@pytest.mark.parametrize(("override", "message"), REFUSALS)
def test_every_bad_value_or_key_is_one_line_naming_it(override: str, message: str):
    line = check_command_line([*TINY, override])
    assert line is not None and line.startswith("config error: ") and message in line
    assert "\n" not in line


def test_the_float32_bound_of_config_values_is_torchs():
    assert FLOAT32_MAX == torch.finfo(torch.float32).max
    assert check_command_line([*TINY, f"manager.task_success_reward={FLOAT32_MAX!r}"]) is None


@pytest.mark.skipif(importlib.util.find_spec("wandb") is not None, reason="wandb is installed")
def test_a_missing_logger_package_is_named():
    line = check_command_line([*TINY, "logger.backend=wandb"])
    assert line is not None and "needs the 'wandb' package" in line


def test_every_job_of_a_sweep_is_checked_before_any_runs():
    assert check_command_line(["-m", *TINY, "env.slip=0.1,0.3"]) is None
    line = check_command_line(["-m", *TINY, "env.slip=0.1,1.5"])
    assert line is not None and "env.slip must be in [0, 1], got 1.5" in line


def test_collector_workers_is_taken_only_where_a_kind_reads_it():
    """With one process (the default kind) it would be ignored, under a run directory of its
    own; a resume repeats its run's command line, which the resume policy checks."""
    assert check_command_line([*TINY, "collector.workers=2"]) is not None  # even the default
    sweep = ["-m", *TINY, "collector.kind=single,multisync", "collector.workers=3"]
    line = check_command_line(sweep)
    assert line is not None and "collector.workers is read only by" in line
    for kind in ("multisync", "multiasync"):
        assert check_command_line([*TINY, f"collector.kind={kind}", "collector.workers=3"]) is None
    assert check_command_line([*TINY, "collector.workers=3", "resume=/tmp/a-run"]) is None


@pytest.mark.parametrize(
    "override", ["loss.lr=inf", "+loss.lrr=0.5", "env.size=4000", "collector.workers=3"]
)
def test_a_refused_command_writes_nothing_and_exits_2(tmp_path: Path, override: str):
    result = train(*TINY, override, cwd=tmp_path)
    assert result.returncode == 2, result.stderr[-2000:]
    assert last_line(result).startswith("config error: ")
    assert list(tmp_path.iterdir()) == []


def test_a_command_forked_from_a_warm_process_ends_as_in_a_fresh_interpreter(tmp_path: Path):
    """The tests' forked commands (tests/forked_recipes.py) stand for fresh interpreters."""
    ends = []
    for fresh in (True, False):
        (tmp_path / str(fresh)).mkdir()
        result = train(*TINY, "loss.lr=inf", cwd=tmp_path / str(fresh), fresh=fresh)
        ends.append((result.returncode, result.stdout, last_line(result)))
    assert ends[0] == ends[1] and ends[0][0] == 2
    assert [list(p.iterdir()) for p in tmp_path.iterdir()] == [[], []]


def test_runs_differing_in_any_value_get_their_own_directory_and_a_rerun_is_refused(
    tmp_path: Path,
):
    first = train(*TINY, cwd=tmp_path)
    assert first.returncode == 0, first.stderr[-2000:]
    second = train(*TINY, "loss.lr=0.01", cwd=tmp_path)
    assert second.returncode == 0, second.stderr[-2000:]
    runs = sorted((tmp_path / "runs").iterdir())
    assert len(runs) == 2 and all(r.name.startswith("kdt8-separate-seed0-") for r in runs)
    before = snapshot(tmp_path)
    again = train(*TINY, cwd=tmp_path)
    assert again.returncode == 2
    assert "holds a finished run; resume=" in last_line(again)
    assert snapshot(tmp_path) == before  # nothing appended, replaced or added
    replaced = train(*TINY, "overwrite=true", cwd=tmp_path)
    assert replaced.returncode == 0, replaced.stderr[-2000:]
    assert len(list((tmp_path / "runs").iterdir())) == 2


def test_a_sweep_over_any_key_writes_every_job_to_its_own_directory(tmp_path: Path):
    result = train("-m", "env.slip=0.1,0.3", *TINY[:-1], "episodes=3", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    (sweep,) = (tmp_path / "multirun").iterdir()
    jobs = sorted(p for p in sweep.iterdir() if p.is_dir())
    assert len(jobs) == 2
    slips = {
        json.loads((job / "summary.json").read_text())["config"]["env"]["slip"] for job in jobs
    }
    assert slips == {0.1, 0.3}


def test_a_second_writer_is_stopped_in_one_line(tmp_path: Path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    try:
        lock = {"pid": holder.pid, "host": os.uname().nodename, "started": time.time()}
        (run_dir / LOCK_NAME).write_text(json.dumps(lock))
        result = train(*TINY, f"hydra.run.dir={run_dir}", cwd=tmp_path)
        assert result.returncode == 2
        assert f"in use by pid {holder.pid}" in last_line(result)
        assert sorted(p.name for p in run_dir.iterdir()) == [LOCK_NAME]
    finally:
        holder.kill()
        holder.wait()
    # the holder is gone: its lock is stale and the run goes ahead
    result = train(*TINY, f"hydra.run.dir={run_dir}", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    assert not (run_dir / LOCK_NAME).exists()


@pytest.mark.slow  # a run in a fresh process, about 20 s on 2 cores
def test_a_file_system_error_is_one_line_with_its_own_exit_code(tmp_path: Path):
    run_dir = tmp_path / "run"

    def small_files() -> None:  # a file-size limit the checkpoint does not fit in
        resource.setrlimit(resource.RLIMIT_FSIZE, (16_384, 16_384))

    result = subprocess.run(
        [sys.executable, TRAIN, *TINY, f"hydra.run.dir={run_dir}"],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        cwd=tmp_path,
        preexec_fn=small_files,
    )
    assert result.returncode == 3, result.stderr[-2000:]
    assert last_line(result) == f"file system error in {run_dir}: File too large"
    assert not (run_dir / LOCK_NAME).exists()
    assert not list(run_dir.glob(".checkpoint.pt.*.tmp"))


def test_a_run_directory_hydra_cannot_make_is_one_line_before_it_tries(tmp_path: Path, monkeypatch):
    read_only = tmp_path / "read-only"
    read_only.mkdir()
    # os.access answers for a read-only file system or a directory without permission (root
    # passes the permission bits, so the tests stand in for it)
    monkeypatch.setattr(os, "access", lambda path, mode: Path(path) != read_only)
    run_dir = f"{read_only}/a/b"
    assert unwritable_directory([*TINY, f"hydra.run.dir={run_dir}"]) == (
        f"file system error: hydra.run.dir={run_dir}: {read_only} cannot be written"
    )
    sweep_dir = f"{read_only}/sweeps/${{now:%H-%M}}"
    assert unwritable_directory(["-m", f"hydra.sweep.dir={sweep_dir}"]) == (
        f"file system error: hydra.sweep.dir={sweep_dir}: {read_only} cannot be written"
    )
    assert unwritable_directory([f"hydra.run.dir={tmp_path}/elsewhere"]) is None
    assert unwritable_directory([f"hydra.run.dir={run_dir}", "--help"]) is None


@pytest.mark.slow  # three commands in fresh processes
def test_a_run_stopped_before_its_first_checkpoint_is_named_so_and_overwrite_restarts_it(
    tmp_path: Path,
):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / ".run_files.json").write_text('{"files": ["episodes.csv", "config.yaml"]}')
    (run_dir / "config.yaml").write_text("seed: 0\n")  # what a kill before the checkpoint left
    result = train(*TINY, f"hydra.run.dir={run_dir}", cwd=tmp_path)
    assert result.returncode == 2
    assert last_line(result) == (
        f"run directory error: {run_dir}: holds a run stopped before its first checkpoint; "
        "overwrite=true starts it again, or choose another hydra.run.dir"
    )
    result = train(*TINY, f"resume={run_dir}", cwd=tmp_path)
    assert result.returncode == 2
    assert "stopped before its first checkpoint, so nothing to resume" in last_line(result)
    result = train(*TINY, f"hydra.run.dir={run_dir}", "overwrite=true", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    assert (run_dir / "checkpoint.pt").is_file()


def test_resume_refuses_identity_changes_and_shrinking_budgets_writing_nothing(tmp_path: Path):
    run_dir = tmp_path / "run"
    assert train(*TINY, f"hydra.run.dir={run_dir}", cwd=tmp_path).returncode == 0
    before = snapshot(tmp_path)
    for change, message in [
        ("env.slip=0.3", "resume cannot change env.slip (0.2 -> 0.3)"),
        ("episodes=4", "resume cannot lower episodes (6 -> 4)"),
        ("replay.capacity=500", "resume cannot change replay.capacity"),
    ]:
        result = train(*TINY, change, f"resume={run_dir}", cwd=tmp_path)
        assert result.returncode == 2
        assert message in last_line(result)
        assert snapshot(tmp_path) == before  # Hydra's own directory for the command is gone too
    grown = train(*TINY, "episodes=9", "loss.lr=0.002", f"resume={run_dir}", cwd=tmp_path)
    assert grown.returncode == 0, grown.stderr[-2000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["episodes"] == 9
    assert [(c["key"], c["episode"]) for c in summary["changes"]] == [
        ("loss.lr", 6),
        ("episodes", 6),
    ]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


@pytest.mark.parametrize("stop", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_checkpoints_at_the_next_batch_and_exits_in_one_line(
    tmp_path: Path, stop: signal.Signals
):
    run_dir = tmp_path / "run"
    args = [*TINY[:-1], "episodes=40", "checkpoint_every=0", f"hydra.run.dir={run_dir}"]
    process = forked_recipes.start("train.py", *args, cwd=tmp_path)
    episodes = run_dir / "episodes.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if episodes.exists() and len(episodes.read_text().splitlines()) > 4:
            break
        time.sleep(0.05)
    process.send_signal(stop)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 128 + stop, stderr[-2000:]
    lines = [line for line in stderr.splitlines() if "[torchrl][INFO]" not in line]
    assert len(lines) == 1 and lines[0].startswith(f"{stop.name}: stopped after ")
    rows = episodes.read_text().splitlines()
    assert 4 <= len(rows) - 1 < 40 and f"stopped after {len(rows) - 1} episodes" in lines[0]
    assert (run_dir / "checkpoint.pt").is_file() and not (run_dir / LOCK_NAME).exists()
    resumed = train(*args[:-1], f"resume={run_dir}", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert json.loads((run_dir / "summary.json").read_text())["episodes"] == 40
    assert episodes.read_text().splitlines()[: len(rows)] == rows  # the episodes before it kept


def test_of_two_runs_started_at_once_in_one_directory_one_is_refused(tmp_path: Path):
    run_dir = tmp_path / "run"
    command = ["train.py", *TINY, f"hydra.run.dir={run_dir}"]
    processes = [forked_recipes.start(*command, cwd=tmp_path) for _ in range(2)]
    results = [(p.wait(timeout=300), p.communicate()[1]) for p in processes]
    codes = sorted(code for code, _ in results)
    assert codes == [0, 2], results
    refusal = next(err for code, err in results if code == 2)
    assert "run directory error: " in refusal
    rows = (run_dir / "episodes.csv").read_text().splitlines()
    assert len(rows) == 7 and "\x00" not in "".join(rows)
