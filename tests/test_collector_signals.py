"""SIGINT and SIGTERM with every collector kind: a multi-process collector's workers leave them
to the learner, which checkpoints at the next batch, exits 128 + N with one line and resumes;
a signal while the run starts (torch importing, the workers starting) stops it at its first
batch the same way. The default suite checks it in this process (a signal sent to the workers
and one to the learner); the slow one runs the recipe in a process group of its own and signals
it as a terminal's Ctrl-C or ``kill`` does: ``pytest --runslow -m slow
tests/test_collector_signals.py``.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import forked_recipes
import pytest
from tiny_runs import tiny_config

from torchrl_hrl.experiment import CollectorConfig, Trainer, TrainingInterrupted, load_checkpoint
from torchrl_hrl.experiment.run_directory import LOCK_NAME

ROOT = Path(__file__).resolve().parent.parent
TRAIN = str(ROOT / "recipes" / "train.py")
ARGS = [  # the multi-process kinds with their two default workers
    "env.num_envs=4",
    "replay.batch_size=32",
    "logger.progress=false",
    "checkpoint_every=0",
    "episodes=30",
]


def ignored_signals(pid: int) -> set[int]:
    """The signals process ``pid`` ignores (``SigIgn`` of Linux's /proc status)."""
    status = Path(f"/proc/{pid}/status").read_text()
    mask = int(status.split("SigIgn:")[1].split()[0], 16)
    return {number for number in range(1, 65) if mask >> (number - 1) & 1}


@pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="reads Linux's /proc")
def test_workers_ignore_the_stop_signals_and_the_learner_stops_at_the_next_batch(tmp_path: Path):
    """SIGINT to each worker of a multisync collector, then to the learner: the workers go on
    (they would have ended, failing the collector), and the learner stops at the next batch
    with its checkpoint (which the slow tests resume) and shuts the workers down."""
    config = tiny_config(collector=CollectorConfig(kind="multisync", workers=2), checkpoint_every=0)
    handler = signal.getsignal(signal.SIGINT)
    trainer = Trainer.from_config(config, tmp_path)
    workers = multiprocessing.active_children()
    alive = []

    def signal_everyone() -> None:
        if not alive:  # after the first batch: each worker, then this process
            for worker in workers:
                assert ignored_signals(worker.pid) >= {signal.SIGINT, signal.SIGTERM}
                os.kill(worker.pid, signal.SIGINT)
            time.sleep(0.5)
            alive.extend(worker.is_alive() for worker in workers)
            signal.raise_signal(signal.SIGINT)

    trainer.register_op("post_batch", signal_everyone)
    with pytest.raises(TrainingInterrupted) as stopped:
        trainer.train()
    assert len(workers) == 2 and alive == [True, True]
    assert stopped.value.checkpoint == tmp_path / "checkpoint.pt"
    saved = load_checkpoint(stopped.value.checkpoint)
    assert len(saved["episodes"]["rows"]) == stopped.value.episodes < 16
    assert saved["counters"]["batches"] == 1  # the signal came at the first batch boundary
    assert not any(worker.is_alive() for worker in workers)  # shut down on the way out
    assert signal.getsignal(signal.SIGINT) is handler  # the trainer's handler is gone


def start(kind: str, run_dir: Path, cwd: Path) -> subprocess.Popen:
    """The recipe in a process group of its own (a terminal's Ctrl-C signals the group)."""
    return subprocess.Popen(
        [sys.executable, TRAIN, f"collector.kind={kind}", *ARGS, f"hydra.run.dir={run_dir}"],
        cwd=cwd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def wait_for(condition, timeout: float = 240) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "the run did not get there in time"
        time.sleep(0.05)


def episodes_logged(run_dir: Path) -> int:
    path = run_dir / "episodes.csv"
    return len(path.read_text().splitlines()) - 1 if path.exists() else 0


#: When the signal comes: while torch imports (a second after the start, once the interpreter
#: runs the recipe's first line: a signal before it ends the process as it would any), while the
#: run is built (its collector's workers starting), or after its first episodes.
MOMENTS = {
    "importing": lambda run_dir: time.sleep(1.0) is None,
    "building": lambda run_dir: (run_dir / ".run_files.json").exists(),
    "running": lambda run_dir: episodes_logged(run_dir) >= 4,
}


def check_stop_and_resume(
    tmp_path: Path, kind: str, stop: signal.Signals, moment: str, *, to_group: bool
) -> None:
    run_dir = tmp_path / "run"
    process = start(kind, run_dir, tmp_path)
    wait_for(lambda: MOMENTS[moment](run_dir))
    if to_group:
        os.killpg(process.pid, stop)
    else:
        process.send_signal(stop)
    _, stderr = process.communicate(timeout=240)
    lines = [line for line in stderr.splitlines() if "[torchrl][" not in line]
    episodes = episodes_logged(run_dir)
    assert process.returncode == 128 + stop and len(lines) == 1, stderr[-3000:]
    assert lines[0] == (
        f"{stop.name}: stopped after {episodes} episodes; checkpoint {run_dir}/checkpoint.pt "
        f"written (resume={run_dir} continues the run)"
    )
    if moment != "running":
        assert episodes == 0
    assert not (run_dir / LOCK_NAME).exists() and not list(run_dir.glob(".checkpoint.pt.*.tmp"))
    before = (run_dir / "episodes.csv").read_text().splitlines()
    resumed = forked_recipes.run(
        "train.py", f"collector.kind={kind}", *ARGS, f"resume={run_dir}", cwd=tmp_path
    )
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert json.loads((run_dir / "summary.json").read_text())["episodes"] == 30
    assert (run_dir / "episodes.csv").read_text().splitlines()[: len(before)] == before


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["multisync", "multiasync"])
@pytest.mark.parametrize(
    ("stop", "to_group"), [(signal.SIGINT, True), (signal.SIGTERM, False), (signal.SIGTERM, True)]
)
def test_a_signal_to_a_multi_process_run_checkpoints_and_resumes(
    tmp_path: Path, kind: str, stop: signal.Signals, to_group: bool
):
    check_stop_and_resume(tmp_path, kind, stop, "running", to_group=to_group)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["single", "multisync", "multiasync"])
@pytest.mark.parametrize("moment", ["importing", "building"])
def test_a_ctrl_c_while_the_run_starts_stops_it_at_its_first_batch(
    tmp_path: Path, kind: str, moment: str
):
    check_stop_and_resume(tmp_path, kind, signal.SIGINT, moment, to_group=True)
