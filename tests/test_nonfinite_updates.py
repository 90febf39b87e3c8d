"""A non-finite loss or gradient stops the run before the optimiser step; an empty batch is
skipped."""

from __future__ import annotations

from pathlib import Path

import pytest
import tiny_runs
import torch

from torchrl_hrl import keys
from torchrl_hrl.experiment import HRLTrainer, TrainConfig, load_checkpoint
from torchrl_hrl.learner import NonFiniteUpdateError


def tiny_config(**overrides) -> TrainConfig:
    return tiny_runs.tiny_config(**({"episodes": 12, "checkpoint_every": 2} | overrides))


def poison_worker_reward(trainer: HRLTrainer, *, from_batch: int) -> None:
    """From batch ``from_batch`` on, every step's worker reward is nan."""
    agent = trainer.updater.agent
    reward = agent.worker_reward

    def poisoned(batch):
        out = reward(batch)
        if trainer.batches >= from_batch:
            batch.get(("next", keys.WORKER_REWARD)).fill_(float("nan"))
        return out

    agent.worker_reward = poisoned


def parameters(trainer: HRLTrainer) -> list[torch.Tensor]:
    return [p.detach().clone() for p in trainer.updater.agent.workers.parameters()]


def test_a_nan_reward_stops_the_run_naming_the_update_and_batch(tmp_path: Path):
    trainer = HRLTrainer.from_config(tiny_config(), tmp_path)
    poison_worker_reward(trainer, from_batch=90)
    before = None
    learn = trainer.updater.learn

    def remember_then_learn(batch, *, episodes):
        nonlocal before
        before = parameters(trainer)
        return learn(batch, episodes=episodes)

    trainer.updater.learn = remember_then_learn
    with pytest.raises(NonFiniteUpdateError, match=r"batch 90 .*: a2c update: loss is nan"):
        trainer.train()
    after = parameters(trainer)
    assert all(torch.equal(a, b) for a, b in zip(before, after))  # no step was taken
    assert all(bool(torch.isfinite(p).all()) for p in after)
    saved = load_checkpoint(tmp_path / "checkpoint.pt")  # the checkpoint before it resumes
    assert saved["counters"]["batches"] < 90
    resumed = HRLTrainer.from_config(tiny_config(resume=str(tmp_path)), tmp_path).train()
    assert resumed["episodes"] == 12


def test_a_nan_in_the_replay_buffer_stops_the_replay_update(tmp_path: Path):
    trainer = HRLTrainer.from_config(tiny_config(), tmp_path)
    buffer = trainer.updater.buffer
    sample = buffer.sample

    def poisoned_sample(*args, **kwargs):
        out = sample(*args, **kwargs)
        out.get(trainer.updater.losses.sil.tensor_keys.sil_return)[0] = float("inf")
        return out

    buffer.sample = poisoned_sample
    with pytest.raises(NonFiniteUpdateError, match="sil update: loss is"):
        trainer.train()


def test_an_empty_batch_is_skipped(tmp_path: Path):
    trainer = HRLTrainer.from_config(tiny_config(), tmp_path)
    batch = trainer.collect_batch(iter(trainer.collector))
    before = parameters(trainer)
    assert trainer.updater.learn(batch[:, :0], episodes=0) == {}
    assert all(torch.equal(a, b) for a, b in zip(before, parameters(trainer)))
    figures = trainer.updater.learn(batch, episodes=0)
    assert all(torch.isfinite(torch.tensor(v)) for v in figures.values())
