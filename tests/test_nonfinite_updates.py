"""A non-finite loss, gradient, reward, return, priority or Q-value stops the run before it is
learnt from, naming the quantity; an empty batch is skipped."""

from __future__ import annotations

from pathlib import Path

import pytest
import tiny_runs
import torch
from tensordict import TensorDict

from torchrl_hrl import keys
from torchrl_hrl.baselines import EpisodeReturns
from torchrl_hrl.data import OptionSegmentRelabeler
from torchrl_hrl.experiment import HRLTrainer, TrainConfig, load_checkpoint
from torchrl_hrl.learner import NonFiniteUpdateError
from torchrl_hrl.options import OptionRegistry, TabularManager, WorkerReward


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


def test_a_stop_before_the_first_checkpoint_says_there_is_none(tmp_path: Path):
    trainer = HRLTrainer.from_config(tiny_config(checkpoint_every=100), tmp_path)
    poison_worker_reward(trainer, from_batch=1)
    with pytest.raises(NonFiniteUpdateError) as error:
        trainer.train()
    assert str(error.value).endswith(
        f"; it came before the first checkpoint: {tmp_path} holds none"
    )
    assert not (tmp_path / "checkpoint.pt").exists()


def test_a_nan_in_the_replay_buffer_stops_the_replay_update(tmp_path: Path):
    trainer = HRLTrainer.from_config(tiny_config(), tmp_path)
    buffer = trainer.updater.buffer
    sample = buffer.sample

    def poisoned_sample(*args, **kwargs):
        out = sample(*args, **kwargs)
        out.get(trainer.updater.losses.sil.tensor_keys.sil_return)[0] = float("inf")
        return out

    buffer.sample = poisoned_sample
    with pytest.raises(NonFiniteUpdateError, match="sil update: return is inf"):
        trainer.train()


def test_an_inf_env_reward_stops_the_run_and_leaves_the_q_table_alone(tmp_path: Path):
    trainer = HRLTrainer.from_config(tiny_config(), tmp_path)
    manager = trainer.updater.agent.manager
    learn, before = trainer.updater.learn, None

    def inf_reward_then_learn(batch, *, episodes):
        nonlocal before
        if trainer.batches == 3:  # what OptionTermination makes of an inf env reward
            nxt = batch.get("next")
            ended = nxt.get(keys.OPTION_END).squeeze(-1)
            nxt.get(keys.REWARD)[ended] = float("inf")
            nxt.get(keys.OPTION_RETURN)[ended] = float("inf")
            before = manager.q_table.clone()
        return learn(batch, episodes=episodes)

    trainer.updater.learn = inf_reward_then_learn
    with pytest.raises(
        NonFiniteUpdateError, match=r"^batch 3 .*: worker reward: env reward is inf; "
    ):
        trainer.train()
    assert torch.equal(manager.q_table, before)
    assert bool(torch.isfinite(manager.q_table).all())


def completed(option_return: float, **fields) -> dict:
    one = torch.zeros(1, dtype=torch.long)
    return {
        "stage": one,
        "region": one,
        "option": one,
        "option_return": torch.tensor([option_return]),
        "duration": torch.ones(1, dtype=torch.long),
        "next_stage": one,
        "next_region": one,
        "terminal": torch.ones(1, dtype=torch.bool),
    } | fields


@pytest.mark.parametrize(
    ("q", "option_return", "message"),
    [
        (0.0, float("nan"), "option return is nan"),
        (-3e38, 3e38, "TD error is inf"),  # finite inputs whose difference overflows float32
    ],
)
def test_the_tabular_update_refuses_a_non_finite_step(q, option_return, message):
    manager = TabularManager(OptionRegistry(num_regions=4, capacity=16))
    manager.q_table[0, 0, 0] = q
    before = manager.q_table.clone()
    with pytest.raises(NonFiniteUpdateError, match=f"^manager update: {message}$"):
        manager.update(**completed(option_return))
    assert torch.equal(manager.q_table, before)


def test_a_minus_inf_env_reward_is_refused_by_the_worker_reward():
    registry = OptionRegistry(num_regions=4, capacity=16)
    nav = registry.register_navigation(torch.tensor([0]), torch.tensor([1]))
    batch = TensorDict(
        {
            "option": nav,
            "option_start_region": torch.tensor([0]),
            "next": {
                "region": torch.tensor([1]),
                "event": torch.tensor([0]),
                "reward": torch.tensor([[float("-inf")]]),
                "option_end": torch.tensor([[True]]),
            },
        },
        [1],
    )
    with pytest.raises(NonFiniteUpdateError, match="^worker reward: env reward is -inf$"):
        WorkerReward(registry)(batch)
    assert keys.WORKER_REWARD not in batch["next"].keys()


def test_an_inf_episode_return_is_refused_before_the_buffer():
    returns = EpisodeReturns(["action"], gamma=0.5, max_steps=4)
    batch = TensorDict(
        {
            "action": torch.tensor([[0, 1]]),
            "next": {
                "reward": torch.tensor([[[float("inf")], [1.0]]]),
                "done": torch.tensor([[[False], [True]]]),
                "elapsed_steps": torch.tensor([[1, 2]]),
            },
        },
        [1, 2],
    )
    with pytest.raises(NonFiniteUpdateError, match="^episode returns: sil return is inf$"):
        returns(batch)


def test_an_overflowing_option_segment_return_is_refused_before_the_buffer():
    registry = OptionRegistry(num_regions=4, capacity=16)
    nav = registry.register_navigation(torch.tensor([0]), torch.tensor([1]))
    step = {"option": nav[None], "stage": torch.tensor([[0]])}
    batch = TensorDict(  # two steps of one option, each paid 3e38: the return overflows
        {
            **step,
            "local_cell": torch.tensor([[5, 5]]),
            "action": torch.tensor([[2, 2]]),
            "region": torch.tensor([[0, 0]]),
            "stage": torch.tensor([[0, 0]]),
            "option": nav.expand(1, 2),
            "option_start_region": torch.tensor([[0, 0]]),
            "option_start_stage": torch.tensor([[0, 0]]),
            "option_steps": torch.tensor([[0, 1]]),
            "next": {
                "local_cell": torch.tensor([[5, 1]]),
                "option": nav.expand(1, 2),
                "option_steps": torch.tensor([[1, 2]]),
                "region": torch.tensor([[0, 1]]),
                "stage": torch.tensor([[0, 0]]),
                "event": torch.tensor([[0, 0]]),
                "worker_reward": torch.full((1, 2, 1), 3e38),
                "option_end": torch.tensor([[[False], [True]]]),
                "option_terminated": torch.tensor([[[False], [True]]]),
            },
        },
        [1, 2],
    )
    relabeler = OptionSegmentRelabeler(registry, gamma=1.0)
    with pytest.raises(NonFiniteUpdateError, match="^relabelling: sil return is inf$"):
        relabeler(batch)


def test_an_empty_batch_is_skipped(tmp_path: Path):
    trainer = HRLTrainer.from_config(tiny_config(), tmp_path)
    batch = trainer.collect_batch(iter(trainer.collector))
    before = parameters(trainer)
    assert trainer.updater.learn(batch[:, :0], episodes=0) == {}
    assert all(torch.equal(a, b) for a, b in zip(before, parameters(trainer)))
    figures = trainer.updater.learn(batch, episodes=0)
    assert all(torch.isfinite(torch.tensor(v)) for v in figures.values())
