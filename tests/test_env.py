"""The batched env as a TorchRL EnvBase: specs, partial resets, seeding, layout options, errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from kdt_layouts import hand_built_env, step
from tensordict import TensorDict
from torchrl.envs import Compose, InitTracker, RewardSum, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_hrl.compression import RegionCompression
from torchrl_hrl.envs import EnvRowIndex
from torchrl_hrl.envs.kdt import Action, KeyDoorTreasureEnv

LAYOUT_TENSORS = ("wall_col", "door_row", "key_x", "key_y")
STATE_TENSORS = (*LAYOUT_TENSORS, "start_x", "start_y", "x", "y", "has_key", "door_open")
STATE_TENSORS += ("step_count", "event")


def snapshot(env: KeyDoorTreasureEnv, names=STATE_TENSORS) -> dict[str, torch.Tensor]:
    return {name: getattr(env.dynamics, name).clone() for name in names}


def layouts(env: KeyDoorTreasureEnv) -> torch.Tensor:
    """Long ``[B, 4]``: wall column, door row, key x, key y of every grid."""
    return torch.stack([getattr(env.dynamics, name) for name in LAYOUT_TENSORS], dim=-1)


def random_actions(env: KeyDoorTreasureEnv, steps: int, seed: int) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    return torch.randint(env.config.num_actions, (steps, *env.batch_size), generator=generator)


def play(
    env: KeyDoorTreasureEnv, actions: torch.Tensor, td: TensorDict | None = None
) -> TensorDict:
    """Steps from ``td`` (a fresh reset if None) with auto-reset; returns the transitions."""
    td = env.reset() if td is None else td
    transitions = []
    for action in actions:
        td["action"] = action
        transition, td = env.step_and_maybe_reset(td)
        transitions.append(transition.clone())
    return torch.stack(transitions, dim=len(env.batch_size))


# ------------------------------------------------------------------------------- specs
@pytest.mark.parametrize("interaction", ["contact", "explicit"])
@pytest.mark.parametrize("compressed", [False, True])
@pytest.mark.parametrize("batch_size", [(), (1,), (256,)])
def test_check_env_specs(batch_size, compressed, interaction):
    env = KeyDoorTreasureEnv(size=8, batch_size=batch_size, interaction=interaction, seed=0)
    if compressed:
        env = TransformedEnv(env, RegionCompression(size=8, region_size=4))
    check_env_specs(env, seed=1)
    td = env.reset()
    assert td["position"].shape == (*batch_size, 2) and td["position"].dtype == torch.long
    assert td["stage"].shape == batch_size and td["done"].shape == (*batch_size, 1)
    if compressed:
        assert td["region"].shape == batch_size and td["local_cell"].shape == batch_size


def test_unbatched_specs_have_no_batch_dimension():
    env = KeyDoorTreasureEnv(size=8, batch_size=(), seed=0)
    shapes = {key: env.full_observation_spec[key].shape for key in env.full_observation_spec.keys()}
    assert shapes == {
        "position": (2,),
        "has_key": (),
        "door_open": (),
        "stage": (),
        "elapsed_steps": (),
        "event": (),
        "optimal_steps": (),
        "world": (),
    }
    assert env.full_reward_spec["reward"].shape == (1,)
    assert env.full_action_spec["action"].shape == ()
    assert all(spec.shape == (1,) for spec in env.full_done_spec.values())


def test_unbatched_env_plays_like_one_grid_of_a_batch():
    """``batch_size=()`` steps the same single grid as ``(1,)``: same draws, no batch dim."""
    unbatched = KeyDoorTreasureEnv(size=8, batch_size=(), max_steps=30, seed=3)
    batched = KeyDoorTreasureEnv(size=8, batch_size=(1,), max_steps=30, seed=3)
    actions = random_actions(batched, 100, seed=0)
    one = play(unbatched, actions[:, 0])
    assert one["next", "position"].shape == (100, 2)
    assert (one == play(batched, actions)[0]).all()
    assert torch.equal(unbatched.optimal_steps(), batched.optimal_steps()[0])
    assert unbatched.render() == batched.render()
    assert unbatched.render(mode="rgb_array").shape == (8 * 16, 8 * 16, 3)


def test_unbatched_rollout_and_reset_mask():
    env = KeyDoorTreasureEnv(size=8, batch_size=(), seed=0)
    rollout = env.rollout(20, break_when_any_done=False)
    assert rollout.batch_size == (20,) and rollout["next", "elapsed_steps"][-1] == 20
    td = rollout[-1]["next"].clone()
    td["_reset"] = torch.tensor([False])
    kept = env.reset(td)
    assert kept["elapsed_steps"] == 20 and torch.equal(kept["position"], td["position"])
    td["_reset"] = torch.tensor([True])
    assert env.reset(td)["elapsed_steps"] == 0


@pytest.mark.parametrize("batch_size", [(), (4,)])
def test_torchrl_counting_transforms_do_not_collide_with_env_keys(batch_size):
    """``StepCounter`` writes ``step_count``; the env's own counter is ``elapsed_steps``."""
    base = KeyDoorTreasureEnv(size=8, batch_size=batch_size, max_steps=10, seed=0)
    ours = {key: (spec.shape, spec.dtype) for key, spec in base.full_observation_spec.items()}
    env = TransformedEnv(base, Compose(StepCounter(), RewardSum(), InitTracker()))
    check_env_specs(env, seed=1)
    rollout = env.rollout(25, break_when_any_done=False)
    nxt = rollout["next"]
    for key, (shape, dtype) in ours.items():
        assert env.full_observation_spec[key].shape == shape, key
        assert nxt[key].shape == (*batch_size, 25, *shape[len(batch_size) :]), key
        assert nxt[key].dtype == dtype, key
    for key in ("step_count", "episode_reward", "is_init"):
        assert nxt[key].shape == (*batch_size, 25, 1), key
    # both counters count the same steps: the env truncates at 10, StepCounter resets with it
    assert torch.equal(nxt["step_count"].squeeze(-1), nxt["elapsed_steps"])


def test_rollout_shapes_and_observation_consistency():
    env = KeyDoorTreasureEnv(size=8, batch_size=(32,), seed=0)
    rollout = env.rollout(50, break_when_any_done=False)
    assert rollout.batch_size == (32, 50)
    nxt = rollout["next"]
    assert torch.equal(nxt["stage"], nxt["has_key"].long() + nxt["door_open"].long())
    assert not (nxt["door_open"] & ~nxt["has_key"]).any(), "the door opens only with the key"
    assert ((nxt["event"] > 0).float() == nxt["reward"].squeeze(-1)).all()
    assert (nxt["elapsed_steps"] >= 1).all()


# ------------------------------------------------------------------------------- resets
@pytest.mark.parametrize("layout", ["per_run", "per_episode"])
def test_partial_reset_touches_only_masked_grids(layout):
    env = KeyDoorTreasureEnv(size=8, batch_size=(6,), layout=layout, seed=2)
    env.reset()
    for action in random_actions(env, 5, seed=0):
        current = step(env, action)
    before = snapshot(env)
    mask = torch.tensor([True, False, False, True, False, True])
    current["_reset"] = mask.unsqueeze(-1)
    td = env.reset(current)
    after = snapshot(env)
    for name in STATE_TENSORS:
        assert torch.equal(after[name][~mask], before[name][~mask]), name
    assert (after["step_count"][mask] == 0).all()
    assert not after["has_key"][mask].any() and not after["door_open"][mask].any()
    assert torch.equal(td["elapsed_steps"], after["step_count"])
    assert torch.equal(td["position"], torch.stack((after["x"], after["y"]), -1))
    assert torch.equal(td["optimal_steps"], env.optimal_steps())


def test_auto_reset_restarts_only_finished_grids():
    env = KeyDoorTreasureEnv(size=5, batch_size=(2,), slip=0.0, max_steps=3, seed=0)
    td = env.reset()
    env.dynamics.step_count[1] = 2  # grid 1 truncates one step before grid 0
    transitions = play(env, torch.full((3, 2), Action.NORTH), td)
    counts = transitions["next", "elapsed_steps"]
    assert counts[0].tolist() == [1, 2, 3]
    assert counts[1].tolist() == [3, 1, 2], "grid 1 restarts after its truncation"
    assert transitions["next", "truncated"].squeeze(-1).tolist() == [
        [False, False, True],
        [True, False, False],
    ]


# ------------------------------------------------------------------------------- seeding
@pytest.mark.parametrize("interaction", ["contact", "explicit"])
def test_same_seed_same_trajectories(interaction):
    def trajectories(seed: int) -> TensorDict:
        env = KeyDoorTreasureEnv(size=8, batch_size=(16,), interaction=interaction, seed=seed)
        return play(env, random_actions(env, 120, seed=7))

    first, again, other = trajectories(4), trajectories(4), trajectories(5)
    assert (first == again).all()
    assert not torch.equal(first["next", "position"], other["next", "position"])


def test_set_seed_replays_the_same_stream_in_the_same_world():
    env = KeyDoorTreasureEnv(size=8, batch_size=(32,), share_layout=False)
    env.set_seed(11)
    env.reset()
    first = snapshot(env)
    for action in random_actions(env, 20, seed=0):
        step(env, action)
    env.set_seed(11)
    env.reset()
    again = snapshot(env)
    for name in STATE_TENSORS:
        assert torch.equal(first[name], again[name]), name


def test_different_worlds_give_different_layouts():
    seen = {
        tuple(layouts(KeyDoorTreasureEnv(size=8, world=world))[0].tolist()) for world in range(8)
    }
    assert len(seen) > 1
    batch_a = layouts(KeyDoorTreasureEnv(size=16, batch_size=(64,), world=0, share_layout=False))
    batch_b = layouts(KeyDoorTreasureEnv(size=16, batch_size=(64,), world=1, share_layout=False))
    assert not torch.equal(batch_a, batch_b)
    assert len({tuple(row) for row in batch_a.tolist()}) > 1, "grids of one batch differ"


# ------------------------------------------------------------------------------- options
def test_per_run_layout_survives_resets():
    env = KeyDoorTreasureEnv(size=8, batch_size=(32,), seed=0)
    first = layouts(env)
    for _ in range(3):
        env.reset()
        assert torch.equal(layouts(env), first)


def test_per_episode_layout_changes_on_reset():
    env = KeyDoorTreasureEnv(size=8, batch_size=(32,), layout="per_episode", seed=0)
    first = layouts(env)
    env.reset()
    assert not torch.equal(layouts(env), first)
    assert torch.equal(env.reset()["optimal_steps"], env.optimal_steps())


def test_share_layout_gives_every_grid_one_layout():
    for layout in ("per_run", "per_episode"):
        env = KeyDoorTreasureEnv(size=8, batch_size=(32,), share_layout=True, layout=layout, seed=0)
        env.reset()
        assert (layouts(env) == layouts(env)[0]).all()
        starts = torch.stack((env.dynamics.start_x, env.dynamics.start_y), -1)
        assert len({tuple(s) for s in starts.tolist()}) > 1, "starts are still drawn per grid"


def test_start_is_random_per_episode_unless_fixed():
    def starts_over_resets(fixed_start: bool) -> set[tuple[int, int]]:
        env = KeyDoorTreasureEnv(size=8, fixed_start=fixed_start, seed=0)
        return {tuple(env.reset()["position"][0].tolist()) for _ in range(20)}

    assert len(starts_over_resets(False)) > 1
    assert len(starts_over_resets(True)) == 1


@pytest.mark.parametrize("size", [5, 7, 11, 16])
def test_sizes_other_than_8_and_16(size):
    env = KeyDoorTreasureEnv(size=size, batch_size=(64,), seed=0)
    check_env_specs(env)
    env.reset()
    dyn = env.dynamics
    assert ((dyn.wall_col >= 2) & (dyn.wall_col <= size - 3)).all()
    assert ((dyn.door_row >= 1) & (dyn.door_row <= size - 3)).all()
    for x, y in ((dyn.key_x, dyn.key_y), (dyn.x, dyn.y)):
        assert ((x >= 1) & (x < dyn.wall_col) & (y >= 1) & (y <= size - 2)).all(), "left room"
    assert not ((dyn.key_x == dyn.x) & (dyn.key_y == dyn.y)).any()
    rollout = env.rollout(40, break_when_any_done=False)
    assert rollout["next", "position"].max() <= size - 2


# ------------------------------------------------------------------------------- rendering
def test_render_ascii_and_rgb():
    env = hand_built_env(wall_col=3, door_row=2, key=(1, 5), agent=(2, 1))
    picture = env.render()
    assert picture.splitlines() == [
        "########",
        "#.A#...#",
        "#..D...#",
        "#..#...#",
        "#..#...#",
        "#K.#...#",
        "#..#..G#",
        "########",
    ]
    image = env.render(mode="rgb_array", tile=4)
    assert isinstance(image, np.ndarray) and image.dtype == np.uint8
    assert image.shape == (32, 32, 3)
    assert len(np.unique(image.reshape(-1, 3), axis=0)) == 6, "wall, floor, door, key, goal, agent"


# ------------------------------------------------------------------------------- bad arguments
@pytest.mark.parametrize(
    ("kwargs", "argument"),
    [
        ({"size": 4}, "size"),
        ({"size": 8.0}, "size"),
        ({"slip": -0.1}, "slip"),
        ({"slip": 1.5}, "slip"),
        ({"max_steps": 0}, "max_steps"),
        ({"interaction": "telekinesis"}, "interaction"),
        ({"layout": "per_step"}, "layout"),
        ({"bump_penalty": -1.0}, "bump_penalty"),
        ({"batch_size": (2, 3)}, "batch_size"),
        ({"batch_size": 0}, "batch_size"),
        ({"batch_size": (-2,)}, "batch_size"),
        ({"batch_size": (1, 1)}, "batch_size"),
    ],
)
def test_bad_arguments_raise_value_error_naming_them(kwargs, argument):
    with pytest.raises(ValueError, match=f"^{argument} must"):
        KeyDoorTreasureEnv(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "allowed"),
    [
        ({"interaction": "x"}, "'contact', 'explicit'"),
        ({"layout": "x"}, "'per_run', 'per_episode'"),
    ],
)
def test_mode_errors_list_the_allowed_values(kwargs, allowed):
    with pytest.raises(ValueError, match=allowed):
        KeyDoorTreasureEnv(**kwargs)


def test_bad_render_arguments():
    env = KeyDoorTreasureEnv(batch_size=(2,))
    with pytest.raises(ValueError, match="^mode must be one of"):
        env.render(mode="human")
    with pytest.raises(ValueError, match="^index must be in"):
        env.render(index=2)


@pytest.mark.parametrize("argument", ["slip", "bump_penalty"])
def test_non_numeric_rates_are_refused_by_name(argument):
    with pytest.raises(ValueError, match=f"^{argument} must"):
        KeyDoorTreasureEnv(**{argument: "0.1"})


def test_dynamics_state_dict_resumes_exactly():
    env = KeyDoorTreasureEnv(size=8, batch_size=(16,), layout="per_episode", max_steps=10, seed=0)
    env.reset()
    actions = random_actions(env, 40, seed=1)

    def continue_for(actions: torch.Tensor) -> TensorDict:
        transitions = []
        for action in actions:
            transitions.append(step(env, action))
            env.dynamics.reset(transitions[-1]["done"].squeeze(-1))  # redraws layouts too
        return torch.stack(transitions)

    continue_for(actions[:20])
    saved = env.dynamics.state_dict()
    first = continue_for(actions[20:])
    env.dynamics.load_state_dict(saved)
    assert (continue_for(actions[20:]) == first).all()
    other = KeyDoorTreasureEnv(size=8, batch_size=(4,)).dynamics
    with pytest.raises(ValueError, match="^state 'wall_col' has shape"):
        other.load_state_dict(saved)


@pytest.mark.parametrize("interaction", ["contact", "explicit"])
def test_reset_with_an_empty_mask_changes_nothing(interaction):
    env = KeyDoorTreasureEnv(batch_size=(4,), layout="per_episode", interaction=interaction, seed=0)
    env.reset()
    before = snapshot(env)
    env.dynamics.reset(torch.zeros(4, dtype=torch.bool))
    after = snapshot(env)
    assert all(torch.equal(before[name], after[name]) for name in STATE_TENSORS)


def test_env_row_index_numbers_the_grids_from_its_first_row():
    env = TransformedEnv(KeyDoorTreasureEnv(size=8, batch_size=(3,), seed=0), EnvRowIndex(5))
    check_env_specs(env)
    rollout = env.rollout(4)
    assert (rollout["env_row"] == torch.tensor([5, 6, 7]).unsqueeze(-1)).all()
    assert (rollout["next", "env_row"] == rollout["env_row"]).all()
