"""TabularManager: option choice (where, among what, how greedy) and the SMDP Q-learning update."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_hrl.modules import OptionRegistry, TabularManager


def state(stage, region, *, needs_option, option=None):
    """A root tensordict as the manager sees it after ``step_mdp``."""
    stage = torch.as_tensor(stage)
    shape = stage.shape
    region = torch.as_tensor(region).expand(shape).clone()
    needs_option = torch.as_tensor(needs_option).expand(shape).unsqueeze(-1).clone()
    return TensorDict(
        {
            "stage": stage,
            "region": region,
            "is_init": torch.zeros_like(needs_option),
            "option_end": needs_option,
            "option": torch.full(shape, 7) if option is None else torch.as_tensor(option),
            "option_start_region": torch.full(shape, 3),
            "option_start_stage": torch.full(shape, 2),
            "option_steps": torch.full(shape, 4),
            "option_return": torch.full(shape, 0.5),
        },
        batch_size=shape,
    )


def region_zero_registry():
    """Region 0 with exploration option 0, navigation options 1 (0->1) and 2 (0->2), task 3."""
    registry = OptionRegistry(num_regions=4, capacity=8)
    registry.register_exploration(torch.tensor([0]))
    registry.register_navigation(torch.tensor([0, 0]), torch.tensor([1, 2]))
    registry.register_task(torch.tensor([0]), torch.tensor([0]), torch.tensor([1]))
    return registry


def greedy_manager(registry):
    manager = TabularManager(registry, epsilon_min=0.0)
    manager.episodes.fill_(10_000)
    return manager


def test_epsilon_schedule():
    manager = TabularManager(OptionRegistry(num_regions=1, capacity=1))
    assert manager.epsilon == pytest.approx(0.995)
    manager.episodes.fill_(3)
    assert manager.epsilon == pytest.approx(0.995 * 0.95**3)
    manager.episodes.fill_(500)
    assert manager.epsilon == pytest.approx(0.005)


def test_new_options_only_where_the_previous_one_ended():
    manager = TabularManager(region_zero_registry())
    td = state([0, 0, 0, 1], [0, 0, 0, 0], needs_option=[True, False, False, True])
    td["is_init"][2] = True
    out = manager(td.clone())
    for row in (0, 2, 3):  # new option: fresh carried state
        assert out["option"][row] in (0, 1, 2, 3)
        assert out["option_start_region"][row] == td["region"][row]
        assert out["option_start_stage"][row] == td["stage"][row]
        assert out["option_steps"][row] == 0 and out["option_return"][row] == 0
    for key in ("option", "option_start_region", "option_start_stage", "option_steps"):
        assert out[key][1] == td[key][1], key  # running option kept
    assert out["option_return"][1] == 0.5


def test_random_choice_covers_exactly_the_available_options():
    manager = TabularManager(region_zero_registry())  # epsilon 0.995 at episode 0
    stage0 = manager(state(torch.zeros(2000, dtype=torch.long), 0, needs_option=True))
    stage1 = manager(state(torch.ones(2000, dtype=torch.long), 0, needs_option=True))
    assert set(stage0["option"].tolist()) == {0, 1, 2, 3}
    assert set(stage1["option"].tolist()) == {0, 1, 2}  # the key option exists in stage 0 only


def test_a_region_without_options_gets_its_exploration_option():
    registry = region_zero_registry()
    manager = TabularManager(registry)
    out = manager(state([0, 0], [2, 0], needs_option=[True, False], option=[1, 1]))
    assert registry.exploration_id(torch.tensor(2)) == 4
    assert out["option"].tolist() == [4, 1]


def test_greedy_choice_with_uniform_tie_breaking():
    registry = region_zero_registry()
    manager = greedy_manager(registry)
    manager.q_table[0, 0, 1] = 0.7
    manager.q_table[0, 0, 3] = 0.7
    manager.q_table[0, 0, 5] = 9.0  # an unused column is never chosen
    out = manager(state(torch.zeros(400, dtype=torch.long), 0, needs_option=True))
    counts = torch.bincount(out["option"], minlength=8)
    assert counts[[0, 2, 4, 5, 6, 7]].sum() == 0
    assert counts[1] > 100 and counts[3] > 100


def test_deterministic_mode_is_greedy_and_avoids_exploration_options():
    registry = region_zero_registry()
    manager = TabularManager(registry)  # epsilon 0.995, ignored when deterministic
    manager.q_table[0, 0, 0] = 5.0  # the exploration option has the highest value
    manager.q_table[0, 0, 2] = 1.0
    registry.register_exploration(torch.tensor([1]))
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        out = manager(state(torch.zeros(50, dtype=torch.long), 0, needs_option=True))
        alone = manager(state([0], [1], needs_option=[True]))
    assert (out["option"] == 2).all()
    assert alone["option"].item() == registry.exploration_id(torch.tensor(1)).item()


def update_once(manager, **overrides):
    batch = dict(
        stage=torch.tensor([0]),
        region=torch.tensor([0]),
        option=torch.tensor([1]),
        option_return=torch.tensor([0.5]),
        duration=torch.tensor([3]),
        next_stage=torch.tensor([0]),
        next_region=torch.tensor([1]),
        terminal=torch.tensor([False]),
    )
    batch.update(overrides)
    return manager.update(**batch)


def test_update_is_smdp_q_learning_over_available_options():
    registry = region_zero_registry()
    nav_1_0 = registry.register_navigation(torch.tensor([1]), torch.tensor([0])).item()
    manager = TabularManager(registry)
    manager.q_table[0, 0, 1] = 0.2
    manager.q_table[0, 1, nav_1_0] = 0.6
    manager.q_table[0, 1, 2] = 50.0  # option 2 is not available in region 1: ignored
    td_error = update_once(manager)
    target = 0.5 + 0.9**3 * 0.6
    assert td_error.item() == pytest.approx(target - 0.2)
    assert manager.q_table[0, 0, 1].item() == pytest.approx(0.2 + 0.1 * (target - 0.2))


def test_no_bootstrap_at_a_terminal_state():
    registry = region_zero_registry()
    manager = TabularManager(registry)
    manager.q_table[0, 0, :4] = 1.0
    update_once(
        manager,
        option=torch.tensor([2]),
        next_region=torch.tensor([0]),
        terminal=torch.tensor([True]),
    )
    assert manager.q_table[0, 0, 2].item() == pytest.approx(1.0 + 0.1 * (0.5 - 1.0))


def test_duplicates_apply_their_mean_td_error():
    manager = TabularManager(region_zero_registry())
    manager.update(
        stage=torch.tensor([0, 0, 0]),
        region=torch.tensor([0, 0, 0]),
        option=torch.tensor([1, 1, 2]),
        option_return=torch.tensor([1.0, 0.0, 0.4]),
        duration=torch.tensor([1, 1, 1]),
        next_stage=torch.tensor([0, 0, 0]),
        next_region=torch.tensor([3, 3, 3]),  # region 3 has no options: value 0
        terminal=torch.tensor([False, False, False]),
    )
    assert manager.q_table[0, 0, 1].item() == pytest.approx(0.1 * 0.5)
    assert manager.q_table[0, 0, 2].item() == pytest.approx(0.1 * 0.4)
    assert manager.q_table.count_nonzero() == 2


@pytest.mark.parametrize("reference_update", [False, True])
def test_an_option_that_keeps_failing_loses_value_only_under_our_rule(reference_update):
    """Stage 0, navigation 0 -> 1 through the locked door: it always times out in region 0."""
    registry = region_zero_registry()
    registry.register_exploration(torch.tensor([1]))
    manager = TabularManager(registry, reference_update=reference_update)
    manager.q_table[0, 1, :] = 1.0  # being in region 1 would be valuable
    manager.q_table[0, 0, 1] = 0.5
    for _ in range(50):
        update_once(
            manager,
            option_return=torch.tensor([0.0]),
            duration=torch.tensor([6]),
            next_region=torch.tensor([0]),
        )
    value = manager.q_table[0, 0, 1].item()
    if reference_update:  # bootstraps from the intended region 1, as if it had succeeded
        assert value > 0.8
    else:
        assert value < 0.05


def test_completed_options_reads_ended_transitions_of_a_batch():
    shape = (2, 3)
    ended = torch.tensor([[False, True, False], [True, False, True]])
    steps = torch.arange(6).reshape(shape)
    batch = TensorDict(
        {
            "next": {
                "option_end": ended.unsqueeze(-1),
                "option_start_stage": torch.ones(shape, dtype=torch.long),
                "option_start_region": torch.full(shape, 2),
                "option": steps + 10,
                "option_return": steps.float() / 10,
                "option_steps": steps + 1,
                "stage": torch.full(shape, 2),
                "region": steps % 4,
                "terminated": (steps == 5).unsqueeze(-1),
            }
        },
        batch_size=shape,
    )
    done = TabularManager(OptionRegistry(num_regions=4, capacity=16)).completed_options(batch)
    assert done.batch_size == (3,)
    assert done["option"].tolist() == [11, 13, 15]
    assert done["duration"].tolist() == [2, 4, 6]
    assert done["next_region"].tolist() == [1, 3, 1]
    assert done["terminal"].tolist() == [False, False, True]
    assert done["option_return"] == pytest.approx(torch.tensor([0.1, 0.3, 0.5]))
    assert (done["stage"] == 1).all() and (done["region"] == 2).all()
    assert (done["next_stage"] == 2).all()


def test_state_dict_round_trip():
    registry = region_zero_registry()
    manager = TabularManager(registry)
    manager.q_table.normal_()
    manager.episodes.fill_(12)
    restored = TabularManager(OptionRegistry(num_regions=4, capacity=8))
    restored.load_state_dict(manager.state_dict())
    assert torch.equal(restored.q_table, manager.q_table)
    assert restored.epsilon == manager.epsilon
    assert torch.equal(restored.registry.available, registry.available)


@pytest.mark.parametrize("name", ["alpha", "gamma", "epsilon_init", "epsilon_decay", "epsilon_min"])
def test_bad_hyperparameters_raise(name):
    with pytest.raises(ValueError, match=name):
        TabularManager(OptionRegistry(num_regions=1, capacity=1), **{name: 1.5})


def test_nothing_to_choose_leaves_the_state_alone():
    registry = OptionRegistry(num_regions=4, capacity=8)
    td = state([0, 1], [2, 3], needs_option=[False, False], option=[5, 6])
    out = TabularManager(registry)(td.clone())
    assert (out == td).all()
    assert registry.num_options == 0
