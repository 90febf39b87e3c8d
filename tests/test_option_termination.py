"""OptionTermination and option_outcome: when options end and what the worker earns."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import Compose, InitTracker, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_hrl.envs import KeyDoorTreasureEnv, RegionCompression
from torchrl_hrl.modules import (
    OptionRegistry,
    OptionRewards,
    OptionTermination,
    option_outcome,
    option_state_primer,
)


def registry_with_options():
    """Option 0: navigation 0 -> 1; option 1: task (0, key); option 2: exploration of region 0."""
    registry = OptionRegistry(num_regions=4, capacity=16)
    registry.register_navigation(torch.tensor([0]), torch.tensor([1]))
    registry.register_task(torch.tensor([0]), torch.tensor([0]), torch.tensor([1]))
    registry.register_exploration(torch.tensor([0]))
    return registry


def transition(
    option,
    next_region,
    *,
    event=0,
    reward=None,
    steps=0,
    terminated=False,
    truncated=False,
    option_return=0.0,
):
    """One stored transition of a grid in region 0, stage 0, running ``option``."""
    reward = float(event > 0) if reward is None else reward

    def column(value, dtype=torch.long):
        return torch.tensor([value], dtype=dtype)

    flag = torch.tensor([[terminated or truncated]])
    return TensorDict(
        {
            "region": column(0),
            "stage": column(0),
            "option": column(option),
            "option_start_region": column(0),
            "option_start_stage": column(0),
            "option_steps": column(steps),
            "option_return": column(option_return, torch.float32),
            "next": {
                "region": column(next_region),
                "stage": column(int(event > 0)),
                "event": column(event),
                "reward": torch.tensor([[reward]]),
                "done": flag,
                "terminated": torch.tensor([[terminated]]),
            },
        },
        batch_size=[1],
    )


def run(td, registry=None, **kwargs):
    transform = OptionTermination(registry or registry_with_options(), **kwargs)
    nxt = transform(td)["next"]
    return (
        nxt["option_end"].item(),
        nxt["option_terminated"].item(),
        pytest.approx(nxt["worker_reward"].item()),
    )


def test_navigation_outcomes():
    assert run(transition(0, next_region=1)) == (True, True, 0.8)
    assert run(transition(0, next_region=2)) == (True, True, -0.1)
    assert run(transition(0, next_region=0)) == (False, False, 0.0)


def test_task_outcomes():
    assert run(transition(1, next_region=0, event=1)) == (True, True, 1.0)
    assert run(transition(1, next_region=3)) == (True, True, -0.1)
    # An event the option does not aim for ends it without a bonus.
    assert run(transition(0, next_region=0, event=1)) == (True, True, 0.0)


def test_exploration_options_earn_nothing():
    assert run(transition(2, next_region=1)) == (True, True, 0.0)


def test_step_limit_and_truncation_end_without_terminating():
    assert run(transition(0, next_region=0, steps=5)) == (True, False, 0.0)
    assert run(transition(0, next_region=0, steps=2), max_steps=3) == (True, False, 0.0)
    assert run(transition(0, next_region=0, steps=2), max_steps=4) == (False, False, 0.0)
    assert run(transition(0, next_region=0, truncated=True)) == (True, False, 0.0)
    # Region change at the step limit: the outcome counts, no bootstrap.
    assert run(transition(0, next_region=1, steps=5)) == (True, True, 0.8)


def test_goal_terminates():
    assert run(transition(0, next_region=0, event=3, terminated=True)) == (True, True, 0.0)


def test_step_penalty_is_added():
    assert run(transition(0, next_region=0, reward=-0.1)) == (False, False, -0.1)
    assert run(transition(0, next_region=1, reward=-0.1)) == (True, True, 0.7)
    assert run(transition(1, next_region=0, event=1, reward=0.9)) == (True, True, 0.9)


def test_configurable_bonuses():
    rewards = OptionRewards(success=2.0, wrong_region=-1.0, task_success=3.0)
    assert run(transition(0, next_region=1), rewards=rewards) == (True, True, 2.0)
    assert run(transition(0, next_region=3), rewards=rewards) == (True, True, -1.0)
    assert run(transition(1, next_region=0, event=1), rewards=rewards) == (True, True, 3.0)


def test_carried_state_is_copied_and_advanced():
    td = transition(1, next_region=0, event=1, steps=2, option_return=0.25)
    nxt = OptionTermination(registry_with_options(), gamma=0.5)(td)["next"]
    assert nxt["option"].item() == 1
    assert nxt["option_start_region"].item() == 0 and nxt["option_start_stage"].item() == 0
    assert nxt["option_steps"].item() == 3
    assert nxt["option_return"].item() == pytest.approx(0.25 + 0.5**2 * 1.0)


def test_every_transition_is_observed_by_the_registry():
    registry = registry_with_options()
    run(transition(0, next_region=2, event=1), registry)
    assert registry.navigation_id(torch.tensor(0), torch.tensor(2)) >= 0
    assert registry.exploration_id(torch.tensor(2)) >= 0
    assert registry.num_options == 5  # + explore 2, navigation 0 -> 2 (task (0, key) existed)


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


def option_env(batch_size, registry):
    return TransformedEnv(
        KeyDoorTreasureEnv(size=8, batch_size=batch_size, seed=0),
        Compose(
            RegionCompression(size=8, region_size=4),
            InitTracker(),
            option_state_primer(batch_size=batch_size),
            OptionTermination(registry),
        ),
    )


@pytest.mark.parametrize("batch_size", [(1,), (16,)])
def test_env_specs_hold_with_the_transform(batch_size):
    check_env_specs(option_env(batch_size, OptionRegistry(num_regions=4, capacity=64)))


def test_reset_starts_with_no_running_option():
    env = option_env((4,), OptionRegistry(num_regions=4, capacity=64))
    td = env.reset()
    assert td["option_end"].all() and not td["option_terminated"].any()
    assert not td["worker_reward"].any()
    assert (td["option_steps"] == 0).all()


def test_random_rollout_discovers_options_and_counts_steps():
    torch.manual_seed(0)
    registry = OptionRegistry(num_regions=4, capacity=64)
    rollout = option_env((8,), registry).rollout(40)
    assert registry.num_options > 4
    # Without a manager the option never restarts: steps grow by one per step.
    assert torch.equal(rollout["next", "option_steps"], torch.arange(1, 41).expand(8, 40))


@pytest.mark.parametrize("kwargs", [{"max_steps": 0}, {"gamma": 1.5}])
def test_bad_arguments_raise(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        OptionTermination(OptionRegistry(num_regions=1, capacity=1), **kwargs)
