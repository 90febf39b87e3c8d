"""OptionTermination: when options end, the option state it advances, its keys and env stacks."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import Compose, InitTracker, ParallelEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_hrl.compression import RegionCompression
from torchrl_hrl.envs.kdt import KeyDoorTreasureEnv
from torchrl_hrl.options import OptionTermination, option_state_primer

OPTION_STATE = ["option", "option_start_region", "option_start_stage", "option_steps"]
OPTION_STATE += ["option_return"]


def transition(
    next_region,
    *,
    option=4,
    event=0,
    reward=None,
    steps=0,
    terminated=False,
    truncated=False,
    option_return=0.0,
):
    """One stored transition of a grid in region 0, stage 0, running ``option`` since region 0.

    The transform reads no registry, so ``option`` is only carried along.
    """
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


def run(td, **kwargs):
    """(option_end, option_terminated) that OptionTermination writes for ``td``."""
    nxt = OptionTermination(**kwargs)(td)["next"]
    return nxt["option_end"].item(), nxt["option_terminated"].item()


def test_a_region_change_or_a_task_event_ends_the_option_by_its_outcome():
    assert run(transition(next_region=1)) == (True, True)
    assert run(transition(next_region=2)) == (True, True)
    assert run(transition(next_region=0, event=1)) == (True, True)
    assert run(transition(next_region=0)) == (False, False)


def test_step_limit_and_truncation_end_without_terminating():
    assert run(transition(next_region=0, steps=5)) == (True, False)
    assert run(transition(next_region=0, steps=2), option_max_steps=3) == (True, False)
    assert run(transition(next_region=0, steps=2), option_max_steps=4) == (False, False)
    assert run(transition(next_region=0, truncated=True)) == (True, False)
    # Region change at the step limit: the outcome counts, no bootstrap.
    assert run(transition(next_region=1, steps=5)) == (True, True)


def test_goal_terminates():
    assert run(transition(next_region=0, event=3, terminated=True)) == (True, True)
    assert run(transition(next_region=0, terminated=True)) == (True, True)


def test_carried_state_is_copied_and_advanced():
    td = transition(next_region=0, option=6, event=1, steps=2, option_return=0.25)
    nxt = OptionTermination(gamma=0.5)(td)["next"]
    assert nxt["option"].item() == 6
    assert nxt["option_start_region"].item() == 0 and nxt["option_start_stage"].item() == 0
    assert nxt["option_steps"].item() == 3
    assert nxt["option_return"].item() == pytest.approx(0.25 + 0.5**2 * 1.0)


def test_writes_only_the_option_state_and_end_flags():
    """No worker reward and no discovery: those need the registry and run on the learner."""
    td = transition(next_region=1, event=1)
    before = set(td.keys(include_nested=True))
    out = OptionTermination()(td)
    written = set(out.keys(include_nested=True)) - before
    assert written == {("next", key) for key in [*OPTION_STATE, "option_end", "option_terminated"]}
    assert ("next", "worker_reward") not in out.keys(include_nested=True)


def test_set_keys_renames_what_it_reads_and_writes():
    transform = OptionTermination().set_keys(
        region="abstract_state", option_end="skill_end", option="skill"
    )
    assert "abstract_state" in transform.in_keys and "skill" in transform.in_keys
    assert {"skill", "skill_end"} <= set(transform.out_keys)
    assert not {"region", "option", "option_end"} & set(transform.in_keys + transform.out_keys)
    td = transition(next_region=1, option=5)
    td.rename_key_("region", "abstract_state")
    td.rename_key_(("next", "region"), ("next", "abstract_state"))
    td.rename_key_("option", "skill")
    nxt = transform(td)["next"]
    assert nxt["skill_end"].item() and nxt["option_terminated"].item()
    assert nxt["skill"].item() == 5 and nxt["option_steps"].item() == 1
    assert "option_end" not in nxt.keys() and "option" not in nxt.keys()


def test_set_keys_renames_the_spec_and_reset_outputs():
    env = TransformedEnv(
        KeyDoorTreasureEnv(size=8, batch_size=(2,), seed=0),
        Compose(
            RegionCompression(size=8, region_size=4),
            InitTracker(),
            option_state_primer(batch_size=(2,)),
            OptionTermination().set_keys(option_end="skill_end"),
        ),
    )
    assert "skill_end" in env.observation_spec.keys()
    assert "option_end" not in env.observation_spec.keys()
    assert env.reset()["skill_end"].all()
    assert env.rand_step(env.reset())["next", "skill_end"].shape == (2, 1)


def test_set_keys_rejects_unknown_names():
    with pytest.raises(ValueError, match=r"\['bogus'\].*accepted: \[.*'option_end'"):
        OptionTermination().set_keys(bogus="x")


def option_env(batch_size):
    return TransformedEnv(
        KeyDoorTreasureEnv(size=8, batch_size=batch_size, seed=0),
        Compose(
            RegionCompression(size=8, region_size=4),
            InitTracker(),
            option_state_primer(batch_size=batch_size),
            OptionTermination(),
        ),
    )


def make_parallel_sub_env():
    """Top-level factory of one ParallelEnv worker's stack (picklable for spawned processes)."""
    return option_env((4,))


@pytest.mark.parametrize("batch_size", [(1,), (16,)])
def test_env_specs_hold_with_the_transform(batch_size):
    check_env_specs(option_env(batch_size))


def test_reset_starts_with_no_running_option():
    td = option_env((4,)).reset()
    assert td["option_end"].all() and not td["option_terminated"].any()
    assert "worker_reward" not in td.keys()
    assert (td["option_steps"] == 0).all()


def test_random_rollout_counts_steps_and_ends_options():
    torch.manual_seed(0)
    rollout = option_env((8,)).rollout(40)
    # Without a manager the option never restarts: steps grow by one per step.
    assert torch.equal(rollout["next", "option_steps"], torch.arange(1, 41).expand(8, 40))
    moved = rollout["next", "region"] != rollout["region"]
    outcome = moved | (rollout["next", "event"] > 0) | rollout["next", "terminated"].squeeze(-1)
    step_limit = torch.arange(40).expand(8, 40) >= 5  # the sixth step of the option and later
    done = rollout["next", "done"].squeeze(-1)
    assert moved.any() and not step_limit.all()
    assert torch.equal(rollout["next", "option_end"].squeeze(-1), outcome | done | step_limit)
    assert torch.equal(rollout["next", "option_terminated"].squeeze(-1), outcome)


def test_runs_in_parallel_sub_processes():
    """No registry in the transform: the env stack runs in ParallelEnv workers."""
    env = ParallelEnv(2, make_parallel_sub_env)
    try:
        rollout = env.rollout(8)
    finally:
        env.close()
    assert rollout.batch_size == (2, 4, 8)
    assert rollout["next", "option_end"].shape == (2, 4, 8, 1)
    assert rollout["next", "option_end"].dtype == torch.bool
    assert torch.equal(rollout["next", "option_steps"], torch.arange(1, 9).expand(2, 4, 8))


@pytest.mark.parametrize("kwargs", [{"option_max_steps": 0}, {"gamma": 1.5}])
def test_bad_arguments_raise(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        OptionTermination(**kwargs)
