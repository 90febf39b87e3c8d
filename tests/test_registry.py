"""OptionRegistry: exploration options up front, vectorised discovery, lookups, availability,
capacity, ownership and serialisation."""

import enum
import os

import pytest
import torch

from torchrl_hrl.options import OptionKind, OptionRegistry, RegistryOwnershipError
from torchrl_hrl.options.registry import EXPLORATION, NAVIGATION, TASK, UNUSED


def tensor(*values):
    return torch.tensor(values)


def test_starts_with_one_exploration_option_per_region():
    registry = OptionRegistry(num_regions=4, capacity=8)
    assert registry.num_options == 4
    assert registry.kind[:4].tolist() == [EXPLORATION] * 4 and (registry.kind[4:] == UNUSED).all()
    assert registry.exploration_id(torch.arange(4)).tolist() == [0, 1, 2, 3]
    assert registry.start_region[:4].tolist() == [0, 1, 2, 3]
    assert registry.active[:4].all() and not registry.active[4:].any()
    # Each region's exploration option is available in every stage of that region only.
    expected = torch.zeros(3, 4, 8, dtype=torch.bool)
    expected[:, torch.arange(4), torch.arange(4)] = True
    assert torch.equal(registry.available, expected)
    assert (registry.navigation_ids == -1).all() and (registry.task_ids == -1).all()


def test_option_kinds_are_an_int_enum_with_module_aliases():
    assert issubclass(OptionKind, enum.IntEnum)
    assert [int(kind) for kind in OptionKind] == [-1, 0, 1, 2]
    assert (UNUSED, EXPLORATION, NAVIGATION, TASK) == tuple(OptionKind)
    registry = OptionRegistry(num_regions=2, capacity=4)
    assert (registry.kind[:2] == OptionKind.EXPLORATION).all()


def test_observe_registers_what_a_batch_reveals_once():
    registry = OptionRegistry(num_regions=4, capacity=16)
    registry.observe(
        region=tensor(0, 0, 0, 1, 0),
        next_region=tensor(1, 1, 0, 1, 2),
        stage=tensor(0, 0, 0, 1, 0),
        event=tensor(0, 0, 1, 2, 0),
    )
    # explore 0..3 (from the start); navigation 0->1, 0->2; task (0, key), (1, door)
    assert registry.num_options == 8
    assert registry.kind[:8].tolist() == [EXPLORATION] * 4 + [NAVIGATION] * 2 + [TASK] * 2
    assert registry.navigation_id(tensor(0, 0, 1), tensor(1, 2, 0)).tolist() == [4, 5, -1]
    assert registry.task_id(tensor(0, 1, 1), tensor(1, 2, 1)).tolist() == [6, 7, -1]
    assert registry.start_region[:8].tolist() == [0, 1, 2, 3, 0, 0, 0, 1]
    assert registry.target[:8].tolist() == [-1] * 4 + [1, 2, 1, 2]
    assert registry.task_stage[:8].tolist() == [-1] * 6 + [0, 1]
    assert registry.active[:8].all() and not registry.active[8:].any()
    # The same transitions again reveal nothing new.
    registry.observe(tensor(0, 1), tensor(2, 1), tensor(0, 1), tensor(0, 2))
    assert registry.num_options == 8


def test_observe_without_moves_or_events_registers_nothing():
    registry = OptionRegistry(num_regions=4, capacity=8)
    registry.observe(tensor(0, 3), tensor(0, 3), tensor(0, 2), tensor(0, 0))
    assert registry.num_options == 4


def test_ids_follow_discovery_order_and_are_never_reused():
    registry = OptionRegistry(num_regions=4, capacity=16)
    assert registry.register_navigation(tensor(3), tensor(2)).item() == 4
    ids = registry.register_navigation(tensor(1, 3, 0, 1), tensor(0, 2, 1, 0))
    assert ids.tolist() == [6, 4, 5, 6]  # new ones sorted by (start, target): 0->1, then 1->0
    assert registry.register_task(tensor(2), tensor(0), tensor(3)).item() == 7
    assert registry.num_options == 8


def test_lookups_keep_the_batch_shape():
    registry = OptionRegistry(num_regions=4, capacity=16)
    start = torch.tensor([[0, 1], [2, 3]])
    target = torch.tensor([[1, 0], [3, 2]])
    ids = registry.register_navigation(start, target)
    assert ids.shape == (2, 2)
    assert torch.equal(registry.navigation_id(start, target), ids)


def test_availability_per_stage_and_region():
    registry = OptionRegistry(num_regions=4, capacity=16)
    explore = registry.exploration_id(tensor(0)).item()
    navigation = registry.register_navigation(tensor(0), tensor(1)).item()
    key = registry.register_task(tensor(0), tensor(0), tensor(1)).item()
    goal = registry.register_task(tensor(3), tensor(2), tensor(3)).item()
    assert (explore, navigation, key, goal) == (0, 4, 5, 6)
    for stage in range(3):
        available = registry.available[stage, 0]
        assert available[explore] and available[navigation]
        assert bool(available[key]) == (stage == 0)
        assert not available[goal]
    assert registry.available[2, 3].nonzero().flatten().tolist() == [3, goal]
    # Region 1 has nothing but its exploration option, in every stage.
    assert registry.available[:, 1].nonzero().tolist() == [[0, 1], [1, 1], [2, 1]]


def test_task_stage_is_the_first_observation_in_a_batch():
    registry = OptionRegistry(num_regions=2, capacity=4)
    task = registry.register_task(tensor(1, 1), tensor(2, 1), tensor(3, 3))
    assert task.tolist() == [2, 2]
    assert registry.task_stage[2] == 1
    assert registry.available[:, 1, 2].tolist() == [False, True, False]


def test_stages_and_events_are_configurable():
    registry = OptionRegistry(num_regions=2, capacity=8, num_stages=5, num_events=6)
    assert registry.available.shape == (5, 2, 8)
    assert registry.task_ids.shape == (2, 7)
    task = registry.register_task(tensor(1), tensor(4), tensor(6)).item()
    assert registry.available[:, 1, task].tolist() == [False] * 4 + [True]
    with pytest.raises(ValueError, match="1..6"):
        registry.register_task(tensor(1), tensor(0), tensor(7))


def test_capacity_error_names_capacity_and_config_key():
    registry = OptionRegistry(num_regions=2, capacity=3)
    with pytest.raises(RuntimeError, match=r"capacity of 3.*manager\.capacity"):
        registry.register_navigation(tensor(0, 1), tensor(1, 0))
    assert registry.num_options == 2  # nothing half-registered
    assert (registry.navigation_ids == -1).all() and not registry.active[2]


@pytest.mark.parametrize(
    "call",
    [
        lambda r: r.register_navigation(tensor(1), tensor(1)),
        lambda r: r.register_task(tensor(0), tensor(0), tensor(0)),
        lambda r: r.register_task(tensor(0), tensor(0), tensor(4)),
    ],
)
def test_bad_options_raise(call):
    with pytest.raises(ValueError):
        call(OptionRegistry(num_regions=4, capacity=8))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"num_regions": 0, "capacity": 4}, "num_regions"),
        ({"num_regions": 4, "capacity": 0}, "capacity"),
        ({"num_regions": 4, "capacity": 3}, "one exploration option per region"),
        ({"num_regions": 4, "capacity": 8, "num_stages": 0}, "num_stages"),
        ({"num_regions": 4, "capacity": 8, "num_events": -1}, "num_events"),
    ],
)
def test_bad_sizes_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        OptionRegistry(**kwargs)


@pytest.mark.parametrize(
    "register",
    [
        lambda r: r.register_navigation(tensor(0), tensor(1)),
        lambda r: r.register_task(tensor(0), tensor(0), tensor(1)),
        lambda r: r.observe(tensor(0), tensor(1), tensor(0), tensor(0)),
    ],
)
def test_a_copy_in_another_process_refuses_to_register(register):
    """Simulated: the registry believes it was built by another process."""
    registry = OptionRegistry(num_regions=4, capacity=8)
    registry._owner_pid = os.getpid() + 1
    with pytest.raises(RegistryOwnershipError, match="OptionDiscovery"):
        register(registry)
    assert registry.num_options == 4
    # Lookups stay available to the acting side.
    assert registry.exploration_id(tensor(1)).item() == 1
    assert registry.navigation_id(tensor(0), tensor(1)).item() == -1


def test_state_dict_round_trip():
    registry = OptionRegistry(num_regions=4, capacity=16)
    registry.observe(tensor(0, 1, 2), tensor(1, 3, 2), tensor(0, 1, 2), tensor(0, 0, 3))
    restored = OptionRegistry(num_regions=4, capacity=16)
    restored.load_state_dict(registry.state_dict())
    assert restored.num_options == registry.num_options
    for name, buffer in registry.named_buffers():
        assert torch.equal(buffer, dict(restored.named_buffers())[name]), name
    # The restored registry continues numbering where the original stopped.
    assert restored.register_navigation(tensor(2), tensor(0)).item() == registry.num_options
