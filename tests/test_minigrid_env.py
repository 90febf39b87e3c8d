"""MiniGrid through the state wrapper and TorchRL, and the breadth-first optimum it is judged by."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from minigrid.core.actions import Actions
from minigrid.core.constants import COLOR_TO_IDX, OBJECT_TO_IDX
from minigrid.minigrid_env import MiniGridEnv
from torchrl.collectors import Collector
from torchrl.envs.utils import RandomPolicy, check_env_specs

from torchrl_hrl.envs.minigrid.env import (
    DoorState,
    Layout,
    layout_seeds,
    make_minigrid_env,
    make_minigrid_gym,
)
from torchrl_hrl.envs.minigrid.shortest_path import fewest_actions, shortest_actions

DOORKEY_8 = "MiniGrid-DoorKey-8x8-v0"
FOUR_ROOMS = "MiniGrid-FourRooms-v0"
MULTI_ROOM = "MiniGrid-MultiRoom-N4-S5-v0"  # 6 rooms in MiniGrid 3.3 (kept for compatibility)
MULTI_ROOM_4 = "MiniGrid-MultiRoom-N4-S5-v1"  # the 4 rooms the name says

pytestmark = pytest.mark.filterwarnings("ignore:.*MultiRoom-N4-S5-v0 is out of date")
KEY = 1 + OBJECT_TO_IDX["key"]
YELLOW = 1 + COLOR_TO_IDX["yellow"]


def replay(env, actions: list[int]) -> list[tuple[dict, float, bool, bool]]:
    """Each action's (observation, reward, terminated, truncated)."""
    return [env.step(action)[:4] for action in actions]


def assert_state_observation(env, obs: dict) -> None:
    assert env.observation_space.contains(obs)
    assert set(obs) == set(env.observation_space.spaces)
    assert all(np.asarray(value).dtype == np.int64 for value in obs.values())
    base = env.unwrapped
    assert tuple(obs["position"]) == tuple(int(v) for v in base.agent_pos)
    assert obs["direction"] == base.agent_dir
    assert obs["elapsed_steps"] == base.step_count
    assert obs["doors_open"] == int((obs["door_state"] == DoorState.OPEN).sum())


# ---------------------------------------------------------------------- the wrapper
@pytest.mark.parametrize("env_id", [DOORKEY_8, FOUR_ROOMS, MULTI_ROOM])
def test_observations_fit_the_space_and_mirror_the_unwrapped_env(env_id):
    env = make_minigrid_gym(env_id, seed=0, layout=Layout.PER_EPISODE)
    rng = np.random.default_rng(0)
    obs, _ = env.reset()
    assert_state_observation(env, obs)
    for _ in range(300):
        obs, _, terminated, truncated, _ = env.step(int(rng.integers(env.action_space.n)))
        assert_state_observation(env, obs)
        if terminated or truncated:
            obs, _ = env.reset()
            assert_state_observation(env, obs)


def test_doorkey_path_picks_up_the_key_then_opens_the_door():
    env = make_minigrid_gym(DOORKEY_8, seed=2)
    obs, _ = env.reset()
    assert (obs["carrying"], obs["carrying_color"], obs["doors_open"]) == (0, 0, 0)
    assert list(obs["door_state"]) == [DoorState.LOCKED] + [DoorState.ABSENT] * 5
    path = shortest_actions(env)
    steps = replay(env, path)
    pickup, toggle = path.index(Actions.pickup), path.index(Actions.toggle)
    assert 0 < pickup < toggle
    assert steps[pickup - 1][0]["carrying"] == 0
    assert (steps[pickup][0]["carrying"], steps[pickup][0]["carrying_color"]) == (KEY, YELLOW)
    assert steps[toggle - 1][0]["doors_open"] == 0
    assert steps[toggle][0]["doors_open"] == 1
    assert steps[toggle][0]["door_state"][0] == DoorState.OPEN


def test_multiroom_doors_start_closed_and_open_one_toggle_each():
    env = make_minigrid_gym(MULTI_ROOM, seed=0)
    obs, _ = env.reset()
    doors = int((obs["door_state"] != DoorState.ABSENT).sum())
    assert doors == 5 and (obs["door_state"][:doors] == DoorState.CLOSED).all()
    path = shortest_actions(env)
    opened = [
        step[0]["doors_open"]
        for step, action in zip(replay(env, path), path)
        if action == Actions.toggle
    ]
    assert opened == [1, 2, 3, 4, 5]


def test_more_doors_than_slots_is_refused():
    env = make_minigrid_gym(MULTI_ROOM, seed=0, max_doors=2)
    with pytest.raises(ValueError, match="5 doors and 0 keys but max_doors=2"):
        env.reset()


def test_unknown_layout_names_the_allowed_ones():
    with pytest.raises(ValueError, match=r"one of \['per_run', 'per_episode'\], got 'fixed'"):
        make_minigrid_gym(DOORKEY_8, seed=0, layout="fixed")


# ---------------------------------------------------------------------- layouts
def episode_starts(layout: str, episodes: int = 3) -> list[tuple[bytes, tuple, int]]:
    """Grid encoding, agent cell and direction at each reset, with random steps in between."""
    env = make_minigrid_gym(DOORKEY_8, seed=5, layout=layout)
    rng = np.random.default_rng(0)
    starts = []
    for _ in range(episodes):
        env.reset()
        base = env.unwrapped
        starts.append(
            (base.grid.encode().tobytes(), tuple(int(v) for v in base.agent_pos), base.agent_dir)
        )
        for _ in range(20):
            env.step(int(rng.integers(env.action_space.n)))
    return starts


def test_per_run_regenerates_the_same_grid_and_start_at_every_reset():
    first, *others = episode_starts("per_run")
    assert all(other == first for other in others)


def test_per_episode_draws_a_new_grid_at_every_reset():
    grids = [grid for grid, _, _ in episode_starts("per_episode")]
    assert len(set(grids)) == len(grids)


def test_layout_seeds_of_a_grid_do_not_depend_on_the_batch():
    assert layout_seeds(3, 2) == layout_seeds(3, 5)[:2]
    assert len(set(layout_seeds(3, 16))) == 16


# ---------------------------------------------------------------------- shortest paths
@pytest.mark.parametrize(
    ("env_id", "seed"),
    [(DOORKEY_8, s) for s in range(4)]
    + [(FOUR_ROOMS, 0), (FOUR_ROOMS, 1), (MULTI_ROOM, 1), (MULTI_ROOM_4, 0)],
)
def test_shortest_path_reaches_the_goal_on_its_last_action(env_id, seed):
    env = make_minigrid_gym(env_id, seed=seed)
    env.reset()
    path = shortest_actions(env)
    assert path is not None and fewest_actions(env) == len(path)
    steps = replay(env, path)
    assert not any(terminated or truncated for _, _, terminated, truncated in steps[:-1])
    _, reward, terminated, _ = steps[-1]
    assert terminated and reward > 0
    assert tuple(int(v) for v in env.unwrapped.agent_pos) == tuple(
        int(v)
        for v in np.argwhere(env.unwrapped.grid.encode()[:, :, 0] == OBJECT_TO_IDX["goal"])[0]
    )


def test_hand_counted_doorkey_5x5():
    # World 82 draws (W wall, K key, L locked door, G goal, v agent facing south):
    #   W W W W W
    #   W . W . W
    #   W v L . W
    #   W K W G W
    #   W W W W W
    # Any plan must pick up the key (1), toggle the door (1), turn at least once to face it
    # from south to east (1), walk door cell, (3, 2) and goal (3 forwards) and turn once more
    # from east to south before the last one (1): at least 7. And 7 suffice: pickup, left,
    # toggle, forward, forward, right, forward.
    env = make_minigrid_gym("MiniGrid-DoorKey-5x5-v0", seed=82)
    env.reset()
    base = env.unwrapped
    assert (tuple(int(v) for v in base.agent_pos), base.agent_dir) == ((1, 2), 1)
    assert [(o.type, o.cur_pos) for o in base.grid.grid if o and o.type != "wall"] == [
        ("door", (2, 2)),
        ("key", (1, 3)),
        ("goal", (3, 3)),
    ]
    assert fewest_actions(env) == 7
    A = Actions
    assert shortest_actions(env) == [
        A.pickup,
        A.left,
        A.toggle,
        A.forward,
        A.forward,
        A.right,
        A.forward,
    ]


def exhaustive_fewest(env) -> int | None:
    """Fewest actions by search over copies of the real env with all 7 actions, drop included,
    states told apart by MiniGrid's ``hash`` (grid, agent cell, direction) and the held object."""
    base: MiniGridEnv = env.unwrapped

    def key(e: MiniGridEnv) -> tuple:
        held = e.carrying
        return e.hash(), None if held is None else (held.type, held.color)

    frontier, seen, depth = [copy.deepcopy(base)], {key(base)}, 0
    while frontier:
        depth += 1
        following = []
        for state in frontier:
            for action in Actions:
                child = copy.deepcopy(state)
                _, reward, terminated, truncated, _ = child.step(action)
                if terminated and reward > 0:
                    return depth
                if not (terminated or truncated) and key(child) not in seen:
                    seen.add(key(child))
                    following.append(child)
        frontier = following
    return None


@pytest.mark.parametrize(
    ("env_id", "seed"),
    [("MiniGrid-DoorKey-5x5-v0", s) for s in range(4)] + [("MiniGrid-MultiRoom-N2-S4-v0", 0)],
)
def test_no_plan_of_the_real_env_is_shorter_not_even_with_drop(env_id, seed):
    env = make_minigrid_gym(env_id, seed=seed)
    env.reset()
    assert fewest_actions(env) == exhaustive_fewest(env)


def test_counts_from_the_current_state_not_the_episode_start():
    env = make_minigrid_gym(DOORKEY_8, seed=0)
    env.reset()
    path = shortest_actions(env)
    replay(env, path[:5])
    assert fewest_actions(env) == len(path) - 5


@pytest.mark.parametrize("env_id", ["MiniGrid-Unlock-v0", "MiniGrid-Dynamic-Obstacles-8x8-v0"])
def test_envs_outside_the_model_are_refused(env_id):
    env = make_minigrid_gym(env_id, seed=0, yardstick=False)
    env.reset()
    with pytest.raises(NotImplementedError, match="own step rules"):
        fewest_actions(env)


# ---------------------------------------------------------------------- batched TorchRL env
def test_batched_env_passes_check_env_specs():
    env = make_minigrid_env(DOORKEY_8, num_envs=4, seed=0)
    check_env_specs(env)
    assert env.batch_size == (4,)


def test_rollout_auto_resets_finished_grids_to_their_layout():
    env = make_minigrid_env(
        "MiniGrid-DoorKey-5x5-v0", num_envs=3, seed=0, env_kwargs={"max_steps": 20}
    )
    start = env.reset()
    rollout = env.rollout(50, break_when_any_done=False)
    done = rollout["next", "truncated"].squeeze(-1)
    assert done[:, 19].all() and done[:, 39].all() and int(done.sum()) == 3 * 2
    assert (rollout["next", "elapsed_steps"][:, 19] == 20).all()  # the final observation
    for after in (20, 40):
        assert (rollout["elapsed_steps"][:, after] == 0).all()
        assert (rollout["position"][:, after] == start["position"]).all()  # same grid, same start
        assert (rollout["direction"][:, after] == start["direction"]).all()


def test_collector_runs_the_batched_env():
    env = make_minigrid_env(
        "MiniGrid-DoorKey-5x5-v0", num_envs=4, seed=0, env_kwargs={"max_steps": 10}
    )
    collector = Collector(
        env, RandomPolicy(env.action_spec), frames_per_batch=4 * 25, total_frames=4 * 50
    )
    dones = 0
    for batch in collector:
        dones += int(batch["next", "done"].sum())
        assert (batch["next", "elapsed_steps"] <= 10).all()
    collector.shutdown()
    assert dones == 4 * 5


def batched_grids(env) -> list[bytes]:
    return [sub.unwrapped.grid.encode().tobytes() for sub in env._env.envs]


def test_per_episode_batched_grids_differ():
    env = make_minigrid_env(DOORKEY_8, num_envs=4, seed=0, layout="per_episode", share_layout=False)
    env.reset()
    assert len(set(batched_grids(env))) == 4


def test_shared_layout_gives_every_grid_the_runs_layout_and_seeds_differ_by_run():
    env = make_minigrid_env(DOORKEY_8, num_envs=4, seed=0)
    env.reset()
    (grid,) = set(batched_grids(env))
    other = make_minigrid_env(DOORKEY_8, num_envs=4, seed=1)
    other.reset()
    assert set(batched_grids(other)) != {grid}


# ---------------------------------------------------------------------- stage and yardstick
def test_doorkey_stage_counts_the_key_then_the_door_and_never_goes_back():
    env = make_minigrid_gym(DOORKEY_8, seed=2)
    obs, _ = env.reset()
    path = shortest_actions(env)
    assert obs["stage"] == 0 and obs["optimal_steps"] == len(path)
    stages = [step[0]["stage"] for step in replay(env, path[:-1])]
    pickup, toggle = path.index(Actions.pickup), path.index(Actions.toggle)
    assert stages[:pickup] == [0] * pickup and stages[pickup] == 1
    assert stages[toggle - 1] == 1 and stages[toggle:] == [2] * (len(stages) - toggle)
    obs = env.reset()[0]
    assert obs["stage"] == 0  # a new episode starts from nothing
    replay(env, path[: toggle + 1])  # the key in hand, the door just opened
    closed = env.step(Actions.toggle)[0]  # close it again
    assert closed["doors_open"] == 0 and closed["stage"] == 2
    env.step(Actions.left)
    dropped = env.step(Actions.drop)[0]
    assert dropped["carrying"] == 0 and dropped["stage"] == 2  # an opened door stays counted


def test_dropping_the_key_before_the_door_goes_back_to_stage_zero():
    env = make_minigrid_gym(DOORKEY_8, seed=2)
    env.reset()
    path = shortest_actions(env)
    pickup = path.index(Actions.pickup)
    assert replay(env, path[: pickup + 1])[-1][0]["stage"] == 1
    turned = env.step(Actions.left)[0]
    dropped = env.step(Actions.drop)[0]
    assert turned["stage"] == 1 and dropped["carrying"] == 0 and dropped["stage"] == 0
    assert env.step(Actions.pickup)[0]["stage"] == 1  # the same key again


def test_stage_events_of_the_batched_env_are_key_door_goal():
    from torchrl.envs import TransformedEnv

    from torchrl_hrl.envs.gym import StageEvents

    env = TransformedEnv(
        make_minigrid_env("MiniGrid-DoorKey-5x5-v0", num_envs=1, seed=1), StageEvents(3)
    )
    td = env.reset()
    gym_env = env.base_env._env.envs[0]
    events = []
    for action in shortest_actions(gym_env):
        td["action"] = torch.tensor([action])
        td = env.step(td)
        events.append(int(td["next", "event"]))
        td = td["next"].exclude("reward", "done", "terminated", "truncated")
    assert [e for e in events if e] == [1, 2, 3]  # key, door, goal
    assert int(td["optimal_steps"]) == len(events)


def test_four_rooms_stays_in_stage_zero():
    env = make_minigrid_gym(FOUR_ROOMS, seed=0)
    obs, _ = env.reset()
    stages = {step[0]["stage"] for step in replay(env, shortest_actions(env))}
    assert obs["stage"] == 0 and stages == {0}


def test_progress_is_the_episodes_highest_stage():
    env = make_minigrid_gym(DOORKEY_8, seed=2)
    env.reset()
    path = shortest_actions(env)
    pickup = path.index(Actions.pickup)
    picked = replay(env, path[: pickup + 1])[-1][0]
    env.step(Actions.left)
    dropped = env.step(Actions.drop)[0]
    assert (picked["stage"], picked["progress"]) == (1, 1)
    assert (dropped["stage"], dropped["progress"]) == (0, 1)
    assert env.reset()[0]["progress"] == 0


def test_an_action_subset_renumbers_minigrids_actions():
    from torchrl_hrl.envs.minigrid.config import MINIGRID_ACTION_NAMES
    from torchrl_hrl.envs.minigrid.env import MiniGridActionSubset

    assert MINIGRID_ACTION_NAMES == tuple(action.name for action in Actions)
    subset = ["left", "right", "forward", "pickup", "toggle"]
    env = make_minigrid_gym(DOORKEY_8, seed=2, actions=subset)
    assert isinstance(env, MiniGridActionSubset) and env.action_space.n == 5
    assert env.action(4) is Actions.toggle and env.action(3) is Actions.pickup
    obs, _ = env.reset()
    turned = env.step(1)[0]  # "right": the facing turns clockwise
    assert turned["direction"] == (obs["direction"] + 1) % 4
    batched = make_minigrid_env(DOORKEY_8, num_envs=2, seed=0, actions=subset)
    assert batched.action_spec.space.n == 5
    for bad in (["jump"], [], ["left", "left"]):
        with pytest.raises(ValueError, match="distinct MiniGrid action names"):
            make_minigrid_gym(DOORKEY_8, seed=2, actions=bad)
