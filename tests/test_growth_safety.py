"""Growth is safe everywhere: option storage and autograd, loads, and policies shared with other
processes (issue 27, item 3).

``WorkerConfig().option_storage`` (``auto``) is whole-capacity, so a policy built from the
defaults runs under any collector; storage on demand refuses to grow once its weights are shared
with another process; a grown stack leaves an earlier graph alone; a load keeps whole storage
whole.
"""

from __future__ import annotations

import pickle
from functools import partial

import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import MultiSyncCollector
from torchrl.envs.utils import ExplorationType

from torchrl_hrl import HierarchicalPolicy, SILLoss, TabularManager, make_worker_a2c_loss
from torchrl_hrl.experiment import KDTEnvConfig, TrainConfig, make_env
from torchrl_hrl.experiment.build import make_compression
from torchrl_hrl.options import OptionRegistry, OptionWorkers, StackedLinear, WorkerConfig
from torchrl_hrl.options.workers import OPTION_BLOCK


def workers_of(registry: OptionRegistry, storage: str = "on_demand") -> OptionWorkers:
    return OptionWorkers(
        registry, WorkerConfig(option_storage=storage), num_cells=16, num_actions=4
    )


def register_past_the_first_block(registry: OptionRegistry) -> None:
    """Navigation options (any pairs) until the trained ones fill more than one block."""
    pairs = (~torch.eye(registry.num_regions, dtype=torch.bool)).nonzero()
    wanted = OPTION_BLOCK + 2 - (registry.num_options - registry.num_regions)
    registry.register_navigation(pairs[:wanted, 0], pairs[:wanted, 1])


def sil_batch(option: torch.Tensor) -> TensorDict:
    n = option.numel()
    return TensorDict(
        {
            "local_cell": torch.arange(n) % 16,
            "option": option,
            "action": torch.arange(n) % 4,
            "sil_return": torch.ones(n, 1),
        },
        [n],
    )


def test_auto_storage_holds_every_option_from_the_start():
    workers = workers_of(OptionRegistry(num_regions=10, capacity=60), storage="auto")
    network = workers.policy_network
    assert workers.layers_held == network.option_layers > OPTION_BLOCK


def test_an_earlier_graph_kept_alive_does_not_break_the_backward_after_a_growth():
    """A loss output kept for logging or for update_priority holds the graph of the
    parameters before the growth (torch: IndexSelectBackward0 returned an invalid gradient)."""
    torch.manual_seed(0)
    registry = OptionRegistry(num_regions=10, capacity=60)
    workers = workers_of(registry)
    sil = SILLoss(workers.actor, workers.value)
    earlier = sil(sil_batch(torch.tensor([10, 11, 12])))  # kept, never backwarded
    register_past_the_first_block(registry)
    assert workers.layers_held > OPTION_BLOCK
    out = sil(sil_batch(torch.tensor([10, registry.num_options - 1])))
    (out["loss_sil_policy"] + out["loss_sil_value"]).backward()
    for parameter in workers.parameters():
        assert parameter.grad is None or parameter.grad.shape == parameter.shape
    assert earlier["loss_sil_policy"].requires_grad


def test_the_functional_a2c_loss_trains_the_grown_layers():
    """A2CLoss keeps its own view of the parameters, taken before the growth."""
    registry = OptionRegistry(num_regions=10, capacity=60)
    workers = workers_of(registry)
    a2c = make_worker_a2c_loss(workers.actor, workers.value)
    register_past_the_first_block(registry)
    newest = registry.num_options - 1
    batch = sil_batch(torch.tensor([newest, newest]))
    batch.set("advantage", torch.ones(2, 1))
    batch.set("value_target", torch.ones(2, 1))
    batch.set("action_log_prob", torch.zeros(2))
    out = a2c(batch)
    (out["loss_objective"] + out["loss_critic"]).backward()
    head = workers.policy_network.head.layers[0]
    layer = newest - workers.policy_network.first_option
    assert head.weight.grad.shape == head.weight.shape and head.weight.grad[layer].abs().sum() > 0


@pytest.mark.parametrize("architecture", ["separate", "multihead"])
def test_loading_an_on_demand_state_keeps_whole_storage_whole(architecture):
    registry = OptionRegistry(num_regions=10, capacity=60)
    torch.manual_seed(0)
    config = WorkerConfig(architecture=architecture, option_storage="on_demand")
    saved = OptionWorkers(registry, config, num_cells=16, num_actions=4)
    with torch.no_grad():
        for parameter in saved.parameters():
            parameter.add_(1.0)  # trained
    torch.manual_seed(0)
    whole = OptionWorkers(
        registry, WorkerConfig(architecture=architecture), num_cells=16, num_actions=4
    )
    fresh = {name: value.clone() for name, value in whole.state_dict().items()}
    whole.load_state_dict(saved.state_dict())
    assert whole.layers_held == whole.policy_network.option_layers > saved.layers_held
    for name, value in whole.state_dict().items():
        rows = saved.state_dict()[name]
        if value.ndim and value.shape[0] == whole.layers_held and rows.shape != value.shape:
            assert torch.equal(value[: rows.shape[0]], rows)  # the saved layers
            assert torch.equal(value[rows.shape[0] :], fresh[name][rows.shape[0] :])  # the draw


def test_on_demand_storage_in_shared_memory_refuses_to_grow():
    registry = OptionRegistry(num_regions=10, capacity=60)
    workers_of(registry).share_memory()  # the registry keeps them, as its listeners
    with pytest.raises(RuntimeError, match=r"option_storage='full'\) or 'auto'"):
        register_past_the_first_block(registry)


def test_a_stack_sent_stateless_to_another_process_refuses_to_grow():
    layer = StackedLinear(count=64, in_features=3, out_features=2, held=32)
    weight, bias = layer.weight, layer.bias
    # what a multi-process collector pickles for its workers: the parameters on meta
    layer.weight, layer.bias = (torch.nn.Parameter(p.data.to("meta")) for p in (weight, bias))
    pickle.dumps(layer)
    layer.weight, layer.bias = weight, bias
    with pytest.raises(RuntimeError, match="shared with another process"):
        layer.hold(64)


def test_a_stock_multisync_collector_runs_the_default_workers_past_a_growth():
    """torchrl's default weight sync (shared memory): the workers built from the defaults act
    with the learner's weights after options past the first block of layers are registered;
    storage on demand made update_policy_weights_() fail on the shapes."""
    config = TrainConfig(env=KDTEnvConfig(size=8, num_envs=4), seed=0)  # the env side only
    compression = make_compression(config)
    registry = OptionRegistry(num_regions=compression.num_regions, capacity=60)
    workers = OptionWorkers(
        registry, WorkerConfig(), num_cells=compression.cells_per_region, num_actions=4
    )
    policy = HierarchicalPolicy(TabularManager(registry), workers.actor)
    collector = MultiSyncCollector(
        [partial(make_env, config, num_envs=2, stream=index) for index in range(2)],
        policy,
        frames_per_batch=4 * 8,
        total_frames=-1,
        cat_results=0,
        exploration_type=ExplorationType.RANDOM,
    )
    try:
        batches = iter(collector)
        next(batches)
        register_past_the_first_block(registry)
        with torch.no_grad():  # a learner's update, in place
            for parameter in workers.parameters():
                parameter.add_(0.5)
        collector.update_policy_weights_()
        batch = next(batches)
    finally:
        collector.shutdown()
    with torch.no_grad():
        again = workers.actor(batch.reshape(-1).select(*workers.actor.in_keys))
    torch.testing.assert_close(again["logits"], batch.reshape(-1)["logits"])
