"""TabularManager: option choice (where, among what, how greedy) and the SMDP Q-learning update."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_hrl.options import MissingOptionStateError, OptionRegistry, TabularManager

# Ids of region_zero_registry(): exploration options are the regions' ids (0..3, registered by the
# registry itself); discovered options follow from id 4.
EXPLORE_0, NAV_0_1, NAV_0_2, TASK_0_KEY = 0, 4, 5, 6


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
    """Region 0 with exploration option 0, navigation options 4 (0->1) and 5 (0->2), task 6
    (key, stage 0); regions 1..3 have only their exploration options; id 7 is unused."""
    registry = OptionRegistry(num_regions=4, capacity=8)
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
        assert out["option"][row] in (EXPLORE_0, NAV_0_1, NAV_0_2, TASK_0_KEY)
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
    assert set(stage0["option"].tolist()) == {EXPLORE_0, NAV_0_1, NAV_0_2, TASK_0_KEY}
    # the key option exists in stage 0 only
    assert set(stage1["option"].tolist()) == {EXPLORE_0, NAV_0_1, NAV_0_2}


def test_a_region_without_discovered_options_runs_its_exploration_option():
    registry = region_zero_registry()
    manager = TabularManager(registry)
    out = manager(state([0, 0], [2, 0], needs_option=[True, False], option=[NAV_0_1, NAV_0_1]))
    assert registry.exploration_id(torch.tensor(2)) == 2
    assert out["option"].tolist() == [2, NAV_0_1]
    assert registry.num_options == 7  # the manager registers nothing


def test_the_manager_never_registers_options():
    registry = region_zero_registry()
    manager = TabularManager(registry)
    before = {name: buffer.clone() for name, buffer in registry.named_buffers()}
    manager(state(torch.arange(3).repeat(100), torch.arange(4).repeat(75), needs_option=True))
    for name, buffer in registry.named_buffers():
        assert torch.equal(buffer, before[name]), name


def test_greedy_choice_with_uniform_tie_breaking():
    registry = region_zero_registry()
    manager = greedy_manager(registry)
    manager.q_table[0, 0, NAV_0_1] = 0.7
    manager.q_table[0, 0, TASK_0_KEY] = 0.7
    manager.q_table[0, 0, 7] = 9.0  # an unused column is never chosen
    manager.q_table[0, 0, 1] = 9.0  # nor the exploration option of another region
    out = manager(state(torch.zeros(400, dtype=torch.long), 0, needs_option=True))
    counts = torch.bincount(out["option"], minlength=8)
    assert counts[[0, 1, 2, 3, NAV_0_2, 7]].sum() == 0
    assert counts[NAV_0_1] > 100 and counts[TASK_0_KEY] > 100


def test_deterministic_mode_is_greedy_and_avoids_exploration_options():
    registry = region_zero_registry()
    manager = TabularManager(registry)  # epsilon 0.995, ignored when deterministic
    manager.q_table[0, 0, EXPLORE_0] = 5.0  # the exploration option has the highest value
    manager.q_table[0, 0, NAV_0_2] = 1.0
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        out = manager(state(torch.zeros(50, dtype=torch.long), 0, needs_option=True))
        alone = manager(state([0], [1], needs_option=[True]))  # region 1: exploration only
    assert (out["option"] == NAV_0_2).all()
    assert alone["option"].item() == registry.exploration_id(torch.tensor(1)).item()


def update_once(manager, **overrides):
    batch = dict(
        stage=torch.tensor([0]),
        region=torch.tensor([0]),
        option=torch.tensor([NAV_0_1]),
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
    assert nav_1_0 == 7
    manager.q_table[0, 0, NAV_0_1] = 0.2
    manager.q_table[0, 1, nav_1_0] = 0.6
    manager.q_table[0, 1, NAV_0_2] = 50.0  # 0 -> 2 is not available in region 1: ignored
    td_error = update_once(manager)
    target = 0.5 + 0.9**3 * 0.6
    assert td_error.item() == pytest.approx(target - 0.2)
    assert manager.q_table[0, 0, NAV_0_1].item() == pytest.approx(0.2 + 0.1 * (target - 0.2))


def test_no_bootstrap_at_a_terminal_state():
    registry = region_zero_registry()
    manager = TabularManager(registry)
    manager.q_table[0, 0, [EXPLORE_0, NAV_0_1, NAV_0_2, TASK_0_KEY]] = 1.0
    update_once(
        manager,
        option=torch.tensor([NAV_0_2]),
        next_region=torch.tensor([0]),
        terminal=torch.tensor([True]),
    )
    assert manager.q_table[0, 0, NAV_0_2].item() == pytest.approx(1.0 + 0.1 * (0.5 - 1.0))


def test_duplicates_apply_their_mean_td_error():
    manager = TabularManager(region_zero_registry())
    manager.update(
        stage=torch.tensor([0, 0, 0]),
        region=torch.tensor([0, 0, 0]),
        option=torch.tensor([NAV_0_1, NAV_0_1, NAV_0_2]),
        option_return=torch.tensor([1.0, 0.0, 0.4]),
        duration=torch.tensor([1, 1, 1]),
        next_stage=torch.tensor([0, 0, 0]),
        # region 3 has only its exploration option, of value 0
        next_region=torch.tensor([3, 3, 3]),
        terminal=torch.tensor([False, False, False]),
    )
    assert manager.q_table[0, 0, NAV_0_1].item() == pytest.approx(0.1 * 0.5)
    assert manager.q_table[0, 0, NAV_0_2].item() == pytest.approx(0.1 * 0.4)
    assert manager.q_table.count_nonzero() == 2


@pytest.mark.parametrize("reference_update", [False, True])
def test_an_option_that_keeps_failing_loses_value_only_under_our_rule(reference_update):
    """Stage 0, navigation 0 -> 1 through the locked door: it always times out in region 0."""
    registry = region_zero_registry()
    manager = TabularManager(registry, reference_update=reference_update)
    manager.q_table[0, 1, :] = 1.0  # being in region 1 (its exploration option) is valuable
    manager.q_table[0, 0, NAV_0_1] = 0.5
    for _ in range(50):
        update_once(
            manager,
            option_return=torch.tensor([0.0]),
            duration=torch.tensor([6]),
            next_region=torch.tensor([0]),
        )
    value = manager.q_table[0, 0, NAV_0_1].item()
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
    manager = TabularManager(OptionRegistry(num_regions=4, capacity=16), credit_exploration=False)
    done = manager.completed_options(batch)
    assert done.batch_size == (3,)
    assert done["option"].tolist() == [11, 13, 15]
    assert done["duration"].tolist() == [2, 4, 6]
    assert done["next_region"].tolist() == [1, 3, 1]
    assert done["terminal"].tolist() == [False, False, True]
    assert done["option_return"] == pytest.approx(torch.tensor([0.1, 0.3, 0.5]))
    assert (done["stage"] == 1).all() and (done["region"] == 2).all()
    assert (done["next_stage"] == 2).all()


def ended_options_batch(option, region, next_region, event, stage=0):
    """A [n] batch whose every transition ends an option started in ``region`` at ``stage``."""
    n = len(option)
    return TensorDict(
        {
            "next": {
                "option_end": torch.ones(n, 1, dtype=torch.bool),
                "option_start_stage": torch.full((n,), stage),
                "option_start_region": torch.tensor(region),
                "option": torch.tensor(option),
                "option_return": torch.full((n,), 0.5),
                "option_steps": torch.full((n,), 3),
                "stage": torch.full((n,), stage),
                "region": torch.tensor(next_region),
                "terminated": torch.zeros(n, 1, dtype=torch.bool),
                "event": torch.tensor(event),
            }
        },
        batch_size=[n],
    )


def test_exploration_outcomes_are_credited_to_the_options_naming_them():
    registry = region_zero_registry()
    batch = ended_options_batch(
        # exploration into region 2; exploration causing the key event (it also left: the
        # event wins); exploration into region 3 (no 0 -> 3 option); exploration staying;
        # navigation 0 -> 1 that reached region 2 (not an exploration option: no credit)
        option=[EXPLORE_0, EXPLORE_0, EXPLORE_0, EXPLORE_0, NAV_0_1],
        region=[0, 0, 0, 0, 0],
        next_region=[2, 1, 3, 0, 2],
        event=[0, 1, 0, 0, 0],
    )
    plain = TabularManager(registry, credit_exploration=False).completed_options(batch)
    credited = TabularManager(registry, credit_exploration=True).completed_options(batch)
    assert plain["option"].tolist() == [EXPLORE_0, EXPLORE_0, EXPLORE_0, EXPLORE_0, NAV_0_1]
    assert credited["option"].tolist() == plain["option"].tolist() + [NAV_0_2, TASK_0_KEY]
    copies = credited[5:]
    assert copies["next_region"].tolist() == [2, 1]
    assert (copies["option_return"] == 0.5).all() and (copies["duration"] == 3).all()


def test_credit_needs_the_option_available_where_the_exploration_started():
    registry = region_zero_registry()  # the key option exists in stage 0 only
    batch = ended_options_batch(option=[EXPLORE_0], region=[0], next_region=[0], event=[1], stage=1)
    credited = TabularManager(registry, credit_exploration=True).completed_options(batch)
    assert credited["option"].tolist() == [EXPLORE_0]


def test_credited_updates_raise_the_named_option_as_the_exploration_option():
    registry = region_zero_registry()
    manager = TabularManager(registry, credit_exploration=True)
    batch = ended_options_batch(option=[EXPLORE_0], region=[0], next_region=[0], event=[1])
    manager.update(**manager.completed_options(batch))
    # both from 0: Q += 0.1 * (0.5 + 0.9**3 * max Q(stage 0, region 0) - 0), the max being 0
    assert manager.q_table[0, 0, EXPLORE_0].item() == pytest.approx(0.05)
    assert manager.q_table[0, 0, TASK_0_KEY].item() == pytest.approx(0.05)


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
    assert registry.num_options == 4  # the exploration options only


@pytest.mark.parametrize(
    "missing",
    [["is_init"], ["option_end"], ["region"], ["stage"], ["option_steps", "option_return"]],
)
def test_missing_option_state_raises_naming_the_keys(missing):
    td = state([0, 0], [0, 1], needs_option=True).exclude(*missing)
    with pytest.raises(MissingOptionStateError) as error:
        TabularManager(region_zero_registry())(td)
    assert isinstance(error.value, KeyError)
    for key in missing:
        assert repr(key) in str(error.value)
    assert "option_state_primer" in str(error.value)


def test_set_keys_renames_what_the_manager_reads_and_writes():
    manager = TabularManager(region_zero_registry()).set_keys(
        region="abstract_state", option="skill", option_end="skill_end"
    )
    assert "abstract_state" in manager.in_keys and "skill" in manager.out_keys
    assert "region" not in manager.in_keys and "option" not in manager.out_keys
    td = state([0, 0], [2, 0], needs_option=[True, False], option=[NAV_0_1, NAV_0_1])
    td.rename_key_("region", "abstract_state")
    td.rename_key_("option", "skill")
    td.rename_key_("option_end", "skill_end")
    out = manager(td)
    assert out["skill"].tolist() == [2, NAV_0_1]
    assert out["option_start_region"].tolist() == [2, 3]
    assert "option" not in out.keys()


def test_set_keys_rejects_unknown_names():
    with pytest.raises(ValueError, match=r"\['bogus'\].*accepted: \[.*'option_end'"):
        TabularManager(region_zero_registry()).set_keys(bogus="x")
