"""Bad input to the Key-Door-Treasure envs stops with one clear error (issue 11).

Both front ends (the TorchRL ``KeyDoorTreasureEnv`` and the gymnasium ``KeyDoorTreasureGymEnv``)
refuse actions outside ``[0, num_actions)`` and non-integer actions, and refuse to step a grid
whose episode finished until it is reset; rollouts and collectors, which reset done grids
before stepping them, never see the error.
"""

from __future__ import annotations

import re

import gymnasium as gym
import numpy as np
import pytest
import torch
from kdt_layouts import set_layout
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs.utils import RandomPolicy, check_env_specs

import torchrl_hrl  # noqa: F401  (registers the gymnasium ids)
from torchrl_hrl.envs.kdt import Action, KeyDoorTreasureEnv, KeyDoorTreasureGymEnv
from torchrl_hrl.envs.kdt.dynamics import KeyDoorTreasureDynamics

INTERACTIONS = ("contact", "explicit")
NUM_ACTIONS = {"contact": 4, "explicit": 6}
# size 5 has one layout family: wall column 2; from (3, 2) in the right room SOUTH is the goal
NEXT_TO_GOAL = {"wall_col": 2, "door_row": 1, "key": (1, 3), "agent": (3, 2)}


def range_text(interaction: str) -> str:
    return re.escape(f"[0, {NUM_ACTIONS[interaction]}) (interaction={interaction!r})")


def action_td(env: KeyDoorTreasureEnv, action) -> TensorDict:
    td = env.reset()
    td["action"] = torch.as_tensor(action)
    return td


def state(env) -> dict[str, torch.Tensor]:
    return {k: v for k, v in env.dynamics.state_dict().items() if k != "generator"}


def assert_unchanged(before: dict[str, torch.Tensor], env) -> None:
    after = state(env)
    assert all(torch.equal(before[name], after[name]) for name in before)


def env_next_to_goal(batch: int = 1, **kwargs) -> KeyDoorTreasureEnv:
    env = KeyDoorTreasureEnv(size=5, batch_size=(batch,), slip=0.0, seed=0, **kwargs)
    env.reset()
    set_layout(env.dynamics, **NEXT_TO_GOAL)
    return env


# ------------------------------------------------------------------ TorchRL env: actions
@pytest.mark.parametrize("interaction", INTERACTIONS)
@pytest.mark.parametrize("offset", [-1, 0, 1], ids=["-1", "num_actions", "num_actions+1"])
def test_out_of_range_action_is_refused_naming_value_grid_and_range(interaction, offset):
    env = KeyDoorTreasureEnv(size=8, batch_size=(4,), interaction=interaction, seed=0)
    bad = -1 if offset == -1 else NUM_ACTIONS[interaction] + offset
    td = action_td(env, [0, bad, 1, 2])
    before = state(env)
    message = rf"^action must be in {range_text(interaction)}; got \[{bad}\] at grid\(s\) \[1\]$"
    with pytest.raises(ValueError, match=message):
        env.step(td)
    assert_unchanged(before, env)  # nothing advanced, not even the grids with good actions


@pytest.mark.parametrize("value", [1.0, 1.5])
def test_float_action_is_refused_even_when_whole(value):
    env = KeyDoorTreasureEnv(size=8, batch_size=(2,), seed=0)
    td = action_td(env, torch.tensor([value, 0.0]))
    before = state(env)
    with pytest.raises(TypeError, match=r"^action must be an integer tensor") as info:
        env.step(td)
    message = str(info.value)
    assert "torch.float32" in message and f"[{value}, 0.0]" in message, message
    assert range_text("contact").replace("\\", "") in message
    assert_unchanged(before, env)


@pytest.mark.parametrize(
    "action, dtype_name",
    [(torch.tensor([True, False]), "torch.bool"), (torch.tensor([1 + 0j, 0j]), "torch.complex64")],
)
def test_bool_and_complex_actions_are_refused(action, dtype_name):
    env = KeyDoorTreasureEnv(size=8, batch_size=(2,), seed=0)
    with pytest.raises(TypeError, match=rf"got dtype {dtype_name}, values \["):
        env.step(action_td(env, action))


def test_unbatched_env_refuses_bad_actions_too():
    env = KeyDoorTreasureEnv(size=8, batch_size=(), seed=0)
    with pytest.raises(ValueError, match=r"got \[5\] at grid\(s\) \[0\]$"):
        env.step(action_td(env, torch.tensor(5)))
    with pytest.raises(TypeError, match=r"got dtype torch.float32, values \[1.0\]$"):
        env.step(action_td(env, torch.tensor(1.0)))


def test_long_lists_of_bad_values_are_cut_short():
    env = KeyDoorTreasureEnv(size=8, batch_size=(100,), seed=0)
    with pytest.raises(ValueError, match=r"got \[7, 7, 7, 7, 7, 7, 7, 7, \.\.\. \(100 in all\)\]"):
        env.step(action_td(env, torch.full((100,), 7)))


@pytest.mark.parametrize(
    "dtype",
    [torch.int8, torch.int16, torch.int32, torch.int64, torch.uint8, torch.uint16, torch.uint64],
    ids=str,
)
def test_integer_actions_of_any_dtype_step_alike(dtype):
    actions = torch.randint(4, (30, 8), generator=torch.Generator().manual_seed(0))

    def play(dtype: torch.dtype) -> torch.Tensor:
        env = KeyDoorTreasureEnv(size=8, batch_size=(8,), max_steps=1000, seed=0)
        td, positions = env.reset(), []
        for action in actions:
            td["action"] = action.to(dtype)
            positions.append(env.step(td)["next", "position"])
        return torch.stack(positions)

    assert torch.equal(play(dtype), play(torch.int64))


def test_explicit_interaction_accepts_pickup_and_toggle():
    env = KeyDoorTreasureEnv(size=8, batch_size=(2,), interaction="explicit", seed=0)
    out = env.step(action_td(env, [Action.PICKUP, Action.TOGGLE]))
    assert out["next", "elapsed_steps"].tolist() == [1, 1]
    contact = KeyDoorTreasureEnv(size=8, batch_size=(2,), seed=0)
    with pytest.raises(ValueError, match=r"got \[4, 5\] at grid\(s\) \[0, 1\]"):
        contact.step(action_td(contact, [Action.PICKUP, Action.TOGGLE]))


@pytest.mark.parametrize("interaction", INTERACTIONS)
def test_random_actions_pass(interaction):
    env = KeyDoorTreasureEnv(size=8, batch_size=(16,), interaction=interaction, seed=0)
    check_env_specs(env, seed=0)
    td = env.reset()
    for _ in range(5):
        td = env.rand_step(td)
    assert (td["next", "elapsed_steps"] == 5).all()


# ------------------------------------------------------------------ TorchRL env: finished episodes
def test_stepping_after_the_goal_without_reset_is_refused():
    env = env_next_to_goal(batch=3)
    td = TensorDict({"action": torch.tensor([Action.SOUTH, Action.WEST, Action.WEST])}, [3])
    out = env.step(td)["next"]
    assert out["terminated"].squeeze(-1).tolist() == [True, False, False]
    assert out["reward"][0].item() == 1.0
    before = state(env)
    td["action"] = torch.tensor([Action.EAST, Action.EAST, Action.EAST])  # grid 0 stays put
    message = r"^grid\(s\) \[0\] finished their episode at step\(s\) \[1\] and were not reset"
    with pytest.raises(RuntimeError, match=message):
        env.step(td)  # the old code paid grid 0 +1 for standing on the goal, at every step
    assert_unchanged(before, env)
    td = env.reset(td.set("_reset", torch.tensor([[True], [False], [False]])))
    out = env.step(td.set("action", torch.tensor([Action.EAST] * 3)))["next"]
    assert out["elapsed_steps"].tolist() == [1, 2, 2] and out["reward"].sum().item() == 0.0


def test_stepping_after_truncation_without_reset_is_refused():
    env = KeyDoorTreasureEnv(size=8, batch_size=(2,), max_steps=2, seed=0)
    env.reset()
    env.dynamics.step_count[1] = 1  # grid 1 truncates one step before grid 0
    td = TensorDict({"action": torch.tensor([0, 0])}, [2])
    assert env.step(td)["next", "truncated"].squeeze(-1).tolist() == [False, True]
    with pytest.raises(RuntimeError, match=r"^grid\(s\) \[1\] finished .* at step\(s\) \[2\]"):
        env.step(td)


def test_a_state_rewritten_by_hand_is_judged_by_its_tensors():
    env = env_next_to_goal()
    env.step(TensorDict({"action": torch.tensor([Action.SOUTH])}, [1]))
    assert env.dynamics.finished.tolist() == [True]
    set_layout(env.dynamics, **NEXT_TO_GOAL)  # a new episode written by hand, no reset
    out = env.step(TensorDict({"action": torch.tensor([Action.SOUTH])}, [1]))["next"]
    assert out["terminated"].item() and out["elapsed_steps"].item() == 1


def test_finished_grids_survive_a_checkpoint():
    env = env_next_to_goal(batch=2)
    env.step(TensorDict({"action": torch.tensor([Action.SOUTH, Action.WEST])}, [2]))
    saved = env.dynamics.state_dict()
    restored = KeyDoorTreasureDynamics(env.config, num_grids=2)
    restored.load_state_dict(saved)
    assert restored.finished.tolist() == [True, False]
    with pytest.raises(RuntimeError, match=r"^grid\(s\) \[0\] finished"):
        restored.check_step(torch.tensor([0, 0]))


@pytest.mark.parametrize("interaction", INTERACTIONS)
def test_rollout_without_break_resets_done_grids_before_stepping(interaction):
    torch.manual_seed(0)  # the rollout's random actions come from the global generator
    env = KeyDoorTreasureEnv(
        size=5, batch_size=(64,), slip=0.0, max_steps=20, interaction=interaction, seed=0
    )
    rollout = env.rollout(100, break_when_any_done=False)
    assert rollout["next", "terminated"].any() and rollout["next", "truncated"].any()
    assert rollout["next", "elapsed_steps"].max() == 20


def test_rollout_that_breaks_on_done_then_continues_unreset_is_refused():
    env = KeyDoorTreasureEnv(size=8, batch_size=(4,), max_steps=3, seed=0)
    rollout = env.rollout(10)  # stops at the first done
    assert rollout.shape == (4, 3)
    td = rollout[:, -1]["next"].clone().set("action", torch.zeros(4, dtype=torch.long))
    with pytest.raises(RuntimeError, match=r"^grid\(s\) \[0, 1, 2, 3\] finished"):
        env.step(td)


def test_collector_with_auto_reset_never_trips_the_check():
    env = KeyDoorTreasureEnv(size=5, batch_size=(16,), max_steps=5, seed=0)
    collector = Collector(
        env, RandomPolicy(env.action_spec), frames_per_batch=16 * 10, total_frames=16 * 40
    )
    dones = 0
    for batch in collector:
        dones += int(batch["next", "done"].sum())
    collector.shutdown()
    assert dones >= 16 * 40 // 5


# ------------------------------------------------------------------ gymnasium front end
@pytest.mark.parametrize("interaction", INTERACTIONS)
@pytest.mark.parametrize("offset", [-1, 0, 1], ids=["-1", "num_actions", "num_actions+1"])
def test_gym_out_of_range_action_is_refused_naming_value_and_range(interaction, offset):
    env = KeyDoorTreasureGymEnv(size=8, interaction=interaction)
    env.reset(seed=0)
    bad = -1 if offset == -1 else NUM_ACTIONS[interaction] + offset
    with pytest.raises(
        ValueError, match=rf"^action must be in {range_text(interaction)}; got {bad}$"
    ):
        env.step(bad)
    with pytest.raises(ValueError, match=rf"; got {bad}$"):
        env.step(np.int64(bad))


@pytest.mark.parametrize(
    "action, shown",
    [
        (1.0, "1.0 of type float"),
        (1.5, "1.5 of type float"),
        (np.float32(1.0), "of type float32"),
        (True, "True of type bool"),
        (np.bool_(False), "of type bool"),
        (1 + 0j, "(1+0j) of type complex"),
        (np.array([1]), "array([1]) of type ndarray"),
    ],
    ids=repr,
)
def test_gym_non_integer_action_is_refused_naming_it(action, shown):
    env = KeyDoorTreasureGymEnv(size=8)
    env.reset(seed=0)
    with pytest.raises(TypeError, match=rf"^action must be an integer in {range_text('contact')}"):
        env.step(action)
    with pytest.raises(TypeError, match=re.escape(shown)):
        env.step(action)
    assert env.dynamics.step_count.item() == 0


@pytest.mark.parametrize(
    "action", [2, np.int8(2), np.uint8(2), np.int64(2), np.array(2), torch.tensor(2)], ids=repr
)
def test_gym_integer_actions_are_accepted(action):
    env = KeyDoorTreasureGymEnv(size=8, slip=0.0)
    env.reset(seed=0)
    reference = KeyDoorTreasureGymEnv(size=8, slip=0.0)
    reference.reset(seed=0)
    assert (env.step(action)[0]["position"] == reference.step(2)[0]["position"]).all()


def test_gym_explicit_interaction_accepts_pickup_and_toggle():
    env = KeyDoorTreasureGymEnv(size=8, interaction="explicit")
    env.reset(seed=0)
    env.step(Action.PICKUP)
    env.step(np.int64(Action.TOGGLE))
    assert env.dynamics.step_count.item() == 2


@pytest.mark.parametrize("make", ["class", "gym.make"])
def test_gym_stepping_after_the_goal_without_reset_is_refused(make):
    if make == "class":
        env = KeyDoorTreasureGymEnv(size=5, slip=0.0)
    else:
        env = gym.make("torchrl_hrl/KeyDoorTreasure-v0", size=5, slip=0.0)
    env.reset(seed=0)
    set_layout(env.unwrapped.dynamics, **NEXT_TO_GOAL)
    _, reward, terminated, truncated, _ = env.step(Action.SOUTH)
    assert (reward, terminated, truncated) == (1.0, True, False)
    message = r"^the episode finished at step 1 \(terminated\) and was not reset since"
    with pytest.raises(RuntimeError, match=message):
        env.step(Action.EAST)  # the old code paid +1 for standing on the goal
    env.reset()
    assert env.step(Action.NORTH)[2] is False


def test_gym_stepping_after_truncation_without_reset_is_refused():
    env = KeyDoorTreasureGymEnv(size=8, max_steps=3)
    env.reset(seed=0)
    for _ in range(3):
        *_, truncated, _ = env.step(0)
    assert truncated
    with pytest.raises(RuntimeError, match=r"^the episode finished at step 3 \(truncated\)"):
        env.step(0)
    env.reset()
    env.step(0)
