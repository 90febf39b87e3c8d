"""End-to-end checks of HRLTrainer: determinism, resume, evaluation and learning."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import torch
from tiny_runs import tiny_config

from torchrl_hrl.envs.kdt import KeyDoorTreasureEnv
from torchrl_hrl.experiment import (
    CollectorConfig,
    HRLTrainer,
    KDTEnvConfig,
    TrainConfig,
    evaluate,
)
from torchrl_hrl.experiment import evaluation as evaluation_module
from torchrl_hrl.experiment.resume_policy import ResumeRefusedError


def episode_rows(run_dir: Path) -> list[dict]:
    """``episodes.csv`` without the wall time, which no two runs share."""
    with open(run_dir / "episodes.csv", newline="") as handle:
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(handle)]


def without_wall_time(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in ("wall_s", "config")}


def test_same_seed_gives_the_same_episodes(tmp_path: Path):
    first = HRLTrainer.from_config(tiny_config(), tmp_path / "a").train()
    second = HRLTrainer.from_config(tiny_config(), tmp_path / "b").train()
    assert episode_rows(tmp_path / "a") == episode_rows(tmp_path / "b")
    assert without_wall_time(first) == without_wall_time(second)
    other = HRLTrainer.from_config(tiny_config(seed=1), tmp_path / "c")
    other.train()
    assert episode_rows(tmp_path / "c") != episode_rows(tmp_path / "a")


def test_outputs_of_a_run(tmp_path: Path):
    summary = HRLTrainer.from_config(tiny_config(), tmp_path).train()
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved == json.loads(json.dumps(summary))
    for key in (
        "episodes",
        "env_steps",
        "wall_s",
        "final100_reward",
        "final100_steps",
        "final100_steps_ratio",
        "final100_solve_rate",
        "episodes_to_solve",
        "policy_params",
        "value_params",
        "options",
        "config",
    ):
        assert key in saved
    assert saved["episodes"] == 16 and len(episode_rows(tmp_path)) == 16
    assert [int(r["episode"]) for r in episode_rows(tmp_path)] == list(range(1, 17))
    assert saved["config"]["env"]["size"] == 8
    assert (tmp_path / "logs" / "scalars" / "epsilon.csv").is_file()
    assert (tmp_path / "checkpoint.pt").is_file()


def die_after(trainer: HRLTrainer, episodes: int, monkeypatch) -> None:
    """Make ``trainer`` die after the batch in which ``episodes`` have ended, as a kill would:
    no checkpoint of its own, its collector shut down."""
    process = trainer._process

    def process_then_die(batch, wall_s):
        rows = process(batch, wall_s)
        if trainer.episodes.count >= episodes:
            raise KeyboardInterrupt("killed")
        return rows

    monkeypatch.setattr(trainer, "_process", process_then_die)
    with pytest.raises(KeyboardInterrupt):
        trainer.train()


def test_resumed_run_ends_as_the_uninterrupted_one(tmp_path: Path, monkeypatch):
    uninterrupted = HRLTrainer.from_config(tiny_config(), tmp_path / "whole").train()
    # past the checkpoint at 6 episodes, before the end
    die_after(HRLTrainer.from_config(tiny_config(), tmp_path / "killed"), 9, monkeypatch)
    assert 6 <= len(episode_rows(tmp_path / "killed")) < 16

    resumed = HRLTrainer.from_config(
        tiny_config(resume=str(tmp_path / "killed")), tmp_path / "killed"
    )
    summary = resumed.train()
    assert without_wall_time(summary) == without_wall_time(uninterrupted)
    assert episode_rows(tmp_path / "killed") == episode_rows(tmp_path / "whole")
    epsilon_steps = [
        int(line.split(",")[0])
        for line in (tmp_path / "killed" / "logs" / "scalars" / "epsilon.csv").read_text().split()
    ]
    assert epsilon_steps == sorted(set(epsilon_steps))  # no batch logged twice


def test_resume_refuses_a_mismatched_checkpoint(tmp_path: Path):
    HRLTrainer.from_config(tiny_config(episodes=4), tmp_path).train()
    config = tiny_config(resume=str(tmp_path), episodes=4)
    config.worker.architecture = "multihead"
    with pytest.raises(
        ResumeRefusedError, match=r"worker.architecture \('separate' -> 'multihead'\)"
    ):
        HRLTrainer.from_config(config, tmp_path / "other")
    assert not (tmp_path / "other").exists()


def test_greedy_evaluation_from_a_checkpoint(tmp_path: Path, monkeypatch):
    HRLTrainer.from_config(tiny_config(), tmp_path).train()
    rows = evaluate(tmp_path, episodes=3)
    assert len(rows) == 3
    for row in rows:
        assert 0 <= row["task_reward"] <= 3 and 1 <= row["steps"] <= 300
    calls = []
    choose = evaluation_module.set_exploration_type

    def record(kind):
        calls.append(kind)
        return choose(kind)

    monkeypatch.setattr(evaluation_module, "set_exploration_type", record)
    evaluate(tmp_path, episodes=1)
    assert calls == [evaluation_module.ExplorationType.DETERMINISTIC]


def random_policy_steps(size: int, episodes: int) -> float:
    """Mean episode length of uniformly random actions on the layout of seed 0."""
    env = KeyDoorTreasureEnv(size=size, batch_size=(episodes,), share_layout=True, seed=0)
    rollout = env.rollout(300, break_when_any_done=False)
    done = rollout["next", "done"].squeeze(-1)
    first = done & (done.cumsum(-1) == 1)
    return float(rollout["next", "elapsed_steps"][first].float().mean())


@pytest.mark.parametrize("kind", ["single", "multisync", "multiasync"])
def test_training_learns_on_a_small_grid(tmp_path: Path, kind: str):
    """With one process and with two collector workers (options discovered on the learner
    reach the workers through the weight sync): the last episodes are solved, in under half
    the steps of a random policy."""
    torch.manual_seed(0)
    baseline = random_policy_steps(size=8, episodes=64)
    config = tiny_config(episodes=160, checkpoint_every=0)
    config.env.num_envs = 16
    config.collector.kind = kind
    HRLTrainer.from_config(config, tmp_path).train()
    rows = episode_rows(tmp_path)
    last = rows[-20:]
    assert sum(int(r["solved"]) for r in last) >= 19
    learned = sum(int(r["steps"]) for r in last) / len(last)
    assert learned < 0.5 * baseline, (learned, baseline)


@pytest.mark.slow
@pytest.mark.parametrize("architecture", ["separate", "multihead"])
@pytest.mark.parametrize("size", [8, 16])
def test_thesis_protocol_targets(tmp_path: Path, size: int, architecture: str):
    """One seed of the thesis protocol against the RESULTS.md targets (minutes per case)."""
    config = TrainConfig(env=KDTEnvConfig(size=size, num_envs=16 if size == 8 else 32))
    config.worker.architecture = architecture
    config.logger.progress = False
    summary = HRLTrainer.from_config(config, tmp_path).train()
    assert summary["final100_solve_rate"] == 1.0
    assert summary["final100_steps_ratio"] <= 1.4


def test_one_process_discovers_after_every_step_and_learns_every_batch(tmp_path: Path):
    """The collector yields one step per part; each part goes to discovery, and four parts,
    in order, make one learning batch."""
    config = tiny_config()
    assert config.collector.discovery_steps == 1
    trainer = HRLTrainer.from_config(config, tmp_path)
    discovered = []
    discover = trainer.updater.discover
    trainer.updater.discover = lambda part: (discovered.append(part.shape), discover(part))
    parts = iter(trainer.collector)
    first, second = trainer.collect_batch(parts), trainer.collect_batch(parts)
    trainer.collector.shutdown()
    steps = config.collector.steps_per_batch
    assert discovered == [torch.Size([4, 1])] * (2 * steps)
    assert first.shape == second.shape == torch.Size([4, steps])
    # consecutive steps: the option state carried from each step's "next" to the following one
    for batch in (first, second):
        for t in range(steps - 1):
            running = ~batch["next", "option_end"][:, t].squeeze(-1)
            assert torch.equal(
                batch["option"][:, t + 1][running], batch["next", "option"][:, t][running]
            )
            assert torch.equal(batch["position"][:, t + 1], batch["next", "position"][:, t])


def test_a_collector_that_yields_one_buffer_still_gives_every_step(tmp_path: Path):
    """A batch is its parts joined when it is whole: a collector with ``return_same_td=True``
    overwrites the part it yielded, so each part is copied as it comes."""
    trainer = HRLTrainer.from_config(tiny_config(), tmp_path)
    trainer.collector.return_same_td = True
    seen = []
    discover = trainer.updater.discover
    trainer.updater.discover = lambda part: (seen.append(part.clone()), discover(part))
    batch = trainer.collect_batch(iter(trainer.collector))
    trainer.collector.shutdown()
    assert len(seen) == trainer.steps_per_batch > 1
    assert not torch.equal(seen[0]["position"], seen[-1]["position"])
    assert (batch == torch.cat(seen, dim=-1)).all()


def test_parts_in_one_buffer_from_a_collector_that_does_not_say_so_are_refused(tmp_path: Path):
    trainer = HRLTrainer.from_config(tiny_config(), tmp_path)

    def one_buffer(parts):  # a collector writing in place without return_same_td=True
        buffer = None
        for part in parts:
            buffer = part.clone() if buffer is None else buffer.update_(part)
            yield buffer

    with pytest.raises(RuntimeError, match="return_same_td=True"):
        trainer.collect_batch(one_buffer(iter(trainer.collector)))
    trainer.collector.shutdown()


def test_steps_per_discovery_must_divide_the_batch():
    with pytest.raises(ValueError, match="collector.steps_per_discovery"):
        TrainConfig(collector=CollectorConfig(steps_per_batch=4, steps_per_discovery=3))
    with pytest.raises(ValueError, match="multiasync"):
        CollectorConfig(kind="multiasync", steps_per_batch=4, steps_per_discovery=1)
    assert CollectorConfig(kind="multisync").discovery_steps == 4


def test_a_resumed_multisync_run_ends_as_the_uninterrupted_one(tmp_path: Path, monkeypatch):
    """Each collector worker seeds torch from the run's seed and its stream, so a multisync
    run gives the same episodes every time (the killed run's, up to its checkpoint, are the
    uninterrupted run's); the workers' running episodes (their collectors' running
    tensordicts, their envs' grids and random streams, their torch streams) are in the
    checkpoint, so the resumed run continues them, as one process does."""

    def config(**overrides) -> TrainConfig:
        run = tiny_config(episodes=12, checkpoint_every=4, **overrides)
        run.env.max_steps = 20  # short episodes: a short run
        run.collector.kind = "multisync"
        return run

    uninterrupted = HRLTrainer.from_config(config(), tmp_path / "whole").train()
    die_after(HRLTrainer.from_config(config(), tmp_path / "killed"), 7, monkeypatch)
    assert 4 <= len(episode_rows(tmp_path / "killed")) < 12
    resumed = HRLTrainer.from_config(config(resume=str(tmp_path / "killed")), tmp_path / "killed")
    assert without_wall_time(resumed.train()) == without_wall_time(uninterrupted)
    assert episode_rows(tmp_path / "killed") == episode_rows(tmp_path / "whole")
