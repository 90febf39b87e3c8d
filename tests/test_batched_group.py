"""Batched seed groups (torchrl_hrl/runs/, torchrl_hrl/experiment/batched_group.py): each part
that would couple the runs does per run what the run alone would do (Adam and clipping, loss
means, replay, regions, epsilon); a group trains every run to its own files; one seed is the
run alone; a group killed with SIGKILL resumes to the uninterrupted group's episodes."""

from __future__ import annotations

import csv
import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import forked_recipes
import pytest
import torch
from tensordict import TensorDict
from tiny_runs import tiny_config
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_hrl.compression import RegionCompression
from torchrl_hrl.experiment import KDTEnvConfig, ReplayConfig, RunDirectoryError, Trainer
from torchrl_hrl.experiment.agents.flat import FlatPPOConfig
from torchrl_hrl.experiment.batched_group import make_batched_trainer
from torchrl_hrl.experiment.build import make_agent, make_env
from torchrl_hrl.experiment.checkpoint import CheckpointError
from torchrl_hrl.experiment.evaluation import evaluate, load_agent
from torchrl_hrl.experiment.seed_group import GROUP_JSON, run_group
from torchrl_hrl.options import (
    OptionDiscovery,
    OptionKind,
    OptionRegistry,
    TabularManager,
    option_state_primer,
)
from torchrl_hrl.runs import RunAdam, RunCompression, RunLayout, RunReplayBuffer
from torchrl_hrl.runs.run_agent import copy_run_agent
from torchrl_hrl.runs.updater import option_row_runs

ROOT = Path(__file__).resolve().parent.parent
TRAIN = str(ROOT / "recipes" / "train.py")


def episode_rows(run_dir: Path) -> list[dict]:
    with open(run_dir / "episodes.csv", newline="") as handle:
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(handle)]


def step_both(adam, references, stacked, alone, owner, grad, stepping: list[bool]) -> None:
    """One ``RunAdam`` step of ``stacked`` and one ``Adam`` step (clipped to norm 1) of each
    stepping run's rows alone, from the same gradient."""
    stacked.grad = grad.clone()
    adam.step(torch.tensor(stepping), max_norm=1.0)
    for run, parameter in alone.items():
        if stepping[run]:
            parameter.grad = grad[owner == run].clone()
            torch.nn.utils.clip_grad_norm_([parameter], 1.0)
            references[run].step()


def test_run_adam_steps_and_clips_each_run_as_adam_over_its_rows_alone():
    torch.manual_seed(0)
    start = torch.randn(4, 3, 2)
    owner = torch.tensor([1, 0, -1, 1])  # row 2 is owned by no run (an unregistered option)
    stacked = torch.nn.Parameter(start.clone())
    adam = RunAdam([stacked], lambda p: owner, runs=2, lr=0.1, eps=1e-3)
    alone = {run: torch.nn.Parameter(start[owner == run].clone()) for run in (0, 1)}
    references = {run: torch.optim.Adam([p], lr=0.1, eps=1e-3) for run, p in alone.items()}
    # run 1 sits out the first step: its count and moments must not move
    for stepping in ([True, False], [True, True], [False, True], [True, True]):
        step_both(adam, references, stacked, alone, owner, torch.randn(4, 3, 2) * 3, stepping)
    for run, parameter in alone.items():
        torch.testing.assert_close(stacked.data[owner == run], parameter.data)
    torch.testing.assert_close(stacked.data[2], start[2])  # never owned: never moved


def test_run_adam_steps_runs_with_equal_counts_through_one_view_as_each_alone():
    torch.manual_seed(3)
    start = torch.randn(5, 4)
    owner = torch.tensor([0, 1, 0, 1, -1])  # the runs' rows interleave, as options registered
    stacked = torch.nn.Parameter(start.clone())
    adam = RunAdam([stacked], lambda p: owner, runs=2, lr=0.1)
    alone = {run: torch.nn.Parameter(start[owner == run].clone()) for run in (0, 1)}
    references = {run: torch.optim.Adam([p], lr=0.1) for run, p in alone.items()}
    views_per_step = []
    # equal counts: rows 0-3 as one view; run 1 sits out: run 0's rows apart; then the counts
    # differ (3 against 2): a view per row
    for stepping in ([True, True], [True, True], [True, False], [True, True]):
        step_both(adam, references, stacked, alone, owner, torch.randn(5, 4) * 3, stepping)
        views_per_step.append(len(adam._row_views[stacked]._selection[-1][0]))
        for run, parameter in alone.items():
            torch.testing.assert_close(stacked.data[owner == run], parameter.data)
    assert views_per_step == [1, 1, 2, 4]
    torch.testing.assert_close(stacked.data[4], start[4])  # never owned: never moved


def test_run_adam_reads_owners_afresh_whatever_tensor_row_runs_returns():
    """Owners as the same tensor until they change, as a new tensor at every call (more of them
    than RunAdam keeps), or changed in place: every way steps the rows alike."""
    torch.manual_seed(2)
    start, grads = torch.randn(3, 2), torch.randn(80, 3, 2) * 3
    before, after = [0, 1, 1], [1, 1, 0]  # at step 40 rows 0 and 2 swap runs

    def trained(way: str) -> torch.Tensor:
        owner, step = torch.tensor(before), [0]

        def row_runs(parameter):
            if way == "fresh":
                return torch.tensor(before if step[0] < 40 else after)
            return owner

        stacks = [torch.nn.Parameter(start.clone()) for _ in range(2)]
        adam = RunAdam(stacks, row_runs, runs=2, lr=0.1)
        for step[0], grad in enumerate(grads):
            if step[0] == 40 and way == "same":
                owner = torch.tensor(after)
            if step[0] == 40 and way == "in place":
                owner.copy_(torch.tensor(after))
            for stack in stacks:
                stack.grad = grad.clone()
            adam.step(torch.tensor([step[0] % 3 != 0, True]), max_norm=1.0)
        return stacks[0].detach()

    same = trained("same")
    for way in ("fresh", "in place"):
        torch.testing.assert_close(trained(way), same, rtol=0, atol=0)


def test_run_adam_follows_each_runs_adam_as_rows_are_registered_and_the_stacks_grow():
    torch.manual_seed(1)
    owner = torch.tensor([0, 0, 1, -1])  # rows 0-1: one span of run 0
    stacked = torch.nn.Parameter(torch.randn(4, 2))
    adam = RunAdam([stacked], lambda p: owner, runs=2, lr=0.1)
    alone = {run: torch.nn.Parameter(stacked.data[owner == run].clone()) for run in (0, 1)}
    references = {run: torch.optim.Adam([p], lr=0.1) for run, p in alone.items()}

    def step(stepping: list[bool]) -> None:
        grad = torch.randn_like(stacked) * 3
        grad[owner < 0] = 0.0  # an unregistered option's layer is in no loss
        step_both(adam, references, stacked, alone, owner, grad, stepping)

    def register_for_run_1(row: int) -> None:
        """Run 1's reference gains the row, with zero moments, as its own Adam's would."""
        owner[row] = 1
        alone[1].data = torch.cat([alone[1].data, stacked.data[row : row + 1]])
        moments = references[1].state[alone[1]]
        for name in ("exp_avg", "exp_avg_sq"):
            moments[name] = torch.cat([moments[name], torch.zeros(1, 2)])

    for stepping in ([True, True], [False, True], [True, True]):
        step(stepping)
    register_for_run_1(3)  # in the storage held: run 1's rows 2-3 become one span
    for stepping in ([True, True], [True, False]):
        step(stepping)
    # the stacks grow by two layers (new storage, moments fitted with zero rows, as
    # OptionWorkers.fit_optimizer_state does), and row 4 is registered for run 1 too
    new_rows = torch.randn(2, 2)
    stacked.data = torch.cat([stacked.data, new_rows])
    state = adam.state[stacked]
    for name in ("exp_avg", "exp_avg_sq"):
        state[name] = torch.cat([state[name], torch.zeros(2, 2)])
    owner = torch.cat([owner, torch.tensor([-1, -1])])
    register_for_run_1(4)
    for stepping in ([True, True], [True, False], [True, True]):
        step(stepping)
    for run, parameter in alone.items():
        torch.testing.assert_close(stacked.data[owner == run], parameter.data)
    torch.testing.assert_close(stacked.data[5], new_rows[1])  # never registered: never moved


def test_run_adam_reports_each_runs_gradient_norm():
    weight = torch.nn.Parameter(torch.zeros(3, 2))
    adam = RunAdam([weight], lambda p: torch.tensor([0, 1, 0]), runs=2)
    weight.grad = torch.tensor([[3.0, 0.0], [1.0, 1.0], [0.0, 4.0]])
    torch.testing.assert_close(adam.run_grad_norms(), torch.tensor([5.0, 2.0**0.5]))


def test_run_means_are_each_runs_own_mean_and_weighted_mean():
    layout = RunLayout(runs=3, grids_per_run=1, regions_per_run=1)
    values, run = torch.tensor([1.0, 2.0, 6.0, 4.0]), torch.tensor([0, 0, 1, 0])
    torch.testing.assert_close(layout.run_means(values, run), torch.tensor([7 / 3, 6.0, 0.0]))
    weights = torch.tensor([1.0, 3.0, 2.0, 0.0])
    # torchrl's reduction="none" multiplies the weights in: sum(w x) / sum(w) per run
    weighted = layout.run_means(values * weights, run, weights)
    torch.testing.assert_close(weighted, torch.tensor([(1 + 6) / 4, 6.0, 0.0]))


def test_run_replay_draws_each_run_from_its_own_slots_with_its_own_weights():
    torch.manual_seed(0)
    buffer = RunReplayBuffer(runs=3, capacity=4, batch_size=200, alpha=1.0, beta=0.5)
    data = TensorDict({"x": torch.arange(6)}, [6])
    buffer.extend(data, run=torch.tensor([0, 2, 0, 2, 2, 2]))  # run 2 overflows: oldest out
    assert buffer.run_sizes().tolist() == [2, 0, 4]
    # run 0: items 0 and 2 with priorities 1 and 3; run 2's four at priority 1
    buffer.update_priority(torch.tensor([1]), torch.tensor([3.0]))
    sample = buffer.sample()
    run = buffer.run_of(sample["index"])
    assert run.tolist() == [0] * 200 + [2] * 200
    assert set(sample["x"][run == 0].tolist()) == {0, 2}
    assert set(sample["x"][run == 2].tolist()) == {3, 4, 5, 1}  # item 1 was overwritten by 5
    share_of_2 = (sample["x"][run == 0] == 2).float().mean()
    assert 0.65 < float(share_of_2) < 0.85  # 3 / 4
    weight = sample["priority_weight"][run == 0][sample["x"][run == 0] == 2][0]
    assert float(weight) == pytest.approx(3.0**-0.5, rel=1e-5)  # (w / min w) ** -beta
    # a new item enters with its run's largest priority so far
    buffer.extend(TensorDict({"x": torch.tensor([9])}, [1]), run=torch.tensor([0]))
    assert float(buffer._weights[0, 2]) == pytest.approx(3.0, rel=1e-5)
    restored = RunReplayBuffer(runs=3, capacity=4, batch_size=200, alpha=1.0, beta=0.5)
    restored.load_state_dict(buffer.state_dict())
    torch.manual_seed(1)
    first = buffer.sample()
    torch.manual_seed(1)
    assert (restored.sample() == first).all()


def test_run_replay_samples_are_the_stored_rows_with_each_full_runs_weights():
    torch.manual_seed(0)
    buffer = RunReplayBuffer(runs=2, capacity=3, batch_size=50, alpha=1.0, beta=0.5)
    data = TensorDict({"x": torch.arange(6), "next": {"y": torch.arange(6) * 10.0}}, [6])
    buffer.extend(data, run=torch.tensor([0, 0, 0, 1, 1, 1]))  # both runs full
    buffer.update_priority(torch.tensor([0, 4]), torch.tensor([4.0, 2.0]))
    sample = buffer.sample()
    slot = sample["index"]
    assert sample["x"].tolist() == slot.tolist()  # slot i holds item i
    assert sample["next", "y"].tolist() == (slot * 10.0).tolist()
    weights = torch.tensor([4.0, 1.0, 1.0, 1.0, 2.0, 1.0])  # (priority + eps) ** alpha
    expected = (weights[slot] / 1.0) ** -0.5  # each run's smallest weight is 1
    torch.testing.assert_close(sample["priority_weight"], expected)
    only_run_1 = buffer.sample(torch.tensor([False, True]), keys=["x"])
    assert set(only_run_1.keys()) == {"x", "index", "priority_weight"}
    assert buffer.run_of(only_run_1["index"]).tolist() == [1] * 50
    nested = buffer.sample(keys=["next"])  # a nested tensordict's name: all of its entries
    assert nested["next", "y"].tolist() == (nested["index"] * 10.0).tolist()


def test_run_compression_numbers_each_runs_regions_apart():
    layout = RunLayout(runs=2, grids_per_run=2, regions_per_run=4)
    compression = RunCompression(RegionCompression(size=8, region_size=4), layout)
    position = torch.tensor([[1, 1], [5, 5], [1, 1], [5, 5]])
    region, cell = compression.compress(position)
    assert region.tolist() == [0, 3, 4, 7]
    assert compression.num_regions == 8 and compression.cells_per_region == 16
    with pytest.raises(ValueError, match="first batch dim"):
        compression.compress(position[:3])


def test_a_managers_epsilon_follows_each_runs_own_episodes():
    registry = OptionRegistry(num_regions=4, capacity=16)
    manager = TabularManager(registry, epsilon_init=1.0, epsilon_decay=0.5, runs=2)
    manager.set_episodes(torch.tensor([0, 2]))
    assert manager.run_epsilon().tolist() == [1.0, 0.25]
    assert manager.epsilon == pytest.approx(0.625)
    with pytest.raises(ValueError, match="runs must be >= 1 and divide"):
        TabularManager(registry, runs=3)


def manager_states(stage: torch.Tensor, region: torch.Tensor) -> TensorDict:
    """Rows that each need an option, in the tensordict a manager reads."""
    flags = {"is_init": True, "option_end": False}
    states = option_state_primer(stage.shape).primers.zero()  # the option state, at reset
    states.update({key: torch.full((*stage.shape, 1), on) for key, on in flags.items()})
    return states.update({"stage": stage, "region": region})


def test_a_managers_choices_and_targets_over_its_rows_runs_options_are_those_over_all():
    """With ``runs > 1`` a row chooses among its own run's options (the others are never
    available in its regions): the greedy choice, the random choice's odds and the TD targets
    are those of a manager over every option id of the same tables."""
    torch.manual_seed(0)
    runs, per_run, stages = 3, 4, 3
    registry = OptionRegistry(num_regions=runs * per_run, capacity=120)
    # the runs' options registered interleaved; run 0 has the fewest, so its rows are padded
    start = torch.cat([torch.randint(0, per_run, (10,)), torch.randint(per_run, 12, (70,))])
    start = start[torch.randperm(80)]
    registry.observe(
        region=start,
        next_region=start // per_run * per_run + torch.randint(0, per_run, (80,)),
        stage=torch.randint(0, stages, (80,)),
        event=torch.randint(0, 4, (80,)),
    )
    batched = TabularManager(registry, runs=runs, epsilon_init=1.0)
    whole = TabularManager(registry, epsilon_init=1.0)  # one run: every id a column
    values = torch.rand(batched.q_table.shape)  # distinct: no tie to break at random
    batched.q_table.copy_(values)
    whole.q_table.copy_(values)
    states = stages * runs * per_run
    stage = torch.arange(stages).repeat_interleave(runs * per_run).repeat(600)
    region = torch.arange(runs * per_run).repeat(stages).repeat(600)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        greedy = batched(manager_states(stage, region))["option"]
        assert torch.equal(greedy, whole(manager_states(stage, region))["option"])
    drawn = batched(manager_states(stage, region))["option"]  # epsilon 1: every row at random
    for state in range(states):
        available = registry.available[stage[state], region[state]].nonzero().squeeze(-1)
        ids, times = drawn[state::states].unique(return_counts=True)
        assert ids.tolist() == available.tolist()  # each available option, and no other
        expected = 600 / available.numel()  # uniform: within 0.6x-1.4x of its share
        assert times.min() > 0.6 * expected and times.max() < 1.4 * expected
    completed = {
        "stage": stage[:states],
        "region": region[:states],
        "option": greedy[:states],
        "option_return": torch.rand(states),
        "duration": torch.randint(1, 5, (states,)),
        "next_stage": torch.randint(0, stages, (states,)),
        "next_region": region[:states] // per_run * per_run + torch.randint(0, per_run, (states,)),
        "terminal": torch.rand(states) < 0.2,
    }
    assert torch.equal(batched.update(**completed), whole.update(**completed))
    assert torch.equal(batched.q_table, whole.q_table)


def batched_config(**overrides):
    return tiny_config(env=KDTEnvConfig(size=8, num_envs=4, max_steps=40), **overrides)


@pytest.fixture(scope="module")
def group(tmp_path_factory) -> Path:
    directory = tmp_path_factory.mktemp("batched") / "group"
    run_group(batched_config(), [1, 3], directory, batched=True)
    return directory


def test_a_batched_group_files_every_run_with_its_own_episodes(group: Path):
    result = json.loads((group / GROUP_JSON).read_text())
    assert result["seeds"] == [1, 3]
    for seed in (1, 3):
        rows = episode_rows(group / f"seed{seed}")
        assert [int(row["episode"]) for row in rows] == list(range(1, 17))
        summary = json.loads((group / f"seed{seed}" / "summary.json").read_text())
        assert summary["episodes"] == 16 and summary["config"]["seed"] == seed
        assert summary["seed_group"]["batched"] is True
        assert result["runs"][f"seed{seed}"]["final100_reward"] == summary["final100_reward"]
        assert 0 < summary["options"] and summary["policy_params"] > 0
    assert episode_rows(group / "seed1") != episode_rows(group / "seed3")
    manifest = json.loads((group / "group_run.json").read_text())
    assert manifest["batched"] is True
    assert (group / "checkpoint.pt").is_file()


def test_plot_counts_a_batched_groups_wall_time_once(group: Path, tmp_path: Path, run_recipe):
    finished = run_recipe("plot.py", group, "--out", tmp_path)
    assert finished.returncode == 0, finished.stderr
    wall = json.loads((group / "seed1" / "summary.json").read_text())["seed_group"]["group_wall_s"]
    line = "wall time of the 2 runs read, summed, 1 batched groups counted once each"
    assert f"{line}: {wall:.1f} s" in (tmp_path / "results.md").read_text()


def test_a_batched_group_of_one_seed_is_the_run_alone(tmp_path: Path):
    config = batched_config()
    Trainer.from_config(config.__class__(**{**vars(config), "seed": 3}), tmp_path / "alone").train()
    run_group(config, [3], tmp_path / "one", batched=True)
    assert episode_rows(tmp_path / "one" / "seed3") == episode_rows(tmp_path / "alone")


@pytest.mark.parametrize("architecture", ["separate", "multihead"])
def test_a_runs_agent_taken_out_of_the_group_is_the_groups_agent_on_that_runs_rows(
    tmp_path: Path, architecture: str
):
    """``copy_run_agent`` renumbers a run's options as alone (exploration ids first, then its
    discovered ones in order): the same options and Q-values under the new ids, and the same
    worker outputs for every option on every cell."""
    config = batched_config(episodes=30)
    config.worker.architecture = architecture
    trainer = make_batched_trainer(config, [1, 3], tmp_path / "group", resume=False)
    trainer.train()
    group, layout = trainer.updater.agent, trainer.updater.layout
    registry = group.registry
    ids = torch.arange(registry.num_options)
    for run, run_config in enumerate(trainer.run_configs):
        old = ids[layout.run_of_region(registry.start_region[ids]) == run]
        alone = make_agent(run_config)
        copy_run_agent(group, layout, run, alone)
        regions = slice(run * layout.regions_per_run, (run + 1) * layout.regions_per_run)
        assert alone.registry.num_options == old.numel() > layout.regions_per_run
        assert torch.equal(alone.registry.kind[: old.numel()], registry.kind[old])
        assert torch.equal(
            alone.registry.available[..., : old.numel()], registry.available[:, regions][..., old]
        )
        for option in range(old.numel()):  # each id found again where the run alone looks it up
            start, end = alone.registry.start_region[option], alone.registry.target[option]
            kind = OptionKind(int(alone.registry.kind[option]))
            if kind is OptionKind.NAVIGATION:
                assert int(alone.registry.navigation_id(start, end)) == option
            elif kind is OptionKind.TASK:
                assert int(alone.registry.task_id(start, end)) == option
            else:
                assert int(start) == option
        assert torch.equal(
            alone.manager.q_table[..., : old.numel()], group.manager.q_table[:, regions][..., old]
        )
        td = make_env(run_config, num_envs=old.numel()).reset()
        td.set("is_init", torch.zeros_like(td["is_init"]))  # each grid runs the option it holds
        td.set("option", torch.arange(old.numel()))
        in_group = td.clone()
        in_group.set("option", old)
        in_group.set("region", td["region"] + regions.start)
        with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
            acted, acted_in_group = alone.policy(td), group.policy(in_group)
        assert torch.equal(acted["logits"], acted_in_group["logits"])
        assert torch.equal(acted["action"], acted_in_group["action"])


def test_a_run_that_has_its_episodes_stays_as_it_was_filed(tmp_path: Path):
    """After its last batch a run's rows are neither discovered from, nor fed to the manager,
    nor relabelled, nor trained: the group's agent on that run's rows at the end of the group
    is the one filed in its directory when it finished (its registry, manager and workers)."""
    config = tiny_config(env=KDTEnvConfig(size=8, num_envs=4, max_steps=120))
    trainer = make_batched_trainer(config, [0, 1], tmp_path, resume=False)
    learn, calls = trainer.updater.learn, []  # per learning batch: (runs full, runs learning)

    def recorded_learn(batch, **kwargs):
        figures = learn(batch, **kwargs)  # then learning holds the runs that learnt from it
        calls.append((trainer.episodes.runs_full.tolist(), trainer.updater.learning.tolist()))
        return figures

    trainer.updater.learn = recorded_learn
    trainer.train()
    finishes = [finish["env_steps"] for finish in trainer.episodes.finished]
    assert finishes[0] != finishes[1]  # one run stepped on after its finish
    for run in (0, 1):  # it learns from the batch its last episode ends in, as alone, not after
        last = next(n for n, (full, _) in enumerate(calls) if full[run])
        assert [learning[run] for _, learning in calls] == [True] * (last + 1) + [False] * (
            len(calls) - last - 1
        )
    first = finishes.index(min(finishes))
    _, filed, _ = load_agent(tmp_path / f"seed{trainer.run_configs[first].seed}", num_envs=1)
    now = trainer.run_agent(first)
    for part in ("registry", "manager", "workers"):
        filed_state, state_now = getattr(filed, part).state_dict(), getattr(now, part).state_dict()
        assert filed_state.keys() == state_now.keys()
        for key, value in filed_state.items():
            assert torch.equal(value, state_now[key]), f"{part}.{key} moved after the finish"


def test_a_group_resumed_after_a_runs_finish_ends_as_the_uninterrupted_one(tmp_path: Path):
    """A checkpoint written while one run has its episodes and the other trains on: the group
    resumed from it (its finished run's rows left out again) ends with the episodes of the
    group that was never stopped."""
    config = tiny_config(env=KDTEnvConfig(size=8, num_envs=4, max_steps=120), checkpoint_every=1)
    whole, stopped = tmp_path / "whole", tmp_path / "stopped"
    trainer = make_batched_trainer(config, [0, 1], whole, resume=False)
    save = trainer.save

    def save_and_keep_the_first_after_a_finish() -> Path:
        written = save()
        finished = [finish is not None for finish in trainer.episodes.finished]
        if any(finished) and not all(finished) and not stopped.exists():
            shutil.copytree(whole, stopped)
        return written

    trainer.save = save_and_keep_the_first_after_a_finish
    trainer.train()
    assert stopped.exists()
    make_batched_trainer(config, [0, 1], stopped, resume=True).train()
    for seed in (0, 1):
        assert episode_rows(stopped / f"seed{seed}") == episode_rows(whole / f"seed{seed}")


def test_discovery_reads_only_the_rows_of_the_runs_that_learn(tmp_path: Path):
    trainer = make_batched_trainer(batched_config(), [0, 1], tmp_path, resume=False)
    updater, registry = trainer.updater, trainer.updater.agent.registry
    part = next(iter(trainer.collector))
    ids = torch.arange(registry.capacity)

    def options_of(run: int) -> int:
        return int(((updater.option_run(ids) == run) & registry.active).sum())

    before = [options_of(0), options_of(1)]
    updater.learning = torch.tensor([False, True])
    updater.discover(part)
    assert options_of(0) == before[0] and options_of(1) > before[1]
    discovered = [options_of(0), options_of(1)]
    updater.learning = torch.tensor([False, False])  # every run has its episodes
    updater.discover(part)
    assert updater.learn(part, episodes=torch.tensor([16, 16])) == {}
    assert [options_of(0), options_of(1)] == discovered and not len(updater.buffer)
    updater.learning = torch.tensor([True, True])
    updater.discover(part)
    assert options_of(0) > before[0]


def test_a_batched_groups_runs_each_evaluate_from_their_own_checkpoint(group: Path, run_recipe):
    """Each run's directory holds its agent (``recipes/evaluate.py`` reads it); a resume of the
    run alone is refused in one line, naming the group."""
    for seed in (1, 3):
        rows = evaluate(group / f"seed{seed}", episodes=4)
        assert len(rows) == 4
        _, agent, _ = load_agent(group / f"seed{seed}", num_envs=1)
        summary = json.loads((group / f"seed{seed}" / "summary.json").read_text())
        assert agent.registry.num_options == summary["options"]
    with pytest.raises(CheckpointError, match="batched seed group, which evaluates but does not"):
        Trainer.from_config(batched_config(resume=str(group / "seed1")), group / "seed1")
    resumed = forked_recipes.run("train.py", f"resume={group / 'seed1'}", cwd=group.parent)
    assert resumed.returncode == 2
    assert resumed.stderr.strip().endswith(
        f"{group / 'seed1'}: a run of the batched seed group {group}, which resumes as a "
        f"group: resume={group}"
    )


def test_what_cannot_be_batched_is_refused_in_one_line(tmp_path: Path):
    config = batched_config(agent=FlatPPOConfig(), replay=ReplayConfig())
    with pytest.raises(ValueError, match="^seed_group=batched: agent must be 'hrl'"):
        run_group(config, [0, 1], tmp_path / "group", batched=True)
    assert not (tmp_path / "group").exists()  # refused before anything is written


ARGS = [
    "episodes=24",
    "env.num_envs=4",
    "env.max_steps=40",
    "replay.batch_size=32",
    "logger.progress=false",
    "seed_group=batched",
    "checkpoint_every=6",
]


def test_a_batched_group_killed_with_sigkill_resumes_to_the_uninterrupted_groups_episodes(
    tmp_path: Path,
):
    killed, reference = tmp_path / "killed", tmp_path / "reference"
    command = ["train.py", "seeds=[0,1]", *ARGS]
    process = forked_recipes.start(*command, f"hydra.run.dir={killed}", cwd=tmp_path)
    deadline = time.monotonic() + 300
    while not (killed / "checkpoint.pt").exists() and time.monotonic() < deadline:
        time.sleep(0.02)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert not (killed / GROUP_JSON).exists()
    resume = forked_recipes.run("train.py", *ARGS, f"resume={killed}", cwd=tmp_path)
    assert resume.returncode == 0, resume.stderr[-2000:]
    whole = forked_recipes.run(*command, f"hydra.run.dir={reference}", cwd=tmp_path)
    assert whole.returncode == 0, whole.stderr[-2000:]
    for seed in (0, 1):
        assert episode_rows(killed / f"seed{seed}") == episode_rows(reference / f"seed{seed}")


def test_a_runs_gradient_in_the_group_is_its_gradient_alone(tmp_path: Path):
    """The batched A2C loss's gradient on run 0's rows equals the plain mean loss's gradient on
    run 0's grids alone (and so does not depend on run 1's steps, or on their number)."""
    trainer = make_batched_trainer(batched_config(), [1, 3], tmp_path, resume=False)
    parts = iter(trainer.collector)
    trainer._run("setup")  # the loop's stages, as train() runs them
    for _ in range(30):  # learn until both runs have trained options
        trainer._process(trainer.collect_batch(parts), 0.0)
    updater = trainer.updater
    batch = trainer.collect_batch(parts)
    trainer._run("shutdown")
    trainer.collector.shutdown()
    updater.agent.worker_reward(batch)
    a2c, registry = updater.losses.a2c, updater.agent.registry
    readers = option_row_runs(updater.agent, updater.layout)

    def run0_gradients(data, per_run: bool):
        data = data.clone()
        with torch.no_grad():
            a2c.value_estimator(data)
        option = data.get("option")
        trained = registry.kind[option] != OptionKind.EXPLORATION
        rows_run = updater._row_run[: data.shape[0]].unsqueeze(-1).expand(option.shape)[trained]
        out = a2c(data[trained])
        terms = [value.reshape(-1) for key, value in out.items() if key.startswith("loss_")]
        if per_run:
            loss = sum(updater.layout.run_means(term, rows_run).sum() for term in terms)
        else:
            loss = sum(term.mean() for term in terms)
        updater.optimizer.zero_grad()
        loss.backward()
        return [
            parameter.grad[readers[parameter](parameter) == 0].clone()
            for parameter in updater.agent.workers.parameters()
            if parameter.grad is not None
        ]

    trained = registry.kind[batch.get("option")] != OptionKind.EXPLORATION
    assert bool(trained[:4].any()) and bool(trained[4:].any())  # both runs have steps to learn
    in_group = run0_gradients(batch, per_run=True)
    alone = run0_gradients(batch[:4], per_run=False)  # run 0's four grids
    assert any(bool(g.abs().sum() > 0) for g in in_group)  # run 0 has a gradient to compare
    for first, second in zip(in_group, alone, strict=True):
        torch.testing.assert_close(first, second)


def test_an_in_turn_group_is_not_resumed_batched(tmp_path: Path):
    group_dir = tmp_path / "group"
    run_group(batched_config(episodes=4), [0, 1], group_dir)
    (group_dir / "group.json").unlink()  # as if stopped before the end
    resume = subprocess.run(
        [sys.executable, TRAIN, "seed_group=batched", f"resume={group_dir}"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert resume.returncode == 2
    assert resume.stderr.strip().endswith(
        f"{group_dir}: seed_group=batched, but this group was started in turn"
    ), resume.stderr


def test_overwrite_removes_a_batched_groups_checkpoint_with_the_group(group: Path, tmp_path):
    copy = tmp_path / "group"
    shutil.copytree(group, copy)
    with pytest.raises(RunDirectoryError, match="holds a seed group"):
        run_group(batched_config(episodes=4), [1, 3], copy, batched=True)
    overwrite = batched_config(episodes=4, overwrite=True)
    run_group(overwrite, [0, 1], copy)  # in turn: no checkpoint of its own
    assert not (copy / "checkpoint.pt").exists() and not (copy / "seed3").exists()


@pytest.mark.parametrize("schedule", ["env_steps", "decisions"])
def test_the_other_epsilon_clocks_run_per_run_too(schedule: str):
    registry = OptionRegistry(num_regions=4, capacity=16)
    manager = TabularManager(
        registry, epsilon_init=1.0, epsilon_decay=0.5, runs=2, epsilon_schedule=schedule
    )
    if schedule == "env_steps":
        manager.count_env_steps(torch.tensor([3, 1]))
    else:  # a decision in run 1's region 2, three in run 0's region 1
        manager.decision_counts[0, 2, 5] = 1
        manager.decision_counts[1, 1, 4] = 3
    assert manager.run_epsilon().tolist() == [0.125, 0.5]


def test_discovery_holds_each_run_to_one_world():
    discovery = OptionDiscovery(OptionRegistry(num_regions=4, capacity=30), runs=2)

    def batch(worlds: list[int]) -> TensorDict:
        zeros = torch.zeros(4, 1, dtype=torch.long)
        return TensorDict(
            {
                "region": zeros,
                "stage": zeros,
                "world": torch.tensor(worlds).view(4, 1),
                "next": {"region": zeros, "event": zeros},
            },
            [4, 1],
        )

    discovery(batch([7, 7, 9, 9]))  # run 0 in world 7, run 1 in world 9: apart, allowed
    discovery(batch([7, 7, 9, 9]))
    with pytest.raises(
        ValueError, match="^world: run 1's rows hold steps of more than its world 9"
    ):
        discovery(batch([7, 7, 9, 7]))
