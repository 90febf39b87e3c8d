"""The Trainer built from objects: hooks at stages, named checkpoint components, stock torchrl
collectors and loggers, and checkpoints of the code before components had names."""

from __future__ import annotations

import csv
import dataclasses
import shutil
from functools import partial
from pathlib import Path

import pytest
import torch
import torchrl.checkpoint
from tensordict import TensorDict
from torchrl.collectors import Collector, MultiAsyncCollector, MultiSyncCollector
from torchrl.envs.utils import ExplorationType
from torchrl.record.loggers import CSVLogger

from torchrl_hrl.experiment import (
    CheckpointError,
    EpisodeLog,
    HRLTrainer,
    HRLUpdater,
    KDTEnvConfig,
    ReplayConfig,
    TrainConfig,
    Trainer,
    make_agent,
    make_env,
    make_losses,
    make_optimizer,
    make_replay,
)
from torchrl_hrl.experiment.hooks import ScalarLogger

OLD = Path(__file__).resolve().parent / "old_checkpoint"


def old_checkpoint_config() -> TrainConfig:
    """The config of ``tests/old_checkpoint``'s run (see ``tests/old_checkpoint/make.py``)."""
    config = TrainConfig(
        episodes=16,
        checkpoint_every=6,
        env=KDTEnvConfig(size=8, num_envs=4),
        replay=ReplayConfig(batch_size=32, capacity=256),
    )
    config.logger.progress = False
    config.worker.hidden = 4
    return config


def episode_rows(path: Path) -> list[dict]:
    """An ``episodes.csv`` without the wall time, which no two runs share."""
    with open(path, newline="") as handle:
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(handle)]


def small_config(kind: str = "single") -> TrainConfig:
    """Two grids of 8x8 per process, 20-step episodes, SIL batches of 32."""
    config = TrainConfig(
        env=KDTEnvConfig(size=8, num_envs=2, max_steps=20), replay=ReplayConfig(batch_size=32)
    )
    config.collector.kind = kind
    config.collector.steps_per_batch = config.collector.steps_per_discovery = 10
    return config


def hierarchy(config: TrainConfig) -> HRLUpdater:
    torch.manual_seed(config.seed)
    agent = make_agent(config)
    return HRLUpdater(
        agent,
        make_losses(config, agent),
        make_optimizer(config, agent),
        *make_replay(config, agent),
    )


def one_process_collector(config: TrainConfig, updater: HRLUpdater) -> Collector:
    return Collector(
        make_env(config),
        updater.agent.policy,
        frames_per_batch=config.env.num_envs * config.collector.steps_per_batch,
        total_frames=-1,
        exploration_type=ExplorationType.RANDOM,
    )


# ------------------------------------------------------------------------ [W, B, T] batches
def test_episode_log_takes_stacked_worker_batches_as_their_rows():
    w, b, t = 2, 3, 4
    done = torch.zeros(w, b, t, 1, dtype=torch.bool)
    done[0, 1, 2] = done[1, 2, 0] = done[1, 0, 3] = True
    nxt = {
        "done": done,
        "terminated": done.clone(),
        "stage": torch.full((w, b, t), 2),
        "elapsed_steps": torch.arange(w * b * t).reshape(w, b, t),
        "optimal_steps": torch.full((w, b, t), 5),
    }
    stacked = TensorDict({"next": nxt}, batch_size=(w, b, t))
    rows = EpisodeLog(limit=None).record(stacked, 0.0)
    flat = EpisodeLog(limit=None).record(stacked.reshape(w * b, t), 0.0)
    assert rows == flat
    # time first, then the row (worker-major): row 5 at t=0, row 1 at t=2, row 3 at t=3
    assert [r["steps"] for r in rows] == [20, 6, 15]
    assert [r["env_steps"] for r in rows] == [6, 18, 24]  # all 6 rows step together


def test_a_stock_multisync_collector_and_a_torchrl_csv_logger(tmp_path: Path):
    """A MultiSyncCollector as torchrl builds it (stacked [W, B, T] batches) and a torchrl
    CSVLogger given as they are: the run ends with its episodes and logs its scalars."""
    config = small_config("multisync")  # whole-capacity option storage: shared weights
    updater = hierarchy(config)
    collector = MultiSyncCollector(
        [partial(make_env, config, num_envs=2, stream=index) for index in range(2)],
        updater.agent.policy,
        frames_per_batch=2 * 2 * config.collector.steps_per_batch,
        total_frames=-1,
        exploration_type=ExplorationType.RANDOM,
    )
    logger = CSVLogger("run", log_dir=str(tmp_path))
    trainer = Trainer(collector, updater, episodes=6, logger=logger, progress=False)
    summary = trainer.train()
    assert summary["episodes"] == 6 and trainer.episodes.count == 6
    assert trainer.env_steps % (2 * 2) == 0  # 2 workers x 2 grids a step
    epsilon = (tmp_path / "run" / "scalars" / "epsilon.csv").read_text().split()
    assert len(epsilon) == trainer.batches
    assert list(tmp_path.iterdir()) == [tmp_path / "run"]  # no run_dir: nothing else written


def test_a_multiasync_collector_without_env_row_index_is_refused(tmp_path: Path):
    config = small_config("multisync")  # make_env adds EnvRowIndex only for multiasync
    updater = hierarchy(config)
    collector = MultiAsyncCollector(
        [partial(make_env, config, num_envs=2, stream=index) for index in range(2)],
        updater.agent.policy,
        frames_per_batch=2 * config.collector.steps_per_batch,
        total_frames=-1,
    )
    rng = torch.get_rng_state()
    try:
        with pytest.raises(ValueError, match=r"^MultiAsyncCollector: .*EnvRowIndex") as refused:
            Trainer(collector, updater, episodes=4, progress=False)
        assert "\n" not in str(refused.value)
        assert torch.equal(torch.get_rng_state(), rng)  # the factories' seeding is undone
    finally:
        collector.shutdown()


# ------------------------------------------------------------------------ hooks and components
class Recorder:
    """A hook at every stage, with a checkpointed count of the batches it saw."""

    def __init__(self) -> None:
        self.calls: list[str] = []
        self.batches = 0

    def register(self, trainer: Trainer) -> None:
        for stage in ("setup", "pre_steps_log", "post_steps_log", "post_batch", "shutdown"):
            trainer.register_op(stage, partial(self.called, stage))
        trainer.register_op("post_steps_log", self.count)
        trainer.register_module("recorder", self)

    def called(self, stage: str, *args) -> None:
        self.calls.append(stage)

    def count(self, figures: dict) -> None:
        assert "epsilon" in figures
        self.batches += 1

    def state_dict(self) -> dict:
        return {"batches": self.batches}

    def load_state_dict(self, state: dict) -> None:
        self.batches = state["batches"]


def test_hooks_run_at_their_stages_and_their_state_is_a_named_component(tmp_path: Path):
    config = small_config()
    updater = hierarchy(config)
    recorder = Recorder()
    trainer = Trainer(
        one_process_collector(config, updater),
        updater,
        episodes=3,
        progress=False,
        hooks=[recorder],
    )
    assert HRLTrainer is Trainer
    assert list(trainer.modules) == [
        "learner",
        "acting",
        "episodes",
        "counters",
        "torch_rng",
        "recorder",
    ]
    with pytest.raises(RuntimeError, match="recorder is already registered"):
        trainer.register_module("recorder", recorder)
    with pytest.raises(ValueError, match="unknown stage 'post_optim'"):
        trainer.register_op("post_optim", print)
    trainer.train()
    n = trainer.batches
    per_batch = ["pre_steps_log", "post_steps_log"]
    expected = ["setup"] + (per_batch + ["post_batch"]) * (n - 1) + per_batch + ["shutdown"]
    assert recorder.calls == expected and recorder.batches == n
    state = trainer.state_dict()
    assert state["recorder"] == {"batches": n} and trainer.save() is None  # no checkpoint file
    assert list(tmp_path.iterdir()) == []

    again = Recorder()
    other = Trainer(
        one_process_collector(config, updater), updater, episodes=3, progress=False, hooks=[again]
    )
    other.load_state_dict(state)
    assert again.batches == n and other.batches == n
    with pytest.raises(CheckpointError, match="checkpoint has no 'recorder' component"):
        other.load_state_dict({k: v for k, v in state.items() if k != "recorder"})
    assert issubclass(CheckpointError, torchrl.checkpoint.CheckpointError)  # one except for both


def test_a_scalar_logger_hook_truncates_a_torchrl_csv_logger_on_load(tmp_path: Path):
    hook = ScalarLogger(CSVLogger("exp", log_dir=str(tmp_path)))
    for step in (10, 20, 30):
        hook.log({"loss": step / 10}, step=step)
    assert hook.state_dict() == {"step": 30}
    hook.load_state_dict({"step": 20})
    hook.close()
    assert (tmp_path / "exp" / "scalars" / "loss.csv").read_text().split() == ["10,1.0", "20,2.0"]
    with pytest.raises(TypeError, match="a torchrl logger"):
        ScalarLogger(object())


# ------------------------------------------------------------------------ old checkpoints
def test_a_checkpoint_of_the_code_before_named_components_resumes_exactly(tmp_path: Path):
    """``tests/old_checkpoint/run``: a run killed after 9 episodes by the code before
    checkpoint components had names (main at cb7389b), its checkpoint at 6 episodes and scalars
    logged past it. Resumed by today's code it writes the episodes the old code's uninterrupted
    run wrote, and logs no batch twice."""
    run_dir = tmp_path / "run"
    shutil.copytree(OLD / "run", run_dir)
    config = dataclasses.replace(old_checkpoint_config(), resume=str(run_dir))
    trainer = Trainer.from_config(config, run_dir)
    assert trainer.modules["logger"].step == trainer.env_steps  # from the old counters
    trainer.train()
    assert episode_rows(run_dir / "episodes.csv") == episode_rows(OLD / "whole_episodes.csv")
    steps = [
        int(line.split(",")[0])
        for line in (run_dir / "logs" / "scalars" / "epsilon.csv").read_text().split()
    ]
    assert steps == sorted(set(steps))  # no batch logged twice
