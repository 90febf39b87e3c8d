"""Option layers stored on demand: the same numbers as a stack allocated whole.

A per-option stack holds only the layers of the registered options and adds more as options are
discovered (``WorkerConfig.option_storage``). These tests hold a grown stack, its optimiser, a
stack loaded from the layout where every capacity id (exploration ones too) had a layer, and a
whole training run to the values of the whole allocation, bit for bit; a resumed run to the
uninterrupted one; and the optimiser's rows to options registered between two updates.
"""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path

import pytest
import tiny_runs
import torch
from registries import registry_with

from torchrl_hrl.experiment import (
    CollectorConfig,
    HRLTrainer,
    KDTEnvConfig,
    TrainConfig,
)
from torchrl_hrl.options import OptionRegistry, OptionWorkers, StackedLinear, WorkerConfig
from torchrl_hrl.options import workers as workers_module
from torchrl_hrl.options.stacked import StackedMLP


def stacked(seed: int = 0, **kwargs) -> StackedLinear:
    torch.manual_seed(seed)
    return StackedLinear(count=5, in_features=3, out_features=2, **kwargs)


# ----------------------------------------------------------------------------- one stack
@pytest.mark.parametrize("multi_hot_input", [False, True])
def test_layers_added_later_start_from_the_values_of_the_whole_stack(multi_hot_input):
    whole = stacked(multi_hot_input=multi_hot_input)
    after_whole = torch.rand(3)
    grown = stacked(multi_hot_input=multi_hot_input, held=1)
    after_grown = torch.rand(3)
    assert torch.equal(after_grown, after_whole)  # the global generator advanced the same
    assert grown.held == 1 and torch.equal(grown.weight, whole.weight[:1])
    assert grown.hold(4) and not grown.hold(4)
    assert torch.equal(grown.weight, whole.weight[:4]) and torch.equal(grown.bias, whole.bias[:4])


def test_a_draw_offset_skips_leading_rows_of_the_draw():
    whole = stacked()
    torch.manual_seed(0)
    offset = StackedLinear(count=3, in_features=3, out_features=2, draw_offset=2, held=2)
    offset.hold(3)
    assert torch.equal(offset.weight, whole.weight[2:]) and torch.equal(offset.bias, whole.bias[2:])


def test_hold_keeps_the_parameter_objects_and_drops_their_gradient():
    layer = stacked(held=2)
    weight = layer.weight
    layer(torch.ones(2, 3), torch.tensor([0, 1])).sum().backward()
    layer.hold(4)
    assert layer.weight is weight and weight.shape[0] == 4 and weight.grad is None
    with pytest.raises(ValueError, match=r"layers must lie in \[0, count=5\], got 6"):
        layer.hold(6)


def test_a_loaded_stack_holds_the_saved_layers_and_grows_as_the_saved_one():
    saved = stacked(seed=0, held=2)
    with torch.no_grad():
        saved.weight.add_(1.0)  # trained
    loaded = stacked(seed=7)  # another generator state, all five layers
    loaded.load_state_dict(saved.state_dict())
    assert loaded.held == 2 and torch.equal(loaded.weight, saved.weight)
    loaded.hold(5)
    assert torch.equal(loaded.weight[2:], stacked(seed=0).weight[2:])


def test_the_layout_of_a_slot_per_capacity_id_loads_without_its_leading_rows():
    """Before layers were held on demand, every id up to the capacity had a row, the exploration
    options' too; such a state (without the generator state) loads into the new layout."""
    torch.manual_seed(0)
    whole = StackedLinear(count=5, in_features=3, out_features=2)
    old = {"weight": whole.weight.detach().clone(), "bias": whole.bias.detach().clone()}
    torch.manual_seed(0)
    layer = StackedLinear(count=3, in_features=3, out_features=2, draw_offset=2, held=1)
    layer.load_state_dict(old)
    assert layer.held == 3 and torch.equal(layer.weight, whole.weight[2:])
    moment = torch.arange(5.0).view(5, 1, 1).expand(5, 2, 3)
    assert torch.equal(layer.fit_rows(moment), moment[2:])


def test_fitted_optimiser_state_steps_as_over_the_whole_stack():
    """Fused Adam over a stack that grows by blocks of 32 layers takes the very steps of fused
    Adam over the whole stack: the rows it adds have zero moments, as the whole stack's unused
    rows do. (The fused kernel computes the elements past a tensor's last whole CPU vector
    apart, and can round them otherwise: a block of 32 layers ends on a whole vector.)"""
    torch.manual_seed(0)
    whole = StackedMLP(count=64, sizes=[4, 8, 3], activate_output=False, multi_hot_input=True)
    torch.manual_seed(0)
    grown = StackedMLP(
        count=64, sizes=[4, 8, 3], activate_output=False, multi_hot_input=True, held=32
    )
    optimizers = [torch.optim.Adam(m.parameters(), lr=0.05, fused=True) for m in (whole, grown)]
    for step, options in enumerate([[0, 1], [1, 31], [0, 3], [40, 2], [63, 0], [5, 33]]):
        index = torch.tensor(options)
        if grown.hold(32 if max(options) < 32 else 64):
            grown.fit_optimizer_state(optimizers[1])
        for module, optimizer in zip((whole, grown), optimizers):
            optimizer.zero_grad()
            module(torch.tensor([[step % 4], [3]]), index).square().sum().backward()
            optimizer.step()
        for a, b in zip(whole.parameters(), grown.parameters()):
            assert torch.equal(a[: b.shape[0]], b)
    assert grown.held == 64


# ----------------------------------------------------------------------------- the workers
def test_on_demand_workers_hold_blocks_of_the_registered_options(monkeypatch):
    monkeypatch.setattr(workers_module, "OPTION_BLOCK", 4)
    registry = OptionRegistry(num_regions=4, capacity=30)
    registry.register_navigation(torch.tensor([0, 0, 1]), torch.tensor([1, 2, 0]))
    torch.manual_seed(0)
    on_demand = WorkerConfig(option_storage="on_demand")
    workers = OptionWorkers(registry, on_demand, num_cells=16, num_actions=4)
    # auto is whole, as any policy that may be shared with other processes needs
    full = OptionWorkers(registry, WorkerConfig(), num_cells=16, num_actions=4)
    assert workers.policy_network.head.held == 4 and full.policy_network.head.held == 26
    # the registry makes its workers hold what it registers, whoever registers
    registry.register_navigation(torch.tensor([1, 2]), torch.tensor([2, 3]))  # 5 trained
    assert workers.layers_held == 8 and full.layers_held == 26
    for network in (workers.policy_network, workers.value_network):
        assert network.trunk.held == network.head.held == 8
    assert not workers.hold_options(registry.num_options) and workers.hold_options(13)
    assert workers.layers_held == 12 and not workers.hold_options(9)  # never fewer


def test_option_storage_is_checked():
    with pytest.raises(ValueError, match="worker.option_storage must be one of"):
        WorkerConfig(option_storage="lazy")
    with pytest.raises(ValueError, match="worker.option_storage"):
        TrainConfig(
            worker=WorkerConfig(option_storage="on_demand"),
            collector=CollectorConfig(kind="multisync", workers=2),
        )


def test_multihead_region_trunks_are_all_held():
    registry = registry_with([0, 0], [1, 2])
    network = OptionWorkers(
        registry, WorkerConfig(architecture="multihead"), num_cells=16, num_actions=4
    ).policy_network
    assert network.trunk.held == 4  # one per region, whatever is registered
    assert network.head.held == 12  # 16 ids less the 4 exploration ones, one block's worth


# ----------------------------------------------------------------------------- whole runs
def tiny_config(storage: str, **overrides) -> TrainConfig:
    config = tiny_runs.tiny_config(**overrides)
    config.worker = replace(config.worker, option_storage=storage)
    return config


def episode_rows(run_dir: Path) -> list[dict]:
    with open(run_dir / "episodes.csv", newline="") as handle:
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(handle)]


@pytest.mark.parametrize(("architecture", "episodes"), [("separate", 16), ("multihead", 20)])
def test_a_run_growing_its_layers_is_the_run_of_the_whole_allocation(
    tmp_path: Path, architecture: str, episodes: int
):
    """16x16 with the library's block of 32 layers: the stacks grow past their first block
    during the run (fused Adam rounds a tensor's elements past its last whole CPU vector apart,
    so smaller blocks are not the whole allocation's numbers on every CPU). The multihead run
    needs a few more 300-step episodes than the separate one to grow."""
    runs = {}
    for storage in ("full", "on_demand"):
        env = KDTEnvConfig(size=16, num_envs=8, max_steps=300)
        config = tiny_config(storage, env=env, episodes=episodes)
        config.worker.architecture = architecture
        trainer = HRLTrainer.from_config(config, tmp_path / storage)
        trainer.train()
        runs[storage] = trainer.updater.agent.workers.layers_held
    assert workers_module.OPTION_BLOCK < runs["on_demand"] < runs["full"]  # grew, not to all
    assert episode_rows(tmp_path / "on_demand") == episode_rows(tmp_path / "full")


def test_a_resumed_run_grows_as_the_uninterrupted_one(tmp_path: Path, monkeypatch):
    monkeypatch.setattr(workers_module, "OPTION_BLOCK", 2)
    # short episodes: checkpoints come while options are still being discovered
    short = {"checkpoint_every": 4, "env": KDTEnvConfig(size=8, num_envs=4, max_steps=100)}
    whole = HRLTrainer.from_config(tiny_config("on_demand", **short), tmp_path / "whole")
    whole.train()
    killed = HRLTrainer.from_config(tiny_config("on_demand", **short), tmp_path / "killed")
    process = killed._process

    def process_then_die(batch, wall_s):
        rows = process(batch, wall_s)
        if killed.episodes.count >= 5:  # past the first checkpoint
            raise KeyboardInterrupt("killed")
        return rows

    monkeypatch.setattr(killed, "_process", process_then_die)
    with pytest.raises(KeyboardInterrupt):
        killed.train()
    resumed = HRLTrainer.from_config(
        tiny_config("on_demand", **short, resume=str(tmp_path / "killed")),
        tmp_path / "killed",
    )
    head = resumed.updater.agent.workers.policy_network.head
    held_at_resume = head.held  # the checkpoint's layers
    resumed.train()
    assert head.held > held_at_resume  # grown after the resume
    assert episode_rows(tmp_path / "killed") == episode_rows(tmp_path / "whole")


def test_options_registered_between_updates_get_their_optimiser_rows(tmp_path, monkeypatch):
    """The relabeller registers options after discovery, between two optimiser steps: the next
    step fits Adam's moments to the layers the registry made the workers add."""
    monkeypatch.setattr(workers_module, "OPTION_BLOCK", 2)
    trainer = HRLTrainer.from_config(tiny_config("on_demand", episodes=4), tmp_path)
    trainer.train()
    updater = trainer.updater
    registry, workers = updater.agent.registry, updater.agent.workers
    held = workers.layers_held
    unregistered = (registry.navigation_ids < 0) & ~torch.eye(registry.num_regions, dtype=bool)
    start, target = unregistered.nonzero().T
    registry.register_navigation(start[:3], target[:3])
    assert workers.layers_held > held
    updater.sil_update()
    for parameter in workers.parameters():
        for name in ("exp_avg", "exp_avg_sq"):
            assert updater.optimizer.state[parameter][name].shape == parameter.shape
