"""Transfer between tasks: dormant options (registry, manager), what a task takes over
(carry_over and a tiny run of two tasks), its figures, its switches and the recipe's directory."""

from __future__ import annotations

import copy
import dataclasses
import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_hrl.data import make_sil_buffer
from torchrl_hrl.experiment import (
    EpisodeLog,
    FlatPPOConfig,
    GymEnvConfig,
    HRLTrainer,
    KDTEnvConfig,
    MiniGridEnvConfig,
    ReplayConfig,
    RunDirectoryError,
    TrainConfig,
    TrainingInterrupted,
    load_checkpoint,
    summarise,
)
from torchrl_hrl.experiment.cli.command_line import check_command_line
from torchrl_hrl.experiment.config import TransferConfig, TransferRunConfig, check_transfer
from torchrl_hrl.experiment.transfer import (
    MANIFEST_JSON,
    TASK_FIGURES,
    TRANSFER_JSON,
    carry_over,
    open_transfer_directory,
    run_figures,
    run_transfer,
    task_configs,
    transfer_capacity,
)
from torchrl_hrl.options import OptionRegistry, TabularManager
from torchrl_hrl.options.registry import EXPLORATION, NAVIGATION, TASK

ROOT = Path(__file__).resolve().parent.parent


def tensor(*values):
    return torch.tensor(values)


def registry_with_options() -> OptionRegistry:
    """Regions 0..3; navigation 0->1 (id 4), 1->2 (id 5); task (1, key) seen in stage 0
    (id 6), task (2, door) seen in stage 1 (id 7)."""
    registry = OptionRegistry(num_regions=4, capacity=12)
    registry.register_navigation(tensor(0, 1), tensor(1, 2))
    registry.register_task(tensor(1, 2), tensor(0, 1), tensor(1, 2))
    return registry


# ------------------------------------------------------------------------------- registry
def test_dormant_options_are_unavailable_until_observed_and_keep_their_ids():
    registry, reference = registry_with_options(), registry_with_options()
    assert not registry._has_dormant  # the default path never wakes anything
    assert registry.make_dormant().tolist() == [4, 5, 6, 7]
    assert registry.dormant.nonzero().squeeze(-1).tolist() == [4, 5, 6, 7]
    # only the exploration options are left, each in every stage of its own region
    exploration_only = torch.zeros_like(registry.available)
    exploration_only[:, torch.arange(4), torch.arange(4)] = True
    assert torch.equal(registry.available, exploration_only)
    # ids, kinds and id tables stay
    for name in ("kind", "start_region", "target", "task_stage", "active", "count"):
        assert torch.equal(getattr(registry, name), getattr(reference, name)), name
    assert torch.equal(registry.navigation_ids, reference.navigation_ids)
    assert torch.equal(registry.task_ids, reference.task_ids)

    # 0 -> 1 seen again: the same id, in every stage of region 0
    registry.observe(region=tensor(0), next_region=tensor(1), stage=tensor(2), event=tensor(0))
    assert registry.num_options == 8 and registry.dormant.nonzero().squeeze(-1).tolist() == [
        5,
        6,
        7,
    ]
    assert registry.available[:, 0, 4].all() and not registry.available[:, 1:, 4].any()
    # (1, key) seen again in stage 2: back in its recorded stage 0 only
    registry.observe(region=tensor(1), next_region=tensor(1), stage=tensor(2), event=tensor(1))
    assert registry.available[:, 1, 6].tolist() == [True, False, False]
    # a new option gets the next id as usual; a dormant one still sleeps
    registry.observe(region=tensor(3), next_region=tensor(2), stage=tensor(0), event=tensor(0))
    assert int(registry.navigation_id(tensor(3), tensor(2))) == 8
    assert registry.dormant.nonzero().squeeze(-1).tolist() == [5, 7]
    # everything seen again: exactly the availability of a registry that never slept
    registry.register_navigation(tensor(1), tensor(2))
    registry.register_task(tensor(2), tensor(0), tensor(2))  # stage 0 now; recorded: 1
    reference.register_navigation(tensor(3), tensor(2))
    assert torch.equal(registry.available, reference.available)
    assert not registry._has_dormant and not registry.dormant.any()


def test_kept_navigation_options_stay_available_and_task_options_sleep():
    registry, reference = registry_with_options(), registry_with_options()
    assert registry.make_dormant((TASK,)).tolist() == [6, 7]
    assert registry.dormant.nonzero().squeeze(-1).tolist() == [6, 7]
    # navigation 0->1 and 1->2 are offered exactly where they were, in every stage
    assert torch.equal(registry.available[..., :6], reference.available[..., :6])
    assert not registry.available[..., 6:].any()
    # a task option wakes as with the default kinds: in its recorded stage only
    registry.observe(region=tensor(1), next_region=tensor(1), stage=tensor(2), event=tensor(1))
    assert registry.available[:, 1, 6].tolist() == [True, False, False]
    # the exploration options are never made dormant, even when named
    assert registry_with_options().make_dormant((EXPLORATION,)).numel() == 0
    # a second call that names no sleeping kind leaves the first call's sleepers known, so
    # observing one still wakes it
    assert registry.make_dormant((NAVIGATION,)).tolist() == [4, 5] and registry._has_dormant
    registry.make_dormant(())
    assert registry._has_dormant
    registry.observe(region=tensor(0), next_region=tensor(1), stage=tensor(0), event=tensor(0))
    assert registry.available[:, 0, 4].all()


def test_exploration_options_never_go_dormant():
    registry = OptionRegistry(num_regions=4, capacity=8)
    assert registry.make_dormant().numel() == 0 and not registry._has_dormant
    assert (registry.kind[registry.available.flatten(0, 1).any(0)] == EXPLORATION).all()


def test_dormant_options_round_trip_through_state_dict():
    registry = registry_with_options()
    registry.make_dormant()
    registry.register_navigation(tensor(0), tensor(1))
    loaded = OptionRegistry(num_regions=4, capacity=12)
    loaded.load_state_dict(registry.state_dict())
    assert torch.equal(loaded.dormant, registry.dormant) and loaded._has_dormant
    loaded.register_navigation(tensor(1), tensor(2))  # the loaded copy wakes them too
    assert loaded.available[:, 1, 5].all()
    # loaded through a module that holds it (the manager): recounted there as well
    manager = TabularManager(OptionRegistry(num_regions=4, capacity=12))
    manager.load_state_dict(TabularManager(registry).state_dict())
    assert manager.registry._has_dormant
    # and a state without dormant options clears the flag
    loaded.load_state_dict(registry_with_options().state_dict())
    assert not loaded._has_dormant and not loaded.dormant.any()


def manager_state(region: int, rows: int) -> TensorDict:
    zeros = torch.zeros(rows, dtype=torch.long)
    return TensorDict(
        {
            "stage": zeros,
            "region": torch.full((rows,), region),
            "is_init": torch.ones(rows, 1, dtype=torch.bool),
            "option_end": torch.zeros(rows, 1, dtype=torch.bool),
            "option": zeros,
            "option_start_region": zeros,
            "option_start_stage": zeros,
            "option_steps": zeros,
            "option_return": torch.zeros(rows),
        },
        batch_size=[rows],
    )


def test_the_manager_never_picks_a_dormant_option():
    registry = registry_with_options()
    manager = TabularManager(registry, epsilon_init=0.5, epsilon_min=0.5)
    manager.q_table[:, :, 4:8] = 10.0  # the dormant options look best
    registry.make_dormant()
    for exploration in (ExplorationType.RANDOM, ExplorationType.DETERMINISTIC):
        with set_exploration_type(exploration):
            for region in (0, 1):
                chosen = manager(manager_state(region, 500))["option"]
                assert (chosen == region).all()  # the exploration option, all that is left
    registry.observe(region=tensor(1), next_region=tensor(2), stage=tensor(0), event=tensor(0))
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        assert (manager(manager_state(1, 50))["option"] == 5).all()
    # the SMDP update bootstraps from available options only
    td_error = manager.update(
        stage=tensor(0),
        region=tensor(0),
        option=tensor(0),
        option_return=tensor(0.0),
        duration=tensor(1),
        next_stage=tensor(0),
        next_region=tensor(2),
        terminal=tensor(False),
    )
    assert td_error.tolist() == [0.0]  # region 2: only its exploration option, Q = 0


# ------------------------------------------------------------------------------- switches
def test_switches_that_cannot_be_honoured_are_refused_naming_the_key():
    needs_registry = ("keep_networks", "keep_optimizer", "keep_buffer", "keep_navigation")
    for key in needs_registry:
        others = {k: False for k in needs_registry if k != key} | {key: True}
        with pytest.raises(ValueError, match=rf"^transfer\.{key} needs transfer\.keep_registry"):
            TransferConfig(keep_registry=False, **others)
    nothing = dict.fromkeys(needs_registry, False)
    TransferConfig(keep_registry=False, keep_manager=True, **nothing)  # accepted
    config = TrainConfig()
    for kwargs, message in (
        ({"env": MiniGridEnvConfig()}, r"^env\.id has no tasks, so no transfer run"),
        (
            {"env": GymEnvConfig(id="two_rooms:TwoRooms-v0", compression="m:f")},
            r"^transfer\.env_ids must name one gymnasium id per task",
        ),
    ):
        with pytest.raises(ValueError, match=message):
            check_transfer(TrainConfig(**kwargs), 3)
    with pytest.raises(ValueError, match=r"^tasks must be >= 2"):
        check_transfer(config, 1)
    with pytest.raises(ValueError, match=r"^agent\.kind must be one that transfers"):
        TransferRunConfig(agent=FlatPPOConfig())
    with pytest.raises(ValueError, match=r"^transfer\.env_ids names the gymnasium ids"):
        check_transfer(config, 2, env_ids=["a", "b"])


def test_task_configs_share_one_capacity_sized_for_all_tasks():
    config = TrainConfig(env=KDTEnvConfig(size=8, task=2))
    configs = task_configs(config, 3)
    assert [c.env.task for c in configs] == [2, 3, 4]
    # 8 region ids, 3 events: one task's 5 * 8 + 3 * 3 = 49, and 9 task options per further task
    assert transfer_capacity(config, 3) == 49 + 2 * 9
    assert {c.manager.capacity for c in configs} == {67}
    assert [c.env.task for c in task_configs(config, 3, task_stride=0)] == [2, 2, 2]
    assert [c.env.task for c in task_configs(config, 3, task_stride=2)] == [2, 4, 6]
    fixed = TrainConfig(env=KDTEnvConfig(size=8))
    fixed.manager.capacity = 30
    assert transfer_capacity(fixed, 3) == 30


def tiny_config(**overrides) -> TrainConfig:
    settings = {
        "episodes": 8,
        "checkpoint_every": 0,
        "env": KDTEnvConfig(size=8, num_envs=4, max_steps=60),
        "replay": ReplayConfig(batch_size=32),
    }
    config = TrainConfig(**(settings | overrides))
    config.logger.progress = False
    return config


def learned(trainer: HRLTrainer) -> None:
    """Gives a learner that has not trained some state of each kind."""
    agent = trainer.updater.agent
    agent.registry.register_navigation(tensor(0, 1), tensor(1, 0))
    agent.manager.q_table.fill_(1.0)
    with torch.no_grad():
        for parameter in agent.workers.parameters():
            parameter.add_(1.0)


def test_keep_manager_without_registry_loads_no_registry(tmp_path: Path):
    configs = task_configs(tiny_config(), 2)
    before = HRLTrainer.from_config(configs[0], tmp_path / "a")
    learned(before)
    before.updater.episode_offset = 5
    after = HRLTrainer.from_config(configs[1], tmp_path / "b")
    fresh_weights = [p.clone() for p in after.updater.agent.workers.parameters()]
    switches = TransferConfig(
        keep_registry=False,
        keep_networks=False,
        keep_optimizer=False,
        keep_buffer=False,
        keep_navigation=False,
        keep_manager=True,
    )
    carry_over(before.updater, 12, after.updater, switches)
    agent = after.updater.agent
    assert (agent.manager.q_table == 1.0).all() and after.updater.episode_offset == 17
    # the manager's state holds a copy of the old registry: it was not loaded
    assert agent.registry.num_options == agent.registry.num_regions
    assert not agent.registry.dormant.any()
    assert all(torch.equal(a, b) for a, b in zip(fresh_weights, agent.workers.parameters()))
    # the offset drives epsilon and survives a checkpoint
    assert after.updater.state_dict()["episode_offset"] == 17


def test_carry_over_with_keep_navigation_offers_the_old_moves_at_once(tmp_path: Path):
    configs = task_configs(tiny_config(), 2)
    before = HRLTrainer.from_config(configs[0], tmp_path / "a")
    registry = before.updater.agent.registry
    registry.register_navigation(tensor(0, 1), tensor(1, 0))
    registry.register_task(tensor(1), tensor(0), tensor(1))
    for keep_navigation, dormant_kinds in ((False, {NAVIGATION, TASK}), (True, {TASK})):
        after = HRLTrainer.from_config(configs[1], tmp_path / f"b{keep_navigation}")
        switches = TransferConfig(keep_navigation=keep_navigation)
        carry_over(before.updater, 8, after.updater, switches)
        kept = after.updater.agent.registry
        dormant = kept.dormant.nonzero().squeeze(-1)
        assert {int(kind) for kind in kept.kind[dormant]} == {int(k) for k in dormant_kinds}
        navigation = kept.navigation_id(tensor(0, 1), tensor(1, 0))
        offered = kept.available[:, tensor(0, 1), navigation]
        assert bool(offered.all()) is keep_navigation  # in every stage of its start region


def test_a_manifest_from_before_keep_navigation_resumes_as_it_ran(tmp_path: Path):
    """A transfer directory started before the switch existed made every option dormant: its
    manifest, which lacks the switch, resumes under keep_navigation=false and no other."""
    switches = dataclasses.asdict(TransferConfig(keep_navigation=False))
    started = {"tasks": 2, "switches": switches, "config": {"seed": 0}}
    older = copy.deepcopy(started)
    del older["switches"]["keep_navigation"]
    (tmp_path / MANIFEST_JSON).write_text(json.dumps(older))
    open_transfer_directory(tmp_path, started, overwrite=False, resume=True).release()
    today = started | {"switches": dataclasses.asdict(TransferConfig())}  # the default: true
    with pytest.raises(RunDirectoryError, match=r": switches\.keep_navigation differs"):
        open_transfer_directory(tmp_path, today, overwrite=False, resume=True)


# ------------------------------------------------------------------------------- a tiny run
def offered_anywhere(registry: OptionRegistry) -> torch.Tensor:
    """Per option id: available in some (stage, region)."""
    return registry.available.flatten(0, 1).any(0)


def workers_weights(state: dict) -> dict:
    return {k: v.clone() for k, v in state.items() if ".registry." not in k}


@pytest.fixture(scope="module")
def tiny_transfer(tmp_path_factory) -> tuple[Path, dict, dict]:
    """One uninterrupted tiny transfer run (two tasks): its directory, its result and each
    run's state as it starts."""
    tmp_path, seen = tmp_path_factory.mktemp("tiny_transfer"), {}

    def on_start(task: int, variant: str, trainer: HRLTrainer) -> None:
        agent = trainer.updater.agent
        seen[task, variant] = {
            "weights": workers_weights(agent.workers.state_dict()),
            "q_table": agent.manager.q_table.clone(),
            "epsilon": agent.manager.epsilon,
            "dormant": agent.registry.dormant.nonzero().squeeze(-1).tolist(),
            "navigation_offered": int(
                (offered_anywhere(agent.registry) & (agent.registry.kind == NAVIGATION)).sum()
            ),
            "num_options": agent.registry.num_options,
            "buffer": len(trainer.updater.buffer),
            "optimizer": copy.deepcopy(trainer.updater.optimizer.state_dict()["state"]),
        }

    return tmp_path, run_transfer(tiny_config(), 2, tmp_path, on_start=on_start), seen


def test_a_tiny_transfer_run(tiny_transfer: tuple[Path, dict, dict]):
    tmp_path, result, seen = tiny_transfer
    assert list(seen) == [(0, "first"), (1, "transfer"), (1, "scratch")]
    saved = json.loads((tmp_path / TRANSFER_JSON).read_text())
    assert saved == json.loads(json.dumps(result))
    assert set(saved["tasks"]) == {"0", "1"}
    for runs in saved["tasks"].values():
        assert set(runs) == {"transfer", "scratch"}
        for figures in runs.values():
            assert list(figures) == list(TASK_FIGURES) and figures["episodes"] == 8
            assert (tmp_path / figures["run_dir"] / "summary.json").is_file()
    assert saved["tasks"]["0"]["transfer"] == saved["tasks"]["0"]["scratch"]  # one run
    assert saved["tasks"]["1"]["transfer"]["run_dir"] == "task1/transfer"
    assert saved["env_tasks"] == [0, 1] and saved["first_task"] == 0

    # task 1's transfer starts from task 0's end: its workers, optimiser, buffer and options
    first = load_checkpoint(tmp_path / "task0" / "checkpoint.pt")["learner"]
    start = seen[1, "transfer"]
    end_weights = workers_weights(first["workers"])
    assert start["weights"].keys() == end_weights.keys()
    assert all(torch.equal(start["weights"][k], end_weights[k]) for k in end_weights)
    assert not all(torch.equal(end_weights[k], seen[0, "first"]["weights"][k]) for k in end_weights)
    for index, moments in first["optimizer"]["state"].items():
        for name, value in moments.items():
            assert torch.equal(start["optimizer"][index][name], value), name
    kept = make_sil_buffer(capacity=10_000, batch_size=32, alpha=0.6, beta=0.1)
    kept.load_state_dict(first["buffer"])
    assert start["buffer"] == len(kept) > 0
    # the kept task options sleep; the navigation options are offered (keep_navigation)
    task_options = (first["registry"]["kind"] == TASK) & first["registry"]["active"]
    assert start["dormant"] == task_options.nonzero().squeeze(-1).tolist() and start["dormant"]
    navigation = (first["registry"]["kind"] == NAVIGATION) & first["registry"]["active"]
    assert navigation.any() and start["navigation_offered"] == int(navigation.sum())
    assert start["num_options"] == int(first["registry"]["count"])
    # ... and a fresh manager
    assert (start["q_table"] == 0).all() and first["manager"]["q_table"].abs().sum() > 0
    assert start["epsilon"] == seen[0, "first"]["epsilon"] == 0.995
    # scratch starts where task 0 started: fresh networks, no options, empty buffer
    scratch = seen[1, "scratch"]
    first_start = seen[0, "first"]["weights"]
    assert all(torch.equal(scratch["weights"][k], first_start[k]) for k in first_start)
    assert scratch["buffer"] == 0 and not scratch["dormant"] and not scratch["optimizer"]
    # the runs record the capacity they were built with, so a checkpoint rebuilds them
    capacity = saved["option_capacity"]
    for run in ("task0", "task1/transfer", "task1/scratch"):
        summary = json.loads((tmp_path / run / "summary.json").read_text())
        assert summary["config"]["manager"]["capacity"] == capacity
        assert summary["config"]["env"]["task"] == int(run[4])


def test_a_tiny_transfer_run_on_four_rooms(tmp_path: Path):
    """Two FourRooms tasks: the goal moves, the walls (so the compression) stay. About 8 s on
    2 loaded cores (three runs of 4 episodes): the one end-to-end check of MiniGrid transfer."""
    env = MiniGridEnvConfig(id="MiniGrid-FourRooms-v0", num_envs=4, max_steps=40)
    result = run_transfer(tiny_config(env=env, episodes=4), 2, tmp_path)
    saved = json.loads((tmp_path / TRANSFER_JSON).read_text())
    assert saved == json.loads(json.dumps(result))
    assert saved["env_tasks"] == [0, 1] and saved["most_task_reward"] == 1
    for runs in saved["tasks"].values():
        for figures in runs.values():
            assert list(figures) == list(TASK_FIGURES) and figures["episodes"] == 4
    for run in ("task0", "task1/transfer", "task1/scratch"):
        summary = json.loads((tmp_path / run / "summary.json").read_text())
        assert summary["config"]["env"]["task"] == int(run[4])
    # the kept registry's options are task 0's, dormant: the regions are the same
    first = load_checkpoint(tmp_path / "task0" / "checkpoint.pt")["learner"]["registry"]
    kept = load_checkpoint(tmp_path / "task1" / "transfer" / "checkpoint.pt")["learner"]
    trained = first["active"] & (first["kind"] != EXPLORATION)
    assert trained.any() and kept["registry"]["active"][trained].all()


#: The gymnasium ids of the package's own grid that share one observation (8 x 8)
GYM_IDS = ["torchrl_hrl/KeyDoorTreasure-8x8-v0", "torchrl_hrl/KeyDoorTreasure-v0"]


def test_a_tiny_transfer_run_over_gymnasium_ids(tmp_path: Path):
    """A gymnasium family names its tasks by id (``transfer.env_ids``): two of the package's
    own ids, three runs of 4 episodes on two grids."""
    env = GymEnvConfig(reward="native", num_envs=2, max_steps=40)
    switches = TransferConfig(env_ids=GYM_IDS)
    result = run_transfer(tiny_config(env=env, episodes=4), 2, tmp_path, switches)
    saved = json.loads((tmp_path / TRANSFER_JSON).read_text())
    assert saved == json.loads(json.dumps(result))
    assert saved["env_tasks"] == GYM_IDS and saved["first_task"] == GYM_IDS[0]
    for position, run in enumerate(("task0", "task1/transfer", "task1/scratch")):
        summary = json.loads((tmp_path / run / "summary.json").read_text())
        assert summary["config"]["env"]["id"] == GYM_IDS[min(position, 1)]
        assert summary["episodes"] == 4
    with pytest.raises(ValueError, match=r"^transfer\.env_ids must name one gymnasium id"):
        run_transfer(tiny_config(env=env), 3, tmp_path / "other", switches)


# ------------------------------------------------------------------------------- figures
def test_figures_of_a_run_golden_values():
    """150 episodes, 10 env steps each; episodes 1-30 end with the door open (reward 2),
    31-150 solved (reward 3). The trailing-100 window ending at episode 100 holds 30 * 2 + 70 * 3
    = 270 = 90% of 300; the first all-solved window ends at episode 130."""
    log = EpisodeLog(limit=None)
    log.rows = [
        {
            "episode": i,
            "task_reward": 2 if i <= 30 else 3,
            "steps": 10,
            "optimal_steps": 5,
            "solved": int(i > 30),
            "wall_s": 0.0,
            "env_steps": 10 * i,
        }
        for i in range(1, 151)
    ]
    summary = summarise(log, env_steps=1500, wall_s=1.0) | {"options": 9}
    figures = run_figures(log, summary, "r", most_reward=3)
    assert figures["episodes_to_solve"] == 130 and figures["env_steps_to_solve"] == 1300
    assert figures["episodes_to_reward90"] == 100 and figures["env_steps_to_reward90"] == 1000
    assert figures["final100_solve_rate"] == 1.0 and figures["final100_steps_ratio"] == 2.0
    # 100 episodes of 5 optimal steps: no run of them gets there in fewer than 500 env steps
    assert figures["env_steps_floor"] == 500
    short = EpisodeLog(limit=None)
    short.rows = log.rows[:99]
    short_summary = summarise(short, env_steps=990, wall_s=1.0) | {"options": 9}
    figures = run_figures(short, short_summary, "r", most_reward=3)
    assert figures["episodes_to_solve"] is None and figures["env_steps_to_reward90"] is None
    assert figures["env_steps_floor"] is None


def test_the_reward90_figure_waits_for_90_percent_of_the_most_task_reward():
    """A goal-only task (FourRooms: most task reward 1): 150 episodes, episodes 1-10 and every
    tenth after fail (reward 0), the rest solved. The trailing-100 window ending at episode 100
    holds 10 + 9 failures: a mean of 0.81 < 0.9. The first with at most 10 failures ends at
    episode 109 (episodes 10-109: episode 10 and 20, 30, ..., 100); with the most taken as 3
    (Key-Door-Treasure's) it would never be reached."""
    log = EpisodeLog(limit=None)
    log.rows = [
        {
            "episode": i,
            "task_reward": int(i > 10 and i % 10 != 0),
            "steps": 10,
            "optimal_steps": 5,
            "solved": int(i > 10 and i % 10 != 0),
            "wall_s": 0.0,
            "env_steps": 10 * i,
        }
        for i in range(1, 151)
    ]
    summary = summarise(log, env_steps=1500, wall_s=1.0) | {"options": 9}
    figures = run_figures(log, summary, "r", most_reward=1)
    assert figures["episodes_to_reward90"] == 109 and figures["env_steps_to_reward90"] == 1090
    assert run_figures(log, summary, "r", most_reward=3)["episodes_to_reward90"] is None


# ------------------------------------------------------------------------------- directory
def test_an_occupied_transfer_directory_is_refused_unless_overwritten(tmp_path: Path):
    (tmp_path / "task0").mkdir()
    with pytest.raises(RunDirectoryError, match="holds task0 but no transfer_run.json, so they"):
        open_transfer_directory(tmp_path, {}, overwrite=True, resume=False)
    assert (tmp_path / "task0").is_dir()  # not a transfer run's: kept
    (tmp_path / MANIFEST_JSON).write_text("{}")
    with pytest.raises(RunDirectoryError, match="holds an unfinished transfer run; resume="):
        open_transfer_directory(tmp_path, {}, overwrite=False, resume=False)
    (tmp_path / TRANSFER_JSON).write_text("{}")
    lock = open_transfer_directory(tmp_path, {"tasks": 2}, overwrite=True, resume=False)
    assert not (tmp_path / "task0").exists() and not (tmp_path / TRANSFER_JSON).exists()
    assert json.loads((tmp_path / MANIFEST_JSON).read_text()) == {"tasks": 2}
    with pytest.raises(RunDirectoryError, match="in use by pid"):
        open_transfer_directory(tmp_path, {}, overwrite=True, resume=False)
    lock.release()


def test_overwrite_and_resume_of_a_transfer_run_touch_only_its_runs_files(tmp_path: Path):
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "mine.txt").write_text("the user's")
    run_dir = tmp_path / "transfer"
    for sub_dir in ("task0", "task1/scratch"):
        (run_dir / sub_dir / "logs").mkdir(parents=True)
        (run_dir / sub_dir / "episodes.csv").write_text("episode\n")
    (run_dir / "task1" / "notes.txt").write_text("mine")
    (run_dir / MANIFEST_JSON).write_text("{}")
    (run_dir / "task1" / "transfer").symlink_to(outside)
    for resume in (True, False):
        with pytest.raises(RunDirectoryError, match="task1/transfer: is a symlink"):
            open_transfer_directory(run_dir, {}, overwrite=True, resume=resume)
    assert (outside / "mine.txt").read_text() == "the user's"
    (run_dir / "task1" / "transfer").unlink()
    open_transfer_directory(run_dir, {}, overwrite=True, resume=False).release()
    assert sorted(p.relative_to(run_dir).as_posix() for p in run_dir.rglob("*")) == [
        "task1",
        "task1/notes.txt",
        MANIFEST_JSON,
    ]


def test_a_mistyped_transfer_resume_path_is_refused_and_not_created(tmp_path: Path):
    missing = tmp_path / "no" / "such"
    with pytest.raises(RunDirectoryError, match="no such transfer run directory to resume$"):
        open_transfer_directory(missing, {}, overwrite=False, resume=True)
    assert list(tmp_path.iterdir()) == []


def test_a_resume_needs_an_unfinished_run_started_with_the_same_settings(tmp_path: Path):
    def resume(started_with: dict) -> None:
        open_transfer_directory(tmp_path, started_with, overwrite=False, resume=True).release()

    with pytest.raises(RunDirectoryError, match=f"no {MANIFEST_JSON} to resume from$"):
        resume({})
    started = {"tasks": 3, "config": {"env": {"size": 8}, "seed": 0}}
    (tmp_path / MANIFEST_JSON).write_text(json.dumps(started))
    resume(started)
    with pytest.raises(RunDirectoryError, match=r": env\.size differs from the stopped"):
        resume({"tasks": 3, "config": {"env": {"size": 16}, "seed": 0}})
    with pytest.raises(RunDirectoryError, match=r": tasks differs"):
        resume({**started, "tasks": 4})
    (tmp_path / TRANSFER_JSON).write_text("{}")
    with pytest.raises(RunDirectoryError, match="holds a finished transfer run; nothing to resume"):
        resume(started)


def test_a_stopped_transfer_run_resumes_to_the_uninterrupted_result(
    tmp_path: Path, tiny_transfer: tuple[Path, dict, dict]
):
    """Stopped in the middle of task 1's transfer run, the resumed sequence writes what the
    uninterrupted one does: task 0 continues from its end, task 1's transfer run from its
    checkpoint, task 1's scratch run starts."""
    config, (whole_dir, whole, _) = tiny_config(), tiny_transfer

    def stop_in_transfer(position: int, variant: str, trainer: HRLTrainer) -> None:
        if (position, variant) != (1, "transfer"):
            return
        collect, batches = trainer.collect_batch, []

        def collect_then_stop(parts):
            batches.append(1)
            if len(batches) == 2:
                trainer.stop_signal = signal.SIGINT
            return collect(parts)

        trainer.collect_batch = collect_then_stop

    stopped = tmp_path / "stopped"
    with pytest.raises(TrainingInterrupted):
        run_transfer(config, 2, stopped, on_start=stop_in_transfer)
    assert (stopped / "task1" / "transfer" / "checkpoint.pt").is_file()
    assert not (stopped / "task1" / "scratch").exists() and not (stopped / TRANSFER_JSON).exists()
    with pytest.raises(RunDirectoryError, match="seed differs"):
        run_transfer(dataclasses.replace(config, seed=1, resume=str(stopped)), 2, tmp_path / "x")
    resumed = run_transfer(dataclasses.replace(config, resume=str(stopped)), 2, tmp_path / "x")
    assert not (tmp_path / "x").exists()  # the resumed directory is the one written

    def without_wall_time(result: dict) -> dict:
        return {
            position: {variant: figures | {"wall_s": None} for variant, figures in runs.items()}
            for position, runs in result["tasks"].items()
        }

    assert without_wall_time(resumed) == without_wall_time(whole)
    for run in ("task0", "task1/transfer", "task1/scratch"):
        logs = [
            [line.split(",") for line in (path / run / "episodes.csv").read_text().splitlines()]
            for path in (whole_dir, stopped)
        ]
        header = logs[0][0]
        assert header[5] == "wall_s"
        assert [row[:5] + row[6:] for row in logs[0]] == [row[:5] + row[6:] for row in logs[1]]


def transfer_command_line(*overrides: str) -> str | None:
    return check_command_line(list(overrides), config_name="transfer", root=TransferRunConfig)


def test_the_recipe_command_line():
    assert transfer_command_line("env=kdt16", "tasks=3", "seed=2", "worker=multihead") is None
    assert transfer_command_line("env.task=0", "env.keep_door=true", "tasks=4") is None
    assert transfer_command_line("transfer.keep_manager=true") is None
    assert "collector.workers is read only by" in transfer_command_line("collector.workers=4")
    assert "env.id has no tasks" in transfer_command_line("env=minigrid")
    assert transfer_command_line("env=minigrid", "env.id=MiniGrid-FourRooms-v0") is None
    assert "transfer.keep_networks needs transfer.keep_registry=true" in transfer_command_line(
        "transfer.keep_registry=false"
    )
    assert "transfer.keep_bufer is not a config key" in transfer_command_line(
        "transfer.keep_bufer=false"
    )
    assert "tasks must be >= 2" in transfer_command_line("tasks=1")
    assert transfer_command_line("tasks=2", "task_stride=0") is None
    assert "task_stride must be >= 0" in transfer_command_line("task_stride=-1")


def test_the_recipe_refuses_a_directory_holding_a_transfer_run(tmp_path: Path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / TRANSFER_JSON).write_text("{}\n")
    result = subprocess.run(
        [sys.executable, str(ROOT / "recipes" / "transfer.py"), f"hydra.run.dir={run_dir}"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
        cwd=tmp_path,
    )
    lines = [line for line in result.stderr.splitlines() if "[torchrl][INFO]" not in line]
    assert result.returncode == 2, result.stderr[-2000:]
    assert len(lines) == 1 and lines[0].startswith("run directory error: ")
    assert "holds a finished transfer run; overwrite=true replaces it" in lines[0]
    assert sorted(p.name for p in run_dir.iterdir()) == [TRANSFER_JSON]
