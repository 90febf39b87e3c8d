"""TabularManager's explorations: epsilon on three clocks, and count-based choice (pseudo-counts
over (state, option), epsilon per state), with hand-computed values."""

import math

import pytest
import torch
from tensordict import TensorDict

from tests.test_manager import EXPLORE_0, NAV_0_1, NAV_0_2, TASK_0_KEY, region_zero_registry, state
from torchrl_hrl.options import EpsilonSchedule, Exploration, OptionRegistry, TabularManager


def completed(options, *, stage=0, region=0):
    """Keyword arguments of ``update`` for options that ran in (stage, region) and ended there
    with no reward, one row per entry of ``options``."""
    n = len(options)
    return dict(
        stage=torch.full((n,), stage),
        region=torch.full((n,), region),
        option=torch.tensor(options),
        option_return=torch.zeros(n),
        duration=torch.ones(n, dtype=torch.long),
        next_stage=torch.full((n,), stage),
        next_region=torch.full((n,), region),
        terminal=torch.zeros(n, dtype=torch.bool),
    )


def test_each_clock_drives_epsilon():
    for schedule in EpsilonSchedule:
        manager = TabularManager(region_zero_registry(), epsilon_schedule=schedule)
        manager.set_episodes(2)
        manager.count_env_steps(3)
        manager.update(**completed([NAV_0_1] * 5))
        clock = {"episodes": 2, "env_steps": 3, "decisions": 5}[schedule.value]
        assert manager.epsilon == pytest.approx(0.995 * 0.95**clock)


def test_update_counts_decisions_but_not_exploration_credit():
    manager = TabularManager(region_zero_registry())
    rows = completed([NAV_0_1, NAV_0_1, EXPLORE_0])
    manager.update(**rows, decided=torch.tensor([True, False, True]))
    counts = manager.decision_counts[0, 0]
    assert counts[NAV_0_1].item() == 1 and counts[EXPLORE_0].item() == 1
    assert counts.sum().item() == 2


def test_credited_rows_are_marked_as_not_decided():
    registry = region_zero_registry()
    manager = TabularManager(registry, credit_exploration=True)
    # one exploration option in region 0 that picked the key up (event 1): credited to TASK_0_KEY
    nxt = TensorDict(
        {
            "option_end": torch.ones(1, 1, dtype=torch.bool),
            "option_start_stage": torch.zeros(1, dtype=torch.long),
            "option_start_region": torch.zeros(1, dtype=torch.long),
            "option": torch.tensor([EXPLORE_0]),
            "option_return": torch.ones(1),
            "option_steps": torch.full((1,), 3),
            "stage": torch.ones(1, dtype=torch.long),
            "region": torch.zeros(1, dtype=torch.long),
            "terminated": torch.zeros(1, 1, dtype=torch.bool),
            "event": torch.ones(1, dtype=torch.long),
        },
        batch_size=[1],
    )
    rows = manager.completed_options(TensorDict({"next": nxt}, batch_size=[1]))
    assert rows["option"].tolist() == [EXPLORE_0, TASK_0_KEY]
    assert rows["decided"].tolist() == [True, False]
    manager.update(**rows)
    assert manager.decision_counts.sum().item() == 1


def test_count_epsilon_is_per_state_from_its_own_decisions():
    manager = TabularManager(region_zero_registry(), exploration="count", count_lambda=0.1)
    assert manager.epsilon == pytest.approx(0.995)  # nothing decided yet
    manager.update(**completed([NAV_0_1] * 7))
    manager.update(**completed([EXPLORE_0] * 3, stage=1))
    # states (0, 0) with 7 decisions and (1, 0) with 3: the mean of their epsilons
    expected = (0.995 * math.exp(-0.7) + 0.995 * math.exp(-0.3)) / 2
    assert manager.epsilon == pytest.approx(expected)


def test_count_exploration_tries_the_least_tried_option_first():
    registry = region_zero_registry()
    # count_lambda 0: epsilon stays at epsilon_init = 1, every choice explores
    manager = TabularManager(registry, exploration="count", count_lambda=0.0, epsilon_init=1.0)
    manager.update(**completed([EXPLORE_0, NAV_0_1, NAV_0_1, TASK_0_KEY]))
    # in (0, 0) the options available are 0, 4, 5 and 6: only 5 (0 -> 2) was never tried
    chosen = manager(state(torch.zeros(500, dtype=torch.long), 0, needs_option=True))["option"]
    assert set(chosen.tolist()) == {NAV_0_2}
    # once 5 is as tried as 0 and 6, those three share the random choices and 4 gets none
    manager.update(**completed([NAV_0_2]))
    chosen = manager(state(torch.zeros(3000, dtype=torch.long), 0, needs_option=True))["option"]
    shares = torch.bincount(chosen, minlength=8)[[EXPLORE_0, NAV_0_1, NAV_0_2, TASK_0_KEY]] / 3000
    assert shares[1].item() == 0
    assert shares[[0, 2, 3]].tolist() == pytest.approx([1 / 3] * 3, abs=0.04)


def test_count_exploration_exploits_a_state_decided_in_often():
    registry = region_zero_registry()
    manager = TabularManager(registry, exploration="count", count_lambda=1.0, epsilon_min=0.0)
    manager.q_table[0, 0, TASK_0_KEY] = 1.0
    manager.update(**completed([NAV_0_1] * 30))  # epsilon of (0, 0): 0.995 * e^-30
    manager.q_table[0, 0, TASK_0_KEY] = 1.0  # the zero-return updates lowered only NAV_0_1
    chosen = manager(state(torch.zeros(200, dtype=torch.long), 0, needs_option=True))["option"]
    assert set(chosen.tolist()) == {TASK_0_KEY}
    # region 1 was never decided in: its choices are all exploring (its only option)
    chosen = manager(state(torch.zeros(50, dtype=torch.long), 1, needs_option=True))["option"]
    assert set(chosen.tolist()) == {1}


def test_counts_survive_a_state_dict_round_trip_and_old_states_load():
    manager = TabularManager(region_zero_registry(), exploration=Exploration.COUNT)
    manager.update(**completed([NAV_0_1, NAV_0_2]))
    manager.count_env_steps(11)
    restored = TabularManager(region_zero_registry(), exploration="count")
    restored.load_state_dict(manager.state_dict())
    assert torch.equal(restored.decision_counts, manager.decision_counts)
    assert restored.env_steps.item() == 11
    new = ("env_steps", "decision_counts")
    old = {k: v for k, v in manager.state_dict().items() if k not in new}
    fresh = TabularManager(region_zero_registry())
    fresh.load_state_dict(old)  # a state saved before the counts existed
    assert fresh.decision_counts.sum().item() == 0 and fresh.env_steps.item() == 0


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"exploration": "ucb"}, "exploration"),
        ({"epsilon_schedule": "minutes"}, "epsilon_schedule"),
        ({"count_lambda": -1.0}, "count_lambda"),
        ({"count_lambda": math.inf}, "count_lambda"),
    ],
)
def test_bad_exploration_settings_raise_naming_them(kwargs, name):
    with pytest.raises(ValueError, match=name):
        TabularManager(OptionRegistry(num_regions=1, capacity=1), **kwargs)
