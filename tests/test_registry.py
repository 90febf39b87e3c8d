"""OptionRegistry: vectorised discovery, lookups, availability, capacity, serialisation."""

import pytest
import torch

from torchrl_hrl.modules import OptionRegistry
from torchrl_hrl.modules.registry import EXPLORATION, NAVIGATION, TASK, UNUSED


def tensor(*values):
    return torch.tensor(values)


def test_starts_empty():
    registry = OptionRegistry(num_regions=4, capacity=8)
    assert registry.num_options == 0
    assert (registry.kind == UNUSED).all()
    assert not registry.active.any()
    assert not registry.available.any()
    assert (registry.navigation_ids == -1).all() and (registry.task_ids == -1).all()


def test_observe_registers_what_a_batch_reveals_once():
    registry = OptionRegistry(num_regions=4, capacity=16)
    registry.observe(
        region=tensor(0, 0, 0, 1, 0),
        next_region=tensor(1, 1, 0, 1, 2),
        stage=tensor(0, 0, 0, 1, 0),
        event=tensor(0, 0, 1, 2, 0),
    )
    # explore 0, 1, 2; navigation 0->1, 0->2; task (0, key), (1, door)
    assert registry.num_options == 7
    assert registry.kind[:7].tolist() == [EXPLORATION] * 3 + [NAVIGATION] * 2 + [TASK] * 2
    assert registry.explore_ids[:3].tolist() == [0, 1, 2] and registry.explore_ids[3] == -1
    assert registry.navigation_id(tensor(0, 0, 1), tensor(1, 2, 0)).tolist() == [3, 4, -1]
    assert registry.task_id(tensor(0, 1, 1), tensor(1, 2, 1)).tolist() == [5, 6, -1]
    assert registry.start_region[:7].tolist() == [0, 1, 2, 0, 0, 0, 1]
    assert registry.target[:7].tolist() == [-1, -1, -1, 1, 2, 1, 2]
    assert registry.task_stage[:7].tolist() == [-1] * 5 + [0, 1]
    assert registry.active[:7].all() and not registry.active[7:].any()
    # The same transitions again reveal nothing new.
    registry.observe(tensor(0, 1), tensor(2, 1), tensor(0, 1), tensor(0, 2))
    assert registry.num_options == 7


def test_ids_follow_discovery_order_and_are_never_reused():
    registry = OptionRegistry(num_regions=4, capacity=16)
    assert registry.register_navigation(tensor(3), tensor(2)).item() == 0
    ids = registry.register_navigation(tensor(1, 3, 0, 1), tensor(0, 2, 1, 0))
    assert ids.tolist() == [2, 0, 1, 2]  # new ones sorted by (start, target): 0->1, then 1->0
    assert registry.register_exploration(tensor(2)).item() == 3


def test_lookups_keep_the_batch_shape():
    registry = OptionRegistry(num_regions=4, capacity=16)
    start = torch.tensor([[0, 1], [2, 3]])
    target = torch.tensor([[1, 0], [3, 2]])
    ids = registry.register_navigation(start, target)
    assert ids.shape == (2, 2)
    assert torch.equal(registry.navigation_id(start, target), ids)
    assert registry.register_exploration(torch.zeros(3, 1, 2, dtype=torch.long)).shape == (3, 1, 2)


def test_availability_per_stage_and_region():
    registry = OptionRegistry(num_regions=4, capacity=16)
    explore = registry.register_exploration(tensor(0)).item()
    navigation = registry.register_navigation(tensor(0), tensor(1)).item()
    key = registry.register_task(tensor(0), tensor(0), tensor(1)).item()
    goal = registry.register_task(tensor(3), tensor(2), tensor(3)).item()
    for stage in range(3):
        available = registry.available[stage, 0]
        assert available[explore] and available[navigation]
        assert bool(available[key]) == (stage == 0)
        assert not available[goal]
    assert registry.available[2, 3].nonzero().flatten().tolist() == [goal]
    assert not registry.available[:, 1].any()


def test_task_stage_is_the_first_observation_in_a_batch():
    registry = OptionRegistry(num_regions=2, capacity=4)
    registry.register_task(tensor(1, 1), tensor(2, 1), tensor(3, 3))
    assert registry.task_stage[0] == 1
    assert registry.available[:, 1, 0].tolist() == [False, True, False]


def test_capacity_error_names_capacity_and_config_key():
    registry = OptionRegistry(num_regions=4, capacity=3)
    registry.register_exploration(tensor(0, 1))
    with pytest.raises(RuntimeError, match=r"capacity of 3.*manager\.capacity"):
        registry.register_navigation(tensor(0, 1), tensor(1, 0))
    assert registry.num_options == 2  # nothing half-registered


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
    "kwargs", [{"num_regions": 0, "capacity": 4}, {"num_regions": 4, "capacity": 0}]
)
def test_bad_sizes_raise(kwargs):
    with pytest.raises(ValueError, match=next(iter(k for k, v in kwargs.items() if v == 0))):
        OptionRegistry(**kwargs)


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
