"""WorkerReward and option_outcome: what a worker earns for the step its option took."""

import pytest
import torch
from tensordict import TensorDict

from torchrl_hrl.options import (
    OptionRegistry,
    OptionRewards,
    OptionTermination,
    WorkerReward,
    option_outcome,
)

EXPLORE_0, NAV_0_1, TASK_0_KEY = 0, 4, 5


def registry_with_options():
    """Exploration options 0..3, navigation 0 -> 1 (id 4), task (0, key) in stage 0 (id 5)."""
    registry = OptionRegistry(num_regions=4, capacity=16)
    registry.register_navigation(torch.tensor([0]), torch.tensor([1]))
    registry.register_task(torch.tensor([0]), torch.tensor([0]), torch.tensor([1]))
    assert registry.navigation_id(torch.tensor(0), torch.tensor(1)) == NAV_0_1
    assert registry.task_id(torch.tensor(0), torch.tensor(1)) == TASK_0_KEY
    return registry


def transition(option, next_region, *, event=0, reward=None, steps=0, terminated=False):
    """One env step of a grid in region 0, stage 0, running ``option`` since region 0.

    The env reward defaults to the task event's +1 (the env has no other reward by default).
    """
    reward = float(event > 0) if reward is None else reward

    def column(value, dtype=torch.long):
        return torch.tensor([value], dtype=dtype)

    return TensorDict(
        {
            "region": column(0),
            "stage": column(0),
            "option": column(option),
            "option_start_region": column(0),
            "option_start_stage": column(0),
            "option_steps": column(steps),
            "option_return": column(0.0, torch.float32),
            "next": {
                "region": column(next_region),
                "stage": column(int(event > 0)),
                "event": column(event),
                "reward": torch.tensor([[reward]]),
                "done": torch.tensor([[terminated]]),
                "terminated": torch.tensor([[terminated]]),
            },
        },
        batch_size=[1],
    )


def worker_reward(td, *, rewards=None, max_steps=6):
    """The worker reward of ``td`` after OptionTermination ended (or not) its option."""
    td = OptionTermination(option_max_steps=max_steps)(td)
    module = WorkerReward(
        registry_with_options(), **({} if rewards is None else {"rewards": rewards})
    )
    return pytest.approx(module(td)["next", "worker_reward"].item())


def test_navigation_outcomes():
    assert worker_reward(transition(NAV_0_1, next_region=1)) == 0.8  # success
    assert worker_reward(transition(NAV_0_1, next_region=2)) == -0.1  # wrong region
    assert worker_reward(transition(NAV_0_1, next_region=0)) == 0.0  # still running


def test_task_outcomes():
    # The event's +1 env reward is replaced by the task bonus, not added to it.
    assert worker_reward(transition(TASK_0_KEY, next_region=0, event=1)) == 1.0
    assert worker_reward(transition(TASK_0_KEY, next_region=3)) == -0.1
    # An event the option does not aim for ends it without a bonus.
    assert worker_reward(transition(NAV_0_1, next_region=0, event=1)) == 0.0


def test_exploration_options_earn_nothing():
    assert worker_reward(transition(EXPLORE_0, next_region=1)) == 0.0
    assert worker_reward(transition(EXPLORE_0, next_region=0, event=1)) == 0.0


def test_steps_that_do_not_end_the_option_earn_no_bonus():
    """The bonus follows ("next", "option_end"), even where the region changed."""
    td = transition(NAV_0_1, next_region=1)
    td["next", "option_end"] = torch.tensor([[False]])
    out = WorkerReward(registry_with_options())(td)
    assert out["next", "worker_reward"].item() == pytest.approx(0.0)


def test_step_limit_and_goal():
    # Timing out inside the start region: ended, but nothing achieved.
    assert worker_reward(transition(NAV_0_1, next_region=0, steps=5)) == 0.0
    assert worker_reward(transition(NAV_0_1, next_region=1, steps=5)) == 0.8
    goal = transition(NAV_0_1, next_region=0, event=3, terminated=True)
    assert worker_reward(goal) == 0.0


def test_bump_penalty_is_kept():
    assert worker_reward(transition(NAV_0_1, next_region=0, reward=-0.1)) == -0.1
    assert worker_reward(transition(NAV_0_1, next_region=1, reward=-0.1)) == 0.7


def test_the_task_pay_is_replaced_by_the_bonus_whatever_it_is():
    """The positive reward of an event step is the task's pay (1 on Key-Door-Treasure, 0 for a
    sub-goal reached again under ProgressReward, MiniGrid's 1 - 0.9 t / T at the goal): the
    task option's worker gets its bonus, never the bonus less the event count."""
    for pay in (1.0, 0.0, 0.7):
        reward = transition(TASK_0_KEY, next_region=0, event=1, reward=pay)
        assert worker_reward(reward) == pytest.approx(1.0)


def test_configurable_bonuses():
    rewards = OptionRewards(success=2.0, wrong_region=-1.0, task_success=3.0)
    assert worker_reward(transition(NAV_0_1, next_region=1), rewards=rewards) == 2.0
    assert worker_reward(transition(NAV_0_1, next_region=3), rewards=rewards) == -1.0
    assert worker_reward(transition(TASK_0_KEY, next_region=0, event=1), rewards=rewards) == 3.0


def test_a_hand_built_batch_of_any_shape():
    """[2, 2]: only the keys WorkerReward reads; a [*B, 1] reward in "next"."""
    batch = TensorDict(
        {
            "option": torch.tensor([[NAV_0_1, NAV_0_1], [TASK_0_KEY, EXPLORE_0]]),
            "option_start_region": torch.zeros(2, 2, dtype=torch.long),
            "next": {
                "region": torch.tensor([[0, 2], [0, 1]]),
                "event": torch.tensor([[0, 0], [1, 0]]),
                "reward": torch.tensor([[[-0.1], [0.0]], [[1.0], [-0.1]]]),
                "option_end": torch.tensor([[[False], [True]], [[True], [True]]]),
            },
        },
        [2, 2],
    )
    out = WorkerReward(registry_with_options())(batch)["next", "worker_reward"]
    assert out.shape == (2, 2, 1) and out.dtype == torch.float32
    torch.testing.assert_close(out, torch.tensor([[[-0.1], [-0.1]], [[1.0], [-0.1]]]))


def test_set_keys_renames_what_it_reads_and_writes():
    module = WorkerReward(registry_with_options()).set_keys(
        worker_reward="skill_reward", option="skill"
    )
    assert "skill" in module.in_keys and module.out_keys == [("next", "skill_reward")]
    td = OptionTermination()(transition(NAV_0_1, next_region=1))
    td.rename_key_("option", "skill")
    nxt = module(td)["next"]
    assert nxt["skill_reward"].item() == pytest.approx(0.8)
    assert "worker_reward" not in nxt.keys()


def test_set_keys_rejects_unknown_names():
    with pytest.raises(ValueError, match=r"\['bogus'\].*accepted: \[.*'worker_reward'"):
        WorkerReward(registry_with_options()).set_keys(bogus="x")


def test_option_outcome_is_zero_where_not_ended_and_broadcasts():
    bonus = option_outcome(
        kind=torch.tensor([1, 2, 0]),
        target=torch.tensor([1, 1, -1]),
        start_region=torch.tensor(0),
        next_region=torch.tensor([[1], [2]]),
        event=torch.tensor(0),
        ended=torch.tensor([[True], [False]]),
    )
    assert bonus.dtype == torch.float32
    assert torch.allclose(bonus, torch.tensor([[0.8, -0.1, 0.0], [0.0, 0.0, 0.0]]))
