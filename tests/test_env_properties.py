"""Property-based tests (hypothesis) on random action sequences."""

from __future__ import annotations

import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from kdt_layouts import step
from tensordict import TensorDictBase
from torchrl.envs import GymEnv
from torchrl.envs.utils import step_mdp

from torchrl_hrl.envs.kdt import Action, KeyDoorTreasureEnv, KeyDoorTreasureGymEnv

SETTINGS = settings(max_examples=25, deadline=None)
actions = st.lists(st.integers(0, len(Action) - 1), min_size=1, max_size=250)
configs = st.fixed_dictionaries(
    {
        "size": st.sampled_from([5, 6, 8, 11]),
        "slip": st.sampled_from([0.0, 0.2, 1.0]),
        "interaction": st.sampled_from(["contact", "explicit"]),
        "layout": st.sampled_from(["per_run", "per_episode"]),
        "max_steps": st.sampled_from([15, 300]),
    }
)
seeds = st.integers(0, 2**31 - 1)
OBSERVED = ("position", "has_key", "door_open", "stage")


@SETTINGS
@given(config=configs, seed=seeds, sequence=actions)
def test_agent_never_inside_a_wall_or_closed_door_and_returns_at_most_three(config, seed, sequence):
    env = KeyDoorTreasureEnv(batch_size=(8,), seed=seed, **config)
    dyn = env.dynamics
    td = env.reset()
    episode_return = torch.zeros(8)
    for action in sequence:
        td["action"] = torch.full((8,), action % env.config.num_actions)
        transition = env.step(td)
        nxt = transition["next"]  # checked against the layout before any per-episode redraw
        x, y = nxt["position"].unbind(-1)
        in_door = (x == dyn.wall_col) & (y == dyn.door_row)
        assert not dyn.is_wall(x, y).any()
        assert not (in_door & ~nxt["door_open"]).any()
        assert not (nxt["door_open"] & ~nxt["has_key"]).any()
        assert torch.equal(nxt["stage"], nxt["has_key"].long() + nxt["door_open"].long())
        episode_return += nxt["reward"].squeeze(-1)
        assert (episode_return <= 3).all()
        episode_return.masked_fill_(nxt["done"].squeeze(-1), 0.0)
        td = env.maybe_reset(step_mdp(transition))


def assert_same_transition(batched: TensorDictBase, other: TensorDictBase) -> None:
    for key in (*OBSERVED, "reward", "terminated", "truncated"):
        mine, theirs = batched[key][0], other[key]
        assert torch.equal(mine.to(theirs.dtype).reshape(theirs.shape), theirs), key


@SETTINGS
@given(config=configs, seed=seeds, sequence=actions)
def test_batched_and_gymnasium_envs_agree_step_by_step(config, seed, sequence):
    batched = KeyDoorTreasureEnv(batch_size=(1,), seed=seed, **config)
    gym_env = KeyDoorTreasureGymEnv(**config)
    obs, _ = gym_env.reset(seed=seed)
    assert torch.equal(batched.reset()["position"][0], torch.as_tensor(obs["position"]))
    for action in sequence:
        action = action % batched.config.num_actions
        nxt = step(batched, action)
        obs, reward, terminated, truncated, _ = gym_env.step(action)
        assert nxt["position"][0].tolist() == obs["position"].tolist()
        assert (nxt["has_key"].item(), nxt["door_open"].item()) == (
            bool(obs["has_key"]),
            bool(obs["door_open"]),
        )
        assert nxt["stage"].item() == obs["stage"] and nxt["reward"].item() == reward
        assert (nxt["terminated"].item(), nxt["truncated"].item()) == (terminated, truncated)
        if terminated or truncated:
            batched.reset()
            gym_env.reset()


@settings(max_examples=10, deadline=None)
@given(seed=seeds, sequence=actions)
def test_batched_env_and_torchrl_gym_env_agree(seed, sequence):
    batched = KeyDoorTreasureEnv(size=8, batch_size=(1,), seed=seed)
    wrapped = GymEnv("torchrl_hrl/KeyDoorTreasure-8x8-v0", categorical_action_encoding=True)
    td, wrapped_td = batched.reset(), wrapped.reset(seed=seed)
    for key in OBSERVED:
        assert torch.equal(td[key][0].to(wrapped_td[key].dtype), wrapped_td[key]), key
    for action in sequence:
        td["action"] = torch.tensor([action % 4])
        wrapped_td["action"] = torch.tensor(action % 4)
        transition, td = batched.step_and_maybe_reset(td)
        wrapped_transition, wrapped_td = wrapped.step_and_maybe_reset(wrapped_td)
        assert_same_transition(transition["next"], wrapped_transition["next"])
