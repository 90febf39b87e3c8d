"""OptionDiscovery: the options a collected batch reveals, and who may register them."""

import multiprocessing

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import Compose, InitTracker, TransformedEnv

from torchrl_hrl.compression import RegionCompression
from torchrl_hrl.envs.kdt import KeyDoorTreasureEnv
from torchrl_hrl.options import (
    OptionDiscovery,
    OptionRegistry,
    OptionTermination,
    RegistryOwnershipError,
    option_state_primer,
)
from torchrl_hrl.options.registry import NAVIGATION, TASK


def transitions(region, next_region, stage, event, *, keys=None):
    """A batch of transitions of any shape holding only what OptionDiscovery reads."""
    keys = {"region": "region", "stage": "stage", "event": "event", **(keys or {})}
    region = torch.as_tensor(region)
    return TensorDict(
        {
            keys["region"]: region,
            keys["stage"]: torch.as_tensor(stage),
            "next": {
                keys["region"]: torch.as_tensor(next_region),
                keys["event"]: torch.as_tensor(event),
            },
        },
        region.shape,
    )


def test_a_flat_batch_reveals_navigation_and_task_options():
    registry = OptionRegistry(num_regions=4, capacity=16)
    batch = transitions([0, 0, 1, 2], [1, 0, 1, 3], [0, 0, 1, 0], [0, 1, 0, 0])
    assert OptionDiscovery(registry)(batch) is batch
    # navigation first, sorted by (start, target), then tasks; after the exploration ids 0..3
    assert registry.num_options == 7
    assert registry.navigation_id(torch.tensor([0, 2]), torch.tensor([1, 3])).tolist() == [4, 5]
    assert registry.task_id(torch.tensor(0), torch.tensor(1)).item() == 6
    assert registry.kind[4:7].tolist() == [NAVIGATION, NAVIGATION, TASK]
    assert registry.task_stage[6] == 0
    assert set(batch.keys(include_nested=True)) == {
        "region",
        "stage",
        ("next", "region"),
        ("next", "event"),
        "next",
    }


def test_a_batch_of_rows_and_time_steps_reveals_every_transition():
    registry = OptionRegistry(num_regions=4, capacity=16)
    batch = transitions(
        region=[[0, 1, 1], [3, 3, 2]],
        next_region=[[1, 1, 0], [3, 2, 2]],
        stage=[[0, 0, 1], [2, 2, 2]],
        event=[[0, 2, 0], [0, 0, 3]],
    )
    OptionDiscovery(registry)(batch)
    assert registry.num_options == 9
    starts, targets = torch.tensor([0, 1, 3]), torch.tensor([1, 0, 2])
    assert registry.navigation_id(starts, targets).tolist() == [4, 5, 6]
    # (1, door) seen in stage 0, (2, goal) in stage 2: available only there
    assert registry.task_id(torch.tensor([1, 2]), torch.tensor([2, 3])).tolist() == [7, 8]
    assert registry.task_stage[7:9].tolist() == [0, 2]
    assert registry.available[:, 1, 7].tolist() == [True, False, False]
    assert registry.available[:, 2, 8].tolist() == [False, False, True]


def test_transitions_seen_before_register_nothing_new():
    registry = OptionRegistry(num_regions=4, capacity=16)
    discovery = OptionDiscovery(registry)
    discovery(transitions([0, 1], [1, 1], [0, 0], [0, 2]))
    before = {name: buffer.clone() for name, buffer in registry.named_buffers()}
    discovery(transitions([[1, 0], [0, 1]], [[1, 1], [1, 1]], [[0, 0], [0, 0]], [[2, 0], [0, 0]]))
    discovery(transitions([2, 3], [2, 3], [1, 2], [0, 0]))  # no move, no event
    for name, buffer in registry.named_buffers():
        assert torch.equal(buffer, before[name]), name
    assert registry.num_options == 6


def test_discovers_what_a_random_rollout_of_the_env_stack_did():
    torch.manual_seed(0)
    env = TransformedEnv(
        KeyDoorTreasureEnv(size=8, batch_size=(8,), seed=0),
        Compose(
            RegionCompression(size=8, region_size=4),
            InitTracker(),
            option_state_primer(batch_size=(8,)),
            OptionTermination(),
        ),
    )
    rollout = env.rollout(30)
    registry = OptionRegistry(num_regions=4, capacity=64)
    OptionDiscovery(registry)(rollout)
    moved = rollout["region"] != rollout["next", "region"]
    assert moved.any()
    found = registry.navigation_id(rollout["region"][moved], rollout["next", "region"][moved])
    assert (found >= 4).all()
    moves = torch.stack([rollout["region"][moved], rollout["next", "region"][moved]]).T
    assert int((registry.kind == NAVIGATION).sum()) == moves.unique(dim=0).shape[0]


def test_set_keys_renames_what_it_reads():
    registry = OptionRegistry(num_regions=4, capacity=16)
    discovery = OptionDiscovery(registry).set_keys(region="abstract_state", event="task_event")
    assert discovery.in_keys == [
        "abstract_state",
        "stage",
        ("next", "abstract_state"),
        ("next", "task_event"),
    ]
    keys = {"region": "abstract_state", "event": "task_event"}
    discovery(transitions([0, 2], [1, 2], [0, 1], [0, 2], keys=keys))
    assert registry.navigation_id(torch.tensor(0), torch.tensor(1)).item() == 4
    assert registry.task_id(torch.tensor(2), torch.tensor(2)).item() == 5


def test_set_keys_rejects_unknown_names():
    with pytest.raises(
        ValueError, match=r"\['bogus'\].*accepted: \['event', 'region', 'stage', 'world'\]"
    ):
        OptionDiscovery(OptionRegistry(num_regions=4, capacity=8)).set_keys(bogus="x")


def _observe_in_child(registry, results):
    """Runs in a spawned process: discovery on an unpickled copy of the learner's registry."""
    try:
        OptionDiscovery(registry)(transitions([0], [1], [0], [0]))
    except RegistryOwnershipError as error:
        results.put(("refused", str(error), registry.num_options))
    else:
        results.put(("registered", "", registry.num_options))


def test_a_registry_unpickled_in_another_process_refuses_to_register():
    registry = OptionRegistry(num_regions=4, capacity=8)
    registry.register_navigation(torch.tensor([2]), torch.tensor([3]))
    context = multiprocessing.get_context("spawn")
    results = context.Queue()
    child = context.Process(target=_observe_in_child, args=(registry, results))
    child.start()
    try:
        outcome, message, num_options = results.get(timeout=60)
    finally:
        child.join(timeout=60)
    assert outcome == "refused" and "cannot register options in process" in message
    assert num_options == 5  # the copy holds what the learner had discovered
    # The owner itself still registers.
    OptionDiscovery(registry)(transitions([0], [1], [0], [0]))
    assert registry.num_options == 6


def test_a_registry_claiming_another_owner_refuses_to_register():
    """The same check without a process: a copy built by another pid."""
    registry = OptionRegistry(num_regions=4, capacity=8)
    registry._owner_pid += 1
    with pytest.raises(RegistryOwnershipError, match="OptionDiscovery"):
        OptionDiscovery(registry)(transitions([0], [1], [0], [0]))
    assert registry.num_options == 4
    OptionDiscovery(registry)(transitions([0, 1], [0, 1], [0, 0], [0, 0]))  # nothing to register


def test_a_registry_on_the_meta_device_refuses_to_register():
    registry = OptionRegistry(num_regions=4, capacity=8).to("meta")
    with pytest.raises(RegistryOwnershipError, match="meta device"):
        OptionDiscovery(registry)(transitions([0], [1], [0], [0]))


def test_a_policy_made_stateless_as_collectors_do_refuses_to_register():
    """Multi-process collectors ship the policy with its parameters and buffers on meta."""
    registry = OptionRegistry(num_regions=4, capacity=8)
    with TensorDict.from_module(registry).data.to("meta").to_module(registry):
        with pytest.raises(RegistryOwnershipError, match="meta device"):
            OptionDiscovery(registry)(transitions([0], [0], [0], [1]))
    OptionDiscovery(registry)(transitions([0], [0], [0], [1]))  # real buffers again: registers
    assert registry.task_id(torch.tensor(0), torch.tensor(1)).item() == 4
