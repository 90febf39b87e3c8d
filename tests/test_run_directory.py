"""Run directories: the writer's lock, refusal of a directory holding a run, and config digests."""

from __future__ import annotations

import errno
import json
import os
import shutil
import socket
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from torchrl_hrl.experiment import TrainConfig
from torchrl_hrl.experiment.cli.command_line import CONFIG_DIR, validated_config
from torchrl_hrl.experiment.cli.config_store import (
    register_configs,
    run_digest,
    run_env,
    run_seed,
)
from torchrl_hrl.experiment.config import TrainRunConfig
from torchrl_hrl.experiment.run_directory import (
    CONFIG_YAML,
    LOCK_NAME,
    MANIFEST_NAME,
    RunDirectoryError,
    RunLock,
    config_digest,
    open_run_directory,
    write_manifest,
)

RECIPES = Path(__file__).resolve().parent.parent / "recipes"

register_configs()


def dead_pid() -> int:
    """The pid of a process that has exited."""
    process = subprocess.Popen([sys.executable, "-c", "pass"])
    process.wait()
    return process.pid


def test_a_second_writer_is_refused_naming_pid_and_host(tmp_path: Path):
    with RunLock(tmp_path):
        lock = json.loads((tmp_path / LOCK_NAME).read_text())
        assert (lock["pid"], lock["host"]) == (os.getpid(), socket.gethostname())
        with pytest.raises(RunDirectoryError, match=f"in use by pid {os.getpid()} on host"):
            RunLock(tmp_path).acquire()
    assert not (tmp_path / LOCK_NAME).exists()  # released
    RunLock(tmp_path).acquire().release()


def test_the_lock_of_a_dead_process_is_taken_over(tmp_path: Path):
    stale = {"pid": dead_pid(), "host": socket.gethostname(), "started": 0.0}
    (tmp_path / LOCK_NAME).write_text(json.dumps(stale))
    lock = RunLock(tmp_path).acquire()
    assert lock.took_over == stale
    assert json.loads((tmp_path / LOCK_NAME).read_text())["pid"] == os.getpid()
    lock.release()


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("", "it is empty"),
        ("\x00\x00garbage", "it is not a lock file"),
        ('{"pid": -1, "host": "HOST"}', "it is not a lock file"),  # os.kill(-1) would be all
        ('{"pid": "DEAD", "host": "HOST", "started": 0}', "it is not a lock file"),
        ('{"pid": DEAD, "host": "HOST", "started": 0}', "pid DEAD is gone"),
    ],
)
def test_an_empty_garbage_or_dead_lock_is_taken_over_with_a_note(
    tmp_path: Path, capsys, text: str, why: str
):
    pid = str(dead_pid())
    lock_file = tmp_path / LOCK_NAME
    lock_file.write_text(text.replace("DEAD", pid).replace("HOST", socket.gethostname()))
    os.utime(lock_file, (0, time.time() - 10))  # older than a start writing it
    lock = RunLock(tmp_path).acquire()
    assert (
        capsys.readouterr().err
        == f"{tmp_path}: took over a stale lock ({why.replace('DEAD', pid)})\n"
    )
    assert json.loads(lock_file.read_text())["pid"] == os.getpid()
    lock.release()


def test_an_empty_lock_being_written_now_is_refused(tmp_path: Path):
    (tmp_path / LOCK_NAME).write_text("")
    with pytest.raises(RunDirectoryError, match="another process is starting a run here"):
        RunLock(tmp_path).acquire()


def test_a_live_lock_is_refused_naming_its_pid(tmp_path: Path):
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        holder = {"pid": live.pid, "host": socket.gethostname(), "started": 0.0}
        (tmp_path / LOCK_NAME).write_text(json.dumps(holder))
        with pytest.raises(RunDirectoryError, match=f"^{tmp_path}: in use by pid {live.pid} "):
            RunLock(tmp_path).acquire()
    finally:
        live.kill()
        live.wait()


def test_no_lock_outlives_a_full_disk_at_start(tmp_path: Path, monkeypatch):
    def full_disk(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr("torchrl_hrl.experiment.run_directory.json.dump", full_disk)
    with pytest.raises(OSError, match="No space left"):
        open_run_directory(tmp_path, resume=False, overwrite=False)
    assert not (tmp_path / LOCK_NAME).exists()
    monkeypatch.undo()
    open_run_directory(tmp_path, resume=False, overwrite=False).release()  # the next start runs


def test_a_lock_from_another_host_is_refused_with_how_to_clear_it(tmp_path: Path):
    other = {"pid": dead_pid(), "host": "elsewhere", "started": 0.0}
    (tmp_path / LOCK_NAME).write_text(json.dumps(other))
    with pytest.raises(RunDirectoryError, match=f"host elsewhere.*remove {tmp_path / LOCK_NAME}"):
        RunLock(tmp_path).acquire()


def test_a_directory_holding_a_run_needs_resume_or_overwrite(tmp_path: Path):
    write_manifest(tmp_path)
    (tmp_path / "episodes.csv").write_text("episode\n1\n")
    (tmp_path / "summary.json").write_text("{}")
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(RunDirectoryError, match="holds a finished run; resume="):
        open_run_directory(tmp_path, resume=False, overwrite=False)
    assert (tmp_path / "episodes.csv").read_text() == "episode\n1\n"
    assert not (tmp_path / LOCK_NAME).exists()
    with pytest.raises(RunDirectoryError, match="stopped before its first checkpoint, so nothing"):
        open_run_directory(tmp_path, resume=True, overwrite=False)
    lock = open_run_directory(tmp_path, resume=False, overwrite=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == [LOCK_NAME, MANIFEST_NAME, "notes.txt"]
    lock.release()


def test_stale_checkpoint_temporaries_are_removed(tmp_path: Path):
    (tmp_path / ".checkpoint.pt.abc123.tmp").write_bytes(b"half")
    open_run_directory(tmp_path, resume=False, overwrite=False).release()
    assert [p.name for p in tmp_path.iterdir()] == [MANIFEST_NAME]  # written with the run
    assert json.loads((tmp_path / MANIFEST_NAME).read_text())["files"] == [
        "episodes.csv",
        "summary.json",
        "checkpoint.pt",
        "config.yaml",
        "logs",
    ]


def test_a_run_without_a_checkpoint_is_named_as_such_both_ways(tmp_path: Path):
    write_manifest(tmp_path)
    (tmp_path / CONFIG_YAML).write_text("seed: 0\n")  # a run killed before its checkpoint
    with pytest.raises(RunDirectoryError) as error:
        open_run_directory(tmp_path, resume=False, overwrite=False)
    assert str(error.value) == (
        f"{tmp_path}: holds a run stopped before its first checkpoint; overwrite=true starts it "
        "again, or choose another hydra.run.dir"
    )
    with pytest.raises(RunDirectoryError) as error:
        open_run_directory(tmp_path, resume=True, overwrite=False)
    assert str(error.value) == (
        f"{tmp_path}: holds a run stopped before its first checkpoint, so nothing to resume; "
        f"the command without resume= and with hydra.run.dir={tmp_path} overwrite=true starts "
        "it again"
    )
    open_run_directory(tmp_path, resume=False, overwrite=True).release()
    assert [p.name for p in tmp_path.iterdir()] == [MANIFEST_NAME]


def test_a_mistyped_resume_path_is_refused_and_not_created(tmp_path: Path):
    missing = tmp_path / "no" / "such" / "run"
    with pytest.raises(RunDirectoryError, match=f"^{missing}: no such run directory to resume$"):
        open_run_directory(missing, resume=True, overwrite=False)
    assert list(tmp_path.iterdir()) == []


def test_files_no_run_manifest_lists_are_refused_and_kept(tmp_path: Path):
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "mine.txt").write_text("mine")
    (tmp_path / CONFIG_YAML).write_text("mine: 1\n")
    for resume, overwrite in ((False, True), (False, False), (True, False)):
        with pytest.raises(RunDirectoryError) as error:
            open_run_directory(tmp_path, resume=resume, overwrite=overwrite)
        assert str(error.value) == (
            f"{tmp_path}: holds config.yaml, logs but no run manifest ({MANIFEST_NAME}) lists "
            "them, so they are not a run's; move them away or choose another hydra.run.dir"
        )
    assert (tmp_path / "logs" / "mine.txt").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == [CONFIG_YAML, "logs"]


def test_a_run_from_before_the_manifest_resumes_and_gets_one(tmp_path: Path):
    for name in ("checkpoint.pt", CONFIG_YAML, "episodes.csv"):
        (tmp_path / name).write_text("old run")
    open_run_directory(tmp_path, resume=True, overwrite=False).release()
    assert (tmp_path / MANIFEST_NAME).is_file()
    open_run_directory(tmp_path, resume=False, overwrite=True).release()
    assert [p.name for p in tmp_path.iterdir()] == [MANIFEST_NAME]


@pytest.mark.parametrize("link", ["episodes.csv", "summary.json", "logs/scalars/train.csv", "logs"])
def test_a_symlink_among_the_run_files_is_refused(tmp_path: Path, link: str):
    run_dir, outside = tmp_path / "run", tmp_path / "outside"
    (run_dir / "logs" / "scalars").mkdir(parents=True)
    outside.mkdir()
    (outside / "target").write_text("the user's")
    for name in ("checkpoint.pt", CONFIG_YAML, "episodes.csv", "summary.json"):
        (run_dir / name).write_text("run")
    write_manifest(run_dir)
    path = run_dir / link
    if path.is_dir():
        shutil.rmtree(path)
    else:
        path.unlink(missing_ok=True)
    path.symlink_to(outside / "target" if "." in link else outside)
    for resume, overwrite in ((True, False), (False, True)):
        with pytest.raises(RunDirectoryError, match=f"^{path}: is a symlink; a run writes only"):
            open_run_directory(run_dir, resume=resume, overwrite=overwrite)
    assert (outside / "target").read_text() == "the user's"
    assert path.is_symlink()


def test_digest_changes_with_every_value_but_not_with_how_the_command_runs():
    base = asdict(TrainConfig())
    digest = config_digest(base)
    assert config_digest(asdict(TrainConfig(seed=1))) != digest
    changed = asdict(TrainConfig())
    changed["loss"]["lr"] = 0.01
    assert config_digest(changed) != digest
    changed = asdict(TrainConfig())
    changed["env"]["slip"] = 0.3
    assert config_digest(changed) != digest
    same = asdict(TrainConfig(resume="runs/x"))
    same["logger"]["progress"] = False
    assert config_digest(same) == digest


def test_the_recipe_digest_is_the_digest_of_the_built_config():
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["env=kdt16", "loss.lr=0.01"])
    from omegaconf import OmegaConf

    assert run_digest(_root_=cfg) == config_digest(asdict(OmegaConf.to_object(cfg)))


def test_a_single_run_keeps_the_digest_it_had_before_seed_groups_and_a_group_has_its_own():
    """``seeds: null`` is left out of the digest, so a run's directory name is the one it had
    before the key existed; a seed group's seeds are in it."""
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        single = compose(config_name="train", overrides=["seed=2"])
        groups = [compose(config_name="train", overrides=[f"seeds={s}"]) for s in ("[2]", "[2,3]")]
    run = validated_config(single, TrainRunConfig).train_config()
    assert "seeds" not in asdict(run)
    assert run_digest(_root_=single) == config_digest(asdict(run))
    digests = {run_digest(_root_=cfg) for cfg in (single, *groups)}
    assert len(digests) == 3


@pytest.mark.parametrize(
    ("seed", "seeds", "name"),
    [(4, None, "seed4"), (0, [2], "seeds2"), (0, [0, 1, 2], "seeds0-2"), (0, [5, 1], "seeds5_1")],
)
def test_a_group_directory_is_named_by_its_seeds(seed, seeds, name):
    assert run_seed(seed, seeds) == name


@pytest.mark.parametrize(("overrides", "name"), [([], "kdt8"), (["env.size=9"], "kdt9")])
def test_a_kdt_run_is_filed_under_its_grids_size(overrides: list[str], name: str):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["env=kdt8", *overrides])
    assert run_env("kdt8", _root_=cfg) == name
