"""Seed groups (torchrl_hrl/experiment/seed_group.py): a seed's run is the same alone, in a group
of one and after another seed; group.json's medians; a group killed with SIGKILL resumes to the
uninterrupted group's episodes; a directory holding a group is refused, a changed resume too."""

from __future__ import annotations

import csv
import dataclasses
import json
import signal
import time
from pathlib import Path

import forked_recipes
import numpy as np
import pytest
from recipe_modules import load_recipe
from tiny_runs import tiny_config

from torchrl_hrl.experiment import (
    KDTEnvConfig,
    ReplayConfig,
    RunDirectoryError,
    TrainConfig,
    Trainer,
    TrainingInterrupted,
)
from torchrl_hrl.experiment.agents.flat import FlatPPOConfig
from torchrl_hrl.experiment.cli.command_line import check_command_line
from torchrl_hrl.experiment.config import TrainRunConfig
from torchrl_hrl.experiment.seed_group import (
    GROUP_FIGURES,
    GROUP_JSON,
    MANIFEST_JSON,
    run_group,
    started_seeds,
)


def episode_rows(run_dir: Path) -> list[dict]:
    with open(run_dir / "episodes.csv", newline="") as handle:
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(handle)]


def outcome(run_dir: Path, *, config: bool = True) -> dict:
    """summary.json less the wall time (and, for a resumed run, its config naming resume=)."""
    summary = json.loads((run_dir / "summary.json").read_text())
    left_out = ("wall_s", "changes") + (() if config else ("config",))
    return {k: v for k, v in summary.items() if k not in left_out}


def short_episodes(**overrides) -> TrainConfig:
    """:func:`tiny_config` with episodes of at most 20 steps."""
    return tiny_config(env=KDTEnvConfig(size=8, num_envs=4, max_steps=20), **overrides)


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> Path:
    """Seed 3 alone, in a group of one and after seed 1."""
    root = tmp_path_factory.mktemp("groups")
    Trainer.from_config(short_episodes(seed=3), root / "alone").train()
    run_group(short_episodes(), [3], root / "one")
    run_group(short_episodes(), [1, 3], root / "two")
    return root


def test_a_seed_runs_the_same_alone_in_a_group_of_one_and_after_another_seed(runs: Path):
    alone = episode_rows(runs / "alone")
    assert episode_rows(runs / "one" / "seed3") == alone
    assert episode_rows(runs / "two" / "seed3") == alone
    assert outcome(runs / "one" / "seed3") == outcome(runs / "alone")
    assert outcome(runs / "two" / "seed3") == outcome(runs / "alone")
    assert episode_rows(runs / "two" / "seed1") != alone  # the seed does change the run


def test_group_json_has_each_seed_and_the_median_with_its_interval(runs: Path):
    group = json.loads((runs / "two" / GROUP_JSON).read_text())
    assert group["seeds"] == [1, 3]
    assert set(group["figures"]) == set(GROUP_FIGURES)
    for seed in (1, 3):
        summary = json.loads((runs / "two" / f"seed{seed}" / "summary.json").read_text())
        assert group["runs"][f"seed{seed}"]["final100_reward"] == summary["final100_reward"]
    rewards = [group["runs"][f"seed{seed}"]["final100_reward"] for seed in (1, 3)]
    figure = group["figures"]["final100_reward"]
    assert figure["median"] == pytest.approx(float(np.median(rewards)))
    assert figure["low"] == pytest.approx(min(rewards)) and figure["seeds"] == 2
    assert figure["high"] == pytest.approx(max(rewards))
    assert not (runs / "two" / ".lock").exists()
    assert not (runs / "two" / "seed1" / ".lock").exists()


def test_plot_finds_a_groups_runs_and_not_the_group_itself(runs: Path):
    found = load_recipe("plot").find_runs([runs / "two"])
    assert [path.name for path in found] == ["seed1", "seed3"]


def test_a_flat_baseline_groups_too(tmp_path: Path):
    config = short_episodes(agent=FlatPPOConfig(), replay=ReplayConfig())  # PPO reads no replay
    Trainer.from_config(dataclasses.replace(config, seed=2), tmp_path / "alone").train()
    run_group(config, [0, 2], tmp_path / "group")
    assert episode_rows(tmp_path / "group" / "seed2") == episode_rows(tmp_path / "alone")


def test_a_directory_holding_a_group_is_refused_and_overwrite_replaces_it(runs: Path, tmp_path):
    group_dir = tmp_path / "group"
    group_dir.mkdir()
    (group_dir / "notes.txt").write_text("the user's")
    (group_dir / MANIFEST_JSON).write_text("{}")
    with pytest.raises(RunDirectoryError, match="holds a seed group; resume="):
        run_group(short_episodes(episodes=4), [0], group_dir)
    run_group(short_episodes(episodes=4, overwrite=True), [0], group_dir)
    assert (group_dir / GROUP_JSON).is_file() and (group_dir / "notes.txt").exists()


@pytest.mark.parametrize(
    ("seeds", "changed"), [([1, 3, 5], "seeds"), ([1, 3], "env.slip")], ids=["seeds", "config"]
)
def test_a_group_resumes_unchanged(runs: Path, seeds: list[int], changed: str):
    config = short_episodes(resume=str(runs / "two"))
    if changed == "env.slip":
        config.env.slip = 0.5
    before = (runs / "two" / GROUP_JSON).read_text()
    with pytest.raises(RunDirectoryError, match=f"{changed} differs from the stopped group's"):
        run_group(config, seeds, runs / "two")
    assert (runs / "two" / GROUP_JSON).read_text() == before


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["seeds=[0,0]"], "config error: seeds must not repeat a seed"),
        (["seeds=[]"], "config error: seeds must name at least one seed"),
        (["seeds=[1,2]", "seed=3"], "config error: seed=3: seed is not read by a seed group"),
        (["-m", "seeds=[1,2]", "seed=0,1"], "config error: seed=0: seed is not read by a seed"),
        (["seed_group=batched"], "config error: seed_group is read only with seeds=[...]"),
        (["seeds=[1,2]", "seed_group=both"], "config error: seed_group must be 'in_turn' or"),
    ],
)
def test_bad_seeds_are_refused_in_one_line(arguments: list[str], message: str):
    refusal = check_command_line(arguments)
    assert refusal is not None and refusal.startswith(message), refusal


ARGS = [
    "episodes=24",
    "env.num_envs=3",
    "env.max_steps=20",
    "replay.batch_size=32",
    "logger.progress=false",
]


def test_a_group_killed_with_sigkill_resumes_to_the_uninterrupted_groups_episodes(tmp_path):
    group_dir = tmp_path / "killed"
    command = ["train.py", "seeds=[0,1]", *ARGS, "checkpoint_every=3"]
    process = forked_recipes.start(*command, f"hydra.run.dir={group_dir}", cwd=tmp_path)
    second = group_dir / "seed1"
    deadline = time.monotonic() + 300
    while not (second / "checkpoint.pt").exists() and time.monotonic() < deadline:
        time.sleep(0.02)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert (group_dir / "seed0" / "summary.json").is_file()  # the first run had finished
    assert not (second / "summary.json").exists()  # the second was killed under way
    assert not (group_dir / GROUP_JSON).exists()
    # resume= alone: the group's seeds are its manifest's
    resume = [*ARGS, "checkpoint_every=3", f"resume={group_dir}"]
    finish = forked_recipes.run("train.py", *resume, cwd=tmp_path)
    assert finish.returncode == 0, finish.stderr[-2000:]
    # the killed run uninterrupted, in this process, from the config the group started with
    started = json.loads((group_dir / MANIFEST_JSON).read_text())
    config = dataclasses.replace(TrainConfig.from_dict(started["config"]), seed=1)
    Trainer.from_config(config, tmp_path / "reference").train()
    assert episode_rows(second) == episode_rows(tmp_path / "reference")
    assert outcome(second, config=False) == outcome(tmp_path / "reference", config=False)
    group = json.loads((group_dir / GROUP_JSON).read_text())
    assert list(group["runs"]) == ["seed0", "seed1"]
    assert not (group_dir / ".lock").exists() and not (second / ".lock").exists()


def test_one_trainer_refuses_a_group_config(tmp_path: Path):
    config = TrainRunConfig(**vars(short_episodes()), seeds=[0, 1])
    with pytest.raises(ValueError, match="^seeds: a seed group is trained by"):
        Trainer.from_config(config, tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_a_group_whose_manifest_is_not_one_is_refused_on_resume(tmp_path: Path):
    group_dir = tmp_path / "group"
    group_dir.mkdir()
    (group_dir / MANIFEST_JSON).write_text("{not json")
    with pytest.raises(RunDirectoryError, match=f"{MANIFEST_JSON}: not valid JSON"):
        run_group(short_episodes(resume=str(group_dir)), [0], group_dir)
    (group_dir / MANIFEST_JSON).write_text('{"seeds": [], "config": {}}')
    with pytest.raises(RunDirectoryError, match="not a seed group's manifest"):
        started_seeds(group_dir)
    assert sorted(path.name for path in group_dir.iterdir()) == [MANIFEST_JSON]


def test_a_group_stopped_by_a_signal_keeps_its_runs_and_resumes_to_the_same_episodes(tmp_path):
    """A stop requested in the second run once 5 of its episodes ended (what SIGINT does): it
    checkpoints at its next batch, the group raises with group.json unwritten and no lock left,
    and its resume ends as the uninterrupted group."""

    def stop_seed_1(seed: int, config: TrainConfig, trainer: Trainer) -> None:
        def stop_past_five() -> None:
            if trainer.episodes.count >= 5:
                trainer.request_stop(signal.SIGINT)

        if seed == 1:
            trainer.register_op("post_batch", stop_past_five)

    group_dir = tmp_path / "stopped"
    with pytest.raises(TrainingInterrupted, match=r"^SIGINT: stopped after (\d+) episodes") as stop:
        run_group(short_episodes(), [0, 1], group_dir, on_start=stop_seed_1)
    assert 5 <= stop.value.episodes < 16  # under way
    assert (group_dir / "seed0" / "summary.json").is_file()
    assert (group_dir / "seed1" / "checkpoint.pt").is_file()
    assert not (group_dir / GROUP_JSON).exists() and not (group_dir / ".lock").exists()
    run_group(short_episodes(resume=str(group_dir)), [0, 1], group_dir)
    run_group(short_episodes(), [0, 1], tmp_path / "whole")
    for seed in (0, 1):
        stopped, whole = group_dir / f"seed{seed}", tmp_path / "whole" / f"seed{seed}"
        assert episode_rows(stopped) == episode_rows(whole)
        assert outcome(stopped, config=False) == outcome(whole, config=False)
