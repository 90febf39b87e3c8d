"""Tasks of a world: ``task=None`` unchanged, task draws pinned, goal moved everywhere it is read.

The digests in ``ROLLOUT_DIGESTS``, ``GYM_DIGESTS`` and ``EXPERT_DIGESTS`` were recorded with the
helpers below from commit 52ab339, before tasks existed (the goal was the constant
``size - 2``; ``goal_cell`` then returned it), and before world and stream were apart (one
seed drew both; every grid had its own layout by default): ``task=None`` with ``world`` and
``seed`` both that seed and ``share_layout=False`` must reproduce them bit for bit.
"""

from __future__ import annotations

import hashlib
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from kdt_layouts import set_layout
from tensordict import TensorDict
from torchrl.envs import GymEnv

import torchrl_hrl  # noqa: F401  (registers the ids)
from torchrl_hrl.envs.kdt import KeyDoorTreasureEnv, KeyDoorTreasureGymEnv
from torchrl_hrl.envs.kdt.dynamics import KeyDoorTreasureConfig, task_seed

LAYOUT = ("wall_col", "door_row", "key_x", "key_y", "goal_x", "goal_y")


def layout(env: KeyDoorTreasureEnv | KeyDoorTreasureGymEnv) -> torch.Tensor:
    """Long ``[B, 6]``: wall column, door row, key and goal cells of every grid."""
    return torch.stack([getattr(env.dynamics, name) for name in LAYOUT], dim=-1)


# ------------------------------------------------------------------------------- digests
#: Env options of the bit-identity cases (task=None): every branch of the layout and start draws.
DIGEST_VARIANTS = {
    "contact": {"share_layout": False},
    "explicit": {"interaction": "explicit", "share_layout": False},
    "per_episode_shared": {"layout": "per_episode", "share_layout": True},
    "fixed_start_bump": {"fixed_start": True, "bump_penalty": 0.1, "share_layout": False},
}


def world_of(seed: int, variant: str) -> int | None:
    """The world that replays the one-seed env of ``seed`` (``per_episode`` takes none)."""
    return None if DIGEST_VARIANTS[variant].get("layout") == "per_episode" else seed


def _digest(tensors) -> str:
    sha = hashlib.sha256()
    for tensor in tensors:
        dtype = torch.float32 if tensor.dtype.is_floating_point else torch.int64
        sha.update(tensor.detach().to(dtype).contiguous().numpy().tobytes())
    return sha.hexdigest()[:16]


def rollout_digest(size: int, seed: int, variant: str, steps: int = 150) -> str:
    """Hash of a seeded-random-action rollout (auto-reset) of 8 grids and their layouts."""
    env = KeyDoorTreasureEnv(
        size=size,
        batch_size=(8,),
        max_steps=40,
        world=world_of(seed, variant),
        seed=seed,
        **DIGEST_VARIANTS[variant],
    )
    actions = torch.randint(
        env.config.num_actions, (steps, 8), generator=torch.Generator().manual_seed(seed + 99)
    )
    dyn = env.dynamics
    td = env.reset()
    tensors = [td["position"], td["optimal_steps"]]
    for action in actions:
        td["action"] = action
        transition, td = env.step_and_maybe_reset(td)
        nxt = transition["next"]
        tensors += [nxt[k] for k in ("position", "reward", "terminated", "truncated", "event")]
        tensors += [nxt["optimal_steps"], td["position"], td["optimal_steps"]]
    names = ("wall_col", "door_row", "key_x", "key_y", "start_x", "start_y", "start_cost")
    tensors += [getattr(dyn, name) for name in names]
    return _digest(tensors)


def gym_digest(size: int, seed: int, steps: int = 150) -> str:
    """Hash of a seeded-random-action run of the gymnasium env (reset on episode end)."""
    env = KeyDoorTreasureGymEnv(size=size, max_steps=40, world=seed)
    generator = torch.Generator().manual_seed(seed + 99)
    obs, info = env.reset(seed=seed)
    values = [info["optimal_steps"]]
    for _ in range(steps):
        action = int(torch.randint(4, (), generator=generator))
        obs, reward, terminated, truncated, info = env.step(action)
        values += [*obs["position"].tolist(), obs["stage"], reward, terminated, truncated]
        if terminated or truncated:
            obs, info = env.reset()
            values += [*obs["position"].tolist(), info["optimal_steps"]]
    return _digest([torch.tensor(values, dtype=torch.float64)])


ROLLOUT_DIGESTS = {
    (5, 0, "contact"): "425fc3182298dd7b",
    (5, 0, "explicit"): "2257217738b58eed",
    (5, 0, "per_episode_shared"): "937d06d9203ab1be",
    (5, 0, "fixed_start_bump"): "7d90a53543928f58",
    (5, 3, "contact"): "8e2d2dd54901cb09",
    (5, 3, "explicit"): "f270b030beb9dcd5",
    (5, 3, "per_episode_shared"): "6d2d3f9eb4f9e834",
    (5, 3, "fixed_start_bump"): "edcdc02e5a12d377",
    (5, 2024, "contact"): "97f56e00082c4799",
    (5, 2024, "explicit"): "249eca6e69f62132",
    (5, 2024, "per_episode_shared"): "23bae872359425fb",
    (5, 2024, "fixed_start_bump"): "8ee603cacaf5a5df",
    (8, 0, "contact"): "8c5cee587d86dcb5",
    (8, 0, "explicit"): "e957bd068a721ad3",
    (8, 0, "per_episode_shared"): "28b37d68d25e377c",
    (8, 0, "fixed_start_bump"): "03a886149b45b6c5",
    (8, 3, "contact"): "af7b2e1c14acd444",
    (8, 3, "explicit"): "27a8b2d94d71032b",
    (8, 3, "per_episode_shared"): "c3117c547d48e1ae",
    (8, 3, "fixed_start_bump"): "dab8cfdcd130ec71",
    (8, 2024, "contact"): "d26c64aa9b3e91b7",
    (8, 2024, "explicit"): "75ae8ee9ec5a0594",
    (8, 2024, "per_episode_shared"): "c2d31346e2c1517e",
    (8, 2024, "fixed_start_bump"): "3e3d8770e13b2c48",
    (16, 0, "contact"): "b17001bd7f67a07b",
    (16, 0, "explicit"): "e36f47bf1c858b97",
    (16, 0, "per_episode_shared"): "13ed4adf7345447c",
    (16, 0, "fixed_start_bump"): "ba38e630fecd1cf6",
    (16, 3, "contact"): "215b2765ee9b69a6",
    (16, 3, "explicit"): "5a8e25459b3f32e5",
    (16, 3, "per_episode_shared"): "e386f46e69012fc6",
    (16, 3, "fixed_start_bump"): "6b9f62b8465c4a8c",
    (16, 2024, "contact"): "e8c33c174e3167aa",
    (16, 2024, "explicit"): "b345e3d8c1319f5f",
    (16, 2024, "per_episode_shared"): "d5962c258d8c8160",
    (16, 2024, "fixed_start_bump"): "d2fba34f23da4609",
}
GYM_DIGESTS = {
    (5, 0): "5039e4f17f5d9ead",
    (5, 7): "cd8982b070560dcc",
    (16, 0): "7c92ca06c6385ba5",
    (16, 7): "9c14b7e1da7190f1",
}
EXPERT_DIGESTS = {
    (5, 0, "contact"): "9d1626095fa82118",
    (5, 0, "explicit"): "27f96164548c70bf",
    (5, 3, "contact"): "db87c97395454bdf",
    (5, 3, "explicit"): "8213dea1b6f21913",
    (8, 0, "contact"): "aaf21cb956f74ff2",
    (8, 0, "explicit"): "3700d14ecb738bcd",
    (8, 3, "contact"): "14286e9dc7c5045d",
    (8, 3, "explicit"): "c0387f15ddfb917f",
    (16, 0, "contact"): "e7cad3ecc28998f1",
    (16, 0, "explicit"): "4d0c9216b85096a5",
    (16, 3, "contact"): "556cc1dc55df07e1",
    (16, 3, "explicit"): "8832a8bd2200d6cc",
}


# ------------------------------------------------------------------------------- expert
MOVES = ((0, -1), (1, 0), (0, 1), (-1, 0))  # NORTH, EAST, SOUTH, WEST
PICKUP, TOGGLE = 4, 5


def goal_cell(dyn, grid: int) -> tuple[int, int]:
    return int(dyn.goal_x[grid]), int(dyn.goal_y[grid])


def first_move(blocked, start, targets):
    """First move of a shortest 4-connected path from ``start`` into ``targets`` (pure Python).

    ``blocked(x, y)`` tells the cells that cannot be entered; ties go to the lowest action.
    Returns ``(None, 0)`` at a target, ``(action, distance)`` otherwise, ``(None, None)`` when
    none can be reached.
    """
    if start in targets:
        return None, 0
    parent = {start: None}
    frontier = [start]
    while frontier:
        ahead = []
        for cell in frontier:
            for action, (dx, dy) in enumerate(MOVES):
                nxt = (cell[0] + dx, cell[1] + dy)
                if nxt in parent or blocked(*nxt):
                    continue
                parent[nxt] = (cell, action)
                if nxt in targets:
                    steps, back = 1, nxt
                    while parent[back][0] != start:
                        back = parent[back][0]
                        steps += 1
                    return parent[back][1], steps
                ahead.append(nxt)
        frontier = ahead
    return None, None


def expert_action(dyn, grid: int) -> int:
    """The next action of a short solution of grid ``grid``: key, door, goal, each by BFS."""
    size, explicit = dyn.config.size, dyn.config.interaction == "explicit"
    wall, door = int(dyn.wall_col[grid]), (int(dyn.wall_col[grid]), int(dyn.door_row[grid]))
    key = (int(dyn.key_x[grid]), int(dyn.key_y[grid]))
    here = (int(dyn.x[grid]), int(dyn.y[grid]))
    has_key, door_open = bool(dyn.has_key[grid]), bool(dyn.door_open[grid])

    def blocked(x, y):
        if x <= 0 or y <= 0 or x >= size - 1 or y >= size - 1:
            return True
        if x == wall and (x, y) != door:
            return True
        if (x, y) == door and not door_open:
            return True
        return explicit and not has_key and (x, y) == key

    def adjacent(cell):
        return abs(here[0] - cell[0]) + abs(here[1] - cell[1]) == 1

    if not has_key:
        if explicit:
            if adjacent(key):
                return PICKUP
            targets = {(key[0] + dx, key[1] + dy) for dx, dy in MOVES}
        else:
            targets = {key}
    elif not door_open:
        pre_door = (door[0] - 1, door[1])
        if here == pre_door:
            return TOGGLE if explicit else 1  # EAST bumps the locked door open
        targets = {pre_door}
    else:
        targets = {goal_cell(dyn, grid)}
    action, _ = first_move(blocked, here, targets)
    return 0 if action is None else action


def expert_digest(size: int, seed: int, interaction: str, steps: int = 120) -> str:
    """Hash of a rollout of 4 grids that follow a short solution (slip 0.2, auto-reset)."""
    env = KeyDoorTreasureEnv(
        size=size,
        batch_size=(4,),
        max_steps=60,
        interaction=interaction,
        world=seed,
        seed=seed,
        share_layout=False,
    )
    dyn = env.dynamics
    td = env.reset()
    tensors = [td["position"], td["optimal_steps"]]
    for _ in range(steps):
        td["action"] = torch.tensor([expert_action(dyn, grid) for grid in range(4)])
        transition, td = env.step_and_maybe_reset(td)
        nxt = transition["next"]
        tensors += [nxt[k] for k in ("position", "reward", "terminated", "truncated", "event")]
        tensors += [td["position"], td["optimal_steps"]]
    return _digest(tensors)


def action_td(env: KeyDoorTreasureEnv, action: torch.Tensor) -> TensorDict:
    return TensorDict({"action": action}, batch_size=env.batch_size)


def solve(env: KeyDoorTreasureEnv, grid: int = 0, limit: int = 500) -> list[TensorDict]:
    """Step grid ``grid`` (of a ``slip=0`` env) by :func:`expert_action` until it terminates.

    Returns the ``"next"`` tensordicts of the steps; every other grid repeats action NORTH.
    """
    steps = []
    for _ in range(limit):
        action = torch.zeros(env.batch_size, dtype=torch.long)
        action[grid] = expert_action(env.dynamics, grid)
        steps.append(env.step(action_td(env, action))["next"])
        if bool(steps[-1]["terminated"][grid]):
            return steps
    raise AssertionError(f"no termination in {limit} steps")


# ------------------------------------------------------------------------------- state BFS
def solution_length(dyn, grid: int) -> int:
    """Fewest actions from the episode start to the goal: BFS over (x, y, has_key, door_open).

    The rules re-written in plain Python (moves, contact or explicit pickup and toggle), so
    ``optimal_steps`` is checked against code that shares nothing with the env's tables.
    """
    size, explicit = dyn.config.size, dyn.config.interaction == "explicit"
    wall, door_row = int(dyn.wall_col[grid]), int(dyn.door_row[grid])
    key, goal = (int(dyn.key_x[grid]), int(dyn.key_y[grid])), goal_cell(dyn, grid)
    num_actions = 6 if explicit else 4

    def after(state, action):
        x, y, has_key, door_open = state
        dx, dy = MOVES[action] if action < 4 else (0, 0)
        tx, ty = x + dx, y + dy
        outer = tx <= 0 or ty <= 0 or tx >= size - 1 or ty >= size - 1
        closed_door = (tx, ty) == (wall, door_row) and not door_open
        key_there = (tx, ty) == key and not has_key
        blocked = outer or (tx == wall and ty != door_row) or closed_door
        if explicit:
            blocked = blocked or key_there
            picks = action == PICKUP and abs(x - key[0]) + abs(y - key[1]) == 1 and not has_key
            opens = (
                action == TOGGLE
                and abs(x - wall) + abs(y - door_row) == 1
                and has_key
                and not door_open
            )
        else:
            picks, opens = key_there, closed_door and has_key
        if action < 4 and not blocked:
            x, y = tx, ty
        return x, y, has_key or picks, door_open or opens

    start = (int(dyn.start_x[grid]), int(dyn.start_y[grid]), False, False)
    seen, frontier, depth = {start}, [start], 0
    while frontier:
        depth += 1
        ahead = []
        for state in frontier:
            for action in range(num_actions):
                nxt = after(state, action)
                if nxt[:2] == goal:
                    return depth
                if nxt not in seen:
                    seen.add(nxt)
                    ahead.append(nxt)
        frontier = ahead
    raise AssertionError("the goal cannot be reached")


# ------------------------------------------------------------------------------- task=None
@pytest.mark.parametrize(("size", "seed", "variant"), list(ROLLOUT_DIGESTS))
def test_task_none_rollouts_are_bit_identical_to_before_tasks(size, seed, variant):
    assert rollout_digest(size, seed, variant) == ROLLOUT_DIGESTS[(size, seed, variant)]


@pytest.mark.parametrize(("size", "seed", "interaction"), list(EXPERT_DIGESTS))
def test_task_none_goal_reaching_rollouts_are_bit_identical_to_before_tasks(
    size, seed, interaction
):
    assert expert_digest(size, seed, interaction) == EXPERT_DIGESTS[(size, seed, interaction)]


@pytest.mark.parametrize(("size", "seed"), list(GYM_DIGESTS))
def test_task_none_gym_runs_are_bit_identical_to_before_tasks(size, seed):
    assert gym_digest(size, seed) == GYM_DIGESTS[(size, seed)]


def test_task_none_goal_is_the_bottom_right_cell():
    dyn = KeyDoorTreasureEnv(size=11, batch_size=(16,), world=0, seed=0).dynamics
    assert (dyn.goal_x == 9).all() and (dyn.goal_y == 9).all()


# ------------------------------------------------------------------------------- the draws
def test_task_seed_is_the_documented_seed_sequence_child():
    child = np.random.SeedSequence(5).spawn(3)[2]
    assert task_seed(5, 2) == int(child.generate_state(1, np.uint64)[0])
    # pinned: the same on every machine; a negative seed is the generator's (seed mod 2**64)
    assert task_seed(0, 0) == 8668861027912758289
    assert task_seed(0, 1) == 4881901421217228719
    assert task_seed(-1, 3) == task_seed(2**64 - 1, 3) == 6490050908560867017


#: Tasks 0, 1, 2 of world 7, size 16, two grids of their own layouts: wall, door, key x, key y,
#: goal x, goal y.
PINNED_TASKS = {
    0: [[8, 11, 7, 6, 13, 3], [4, 12, 3, 1, 11, 6]],
    1: [[8, 12, 1, 2, 9, 11], [4, 8, 3, 3, 13, 3]],
    2: [[8, 10, 2, 14, 10, 8], [4, 3, 1, 7, 5, 4]],
}


@pytest.mark.parametrize("task", list(PINNED_TASKS))
def test_task_layouts_are_pinned(task):
    """Task ``K`` of a seed is a fixed layout: these values must never change."""
    env = KeyDoorTreasureEnv(
        size=16, batch_size=(2,), world=7, seed=7, task=task, share_layout=False
    )
    assert layout(env).tolist() == PINNED_TASKS[task]


@pytest.mark.parametrize("share_layout", [False, True])
@pytest.mark.parametrize("size", [5, 8, 16])
def test_tasks_of_one_seed_share_the_wall_column_of_task_none(size, share_layout):
    for seed in range(4):
        kwargs = dict(size=size, batch_size=(6,), world=seed, seed=seed, share_layout=share_layout)
        world = KeyDoorTreasureEnv(**kwargs).dynamics.wall_col
        for task in range(4):
            assert torch.equal(KeyDoorTreasureEnv(task=task, **kwargs).dynamics.wall_col, world)


def test_keep_door_keeps_task_0s_door_and_every_wall():
    for seed in range(5):
        kwargs = dict(size=16, batch_size=(4,), world=seed, seed=seed)
        first = KeyDoorTreasureEnv(task=0, **kwargs)
        walls = first.dynamics.wall_grid()
        doors = set()
        for task in range(1, 5):
            kept = KeyDoorTreasureEnv(task=task, keep_door=True, **kwargs)
            moved = KeyDoorTreasureEnv(task=task, **kwargs)
            assert torch.equal(kept.dynamics.wall_grid(), walls)
            assert torch.equal(kept.dynamics.door_row, first.dynamics.door_row)
            # keep_door changes the door only: key and goal are task K's either way
            assert torch.equal(layout(kept)[:, 2:], layout(moved)[:, 2:])
            doors.add(tuple(moved.dynamics.door_row.tolist()))
        assert len(doors) > 1, "without keep_door the door moves"


def test_different_tasks_give_different_key_and_goal_cells():
    all_differ = 0
    for seed in range(10):
        cells = {
            tuple(
                layout(KeyDoorTreasureEnv(size=16, world=seed, seed=seed, task=task))[
                    0, 2:
                ].tolist()
            )
            for task in range(4)
        }
        all_differ += len(cells) == 4
    assert all_differ >= 8, f"only {all_differ} of 10 seeds have 4 distinct (key, goal) pairs"


@pytest.mark.parametrize("size", [5, 8, 16])
def test_task_cells_lie_in_their_rooms(size):
    env = KeyDoorTreasureEnv(
        size=size, batch_size=(256,), world=1, seed=1, task=3, share_layout=False
    )
    dyn = env.dynamics
    wall, last = dyn.wall_col, size - 2
    assert ((wall >= 2) & (wall <= size - 3)).all()
    assert ((dyn.key_x >= 1) & (dyn.key_x < wall)).all(), "key in the left room"
    assert ((dyn.goal_x > wall) & (dyn.goal_x <= last)).all(), "goal in the right room"
    for name in ("key_y", "goal_y", "door_row"):
        values = getattr(dyn, name)
        assert ((values >= 1) & (values <= last)).all(), name
    # the door is drawn on every interior row of the wall column, the bottom one included
    assert set(dyn.door_row.tolist()) == set(range(1, last + 1))
    for _ in range(3):
        env.reset()
        assert ((dyn.start_x >= 1) & (dyn.start_x < wall)).all(), "start in the left room"
        assert ((dyn.start_x != dyn.key_x) | (dyn.start_y != dyn.key_y)).all()


def test_task_draws_leave_the_env_stream_as_task_none_does():
    """The start draws and slips of a task follow the stream of ``task=None`` for the seed."""
    none = KeyDoorTreasureEnv(size=16, batch_size=(8,), world=3, seed=3)
    for task in (0, 5):
        env = KeyDoorTreasureEnv(size=16, batch_size=(8,), world=3, seed=3, task=task)
        assert torch.equal(env.dynamics.generator.get_state(), none.dynamics.generator.get_state())


def test_two_envs_built_alike_play_alike_and_seeds_differ():
    def run(seed: int, task: int) -> torch.Tensor:
        env = KeyDoorTreasureEnv(
            size=16, batch_size=(8,), max_steps=30, world=seed, seed=seed, task=task
        )
        moves = torch.randint(4, (60, 8), generator=torch.Generator().manual_seed(0))
        td, positions = env.reset(), []
        for action in moves:
            td["action"] = action
            transition, td = env.step_and_maybe_reset(td)
            positions.append(transition["next", "position"])
        return torch.cat([layout(env).flatten(), torch.stack(positions).flatten()])

    assert torch.equal(run(2, 1), run(2, 1))
    assert not torch.equal(run(2, 1), run(3, 1))
    assert not torch.equal(run(2, 1)[: 8 * 6], run(2, 2)[: 8 * 6])


def test_set_seed_moves_the_stream_and_keeps_the_task():
    env = KeyDoorTreasureEnv(size=16, batch_size=(4,), world=0, seed=0, task=2)
    before = layout(env).clone()
    env.set_seed(9)
    env.reset()
    assert torch.equal(layout(env), before)
    other = KeyDoorTreasureEnv(size=16, batch_size=(4,), world=9, seed=9, task=2)
    assert not torch.equal(layout(other), before), "another world is another layout"


# ------------------------------------------------------------------------------- the goal
@pytest.mark.parametrize("interaction", ["contact", "explicit"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_episode_terminates_at_the_task_goal(interaction, seed):
    env = KeyDoorTreasureEnv(
        size=16, slip=0.0, world=seed, seed=seed, task=seed + 1, interaction=interaction
    )
    dyn = env.dynamics
    optimal = int(env.optimal_steps())
    steps = solve(env)
    assert len(steps) == optimal, "the expert's key-door-goal path is a shortest solution"
    last = steps[-1]
    assert tuple(last["position"][0].tolist()) == goal_cell(dyn, 0)
    assert bool(last["terminated"][0]) and not bool(last["truncated"][0])
    assert float(last["reward"][0]) == 1.0 and int(last["event"][0]) == 3
    assert not any(bool(s["terminated"][0]) for s in steps[:-1])


def test_the_old_corner_is_floor_when_the_goal_moved():
    env = KeyDoorTreasureEnv(size=8, slip=0.0, world=0, seed=0, task=0)
    dyn = env.dynamics
    set_layout(dyn, wall_col=3, door_row=6, key=(1, 1), agent=(6, 5))
    dyn.goal_x.fill_(4)
    dyn.goal_y.fill_(1)
    dyn.refresh_layout(torch.ones(1, dtype=torch.bool))
    nxt = env.step(action_td(env, torch.tensor([2])))["next"]  # SOUTH onto the old goal (6, 6)
    assert nxt["position"][0].tolist() == [6, 6]
    assert not bool(nxt["terminated"][0]) and float(nxt["reward"][0]) == 0.0
    assert env.render().splitlines()[1][4] == "G" and env.render().splitlines()[6][6] == "A"


@pytest.mark.parametrize(("interaction", "expected"), [("contact", 12), ("explicit", 11)])
def test_optimal_steps_of_a_hand_solved_grid(interaction, expected):
    """Size 6, wall column 2, door in the bottom interior row 4 and goal (4, 1), which only
    tasks draw; key (1, 1), start (1, 3)::

        ######
        #K#.G#
        #.#..#
        #A#..#
        #.D..#
        ######

    contact: 2 up to the key, 3 down to (1, 4), 1 bump opens the door, 1 into it, then
    2 right and 3 up to the goal: 12. explicit: 1 up to (1, 2), pickup, 2 down, toggle,
    1 into the door, 5 to the goal: 11.
    """
    env = KeyDoorTreasureEnv(size=6, slip=0.0, world=0, seed=0, task=0, interaction=interaction)
    dyn = env.dynamics
    set_layout(dyn, wall_col=2, door_row=4, key=(1, 1), agent=(1, 3))
    dyn.goal_x.fill_(4)
    dyn.goal_y.fill_(1)
    dyn.refresh_layout(torch.ones(1, dtype=torch.bool))
    assert int(env.optimal_steps()) == expected == solution_length(dyn, 0)
    assert len(solve(env)) == expected


@pytest.mark.parametrize("interaction", ["contact", "explicit"])
def test_optimal_steps_match_a_state_bfs_on_task_layouts(interaction):
    for task in range(3):
        env = KeyDoorTreasureEnv(
            size=7, batch_size=(12,), world=task, seed=task, task=task, interaction=interaction
        )
        for _ in range(2):  # the layout's start, then a new episode's
            optimal = env.optimal_steps().tolist()
            assert optimal == [solution_length(env.dynamics, g) for g in range(12)]
            env.reset()


def test_render_draws_the_task_goal():
    env = KeyDoorTreasureEnv(size=16, world=4, seed=4, task=1)
    dyn = env.dynamics
    rows = env.render().splitlines()
    gx, gy = goal_cell(dyn, 0)
    assert rows[gy][gx] == "G" and sum(row.count("G") for row in rows) == 1
    image = env.render(mode="rgb_array", tile=1)
    assert image[gy, gx].tolist() == [40, 200, 60]


# ------------------------------------------------------------------------------- state
def test_state_dict_round_trip_carries_the_goal():
    source = KeyDoorTreasureEnv(size=16, batch_size=(4,), max_steps=50, world=1, seed=1, task=2)
    source.rollout(7, break_when_any_done=False)
    state = source.dynamics.state_dict()
    assert torch.equal(state["goal_x"], source.dynamics.goal_x)
    assert torch.equal(state["goal_y"], source.dynamics.goal_y)
    target = KeyDoorTreasureEnv(size=16, batch_size=(4,), max_steps=50, world=8, seed=8, task=0)
    target.dynamics.load_state_dict(state)
    assert torch.equal(layout(target), layout(source))
    assert torch.equal(target.optimal_steps(), source.optimal_steps())
    moves = torch.randint(4, (20, 4), generator=torch.Generator().manual_seed(0))
    for action in moves:
        a = source.step(action_td(source, action))["next"]
        b = target.step(action_td(target, action))["next"]
        assert (a == b).all()
        if a["done"].any():
            break


def test_a_state_without_goal_entries_loads_with_the_fixed_goal():
    """Checkpoints written before tasks existed have no goal entries; their goal was fixed."""
    env = KeyDoorTreasureEnv(size=8, batch_size=(3,), world=0, seed=0)
    state = env.dynamics.state_dict()
    del state["goal_x"], state["goal_y"]
    other = KeyDoorTreasureEnv(size=8, batch_size=(3,), world=1, seed=1, task=1)
    other.dynamics.load_state_dict(state)
    assert (other.dynamics.goal_x == 6).all() and (other.dynamics.goal_y == 6).all()
    assert torch.equal(other.optimal_steps(), env.optimal_steps())


# ------------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    ("kwargs", "named"),
    [
        ({"task": -1}, "task"),
        ({"task": 1.0}, "task"),
        ({"task": True}, "task"),
        ({"task": "0"}, "task"),
        ({"task": 0, "layout": "per_episode"}, "layout"),
        ({"keep_door": True}, "keep_door"),
        ({"task": 0, "keep_door": 1}, "keep_door"),
    ],
)
def test_bad_tasks_raise_one_line_value_errors(kwargs, named):
    for build in (KeyDoorTreasureConfig, KeyDoorTreasureEnv, KeyDoorTreasureGymEnv):
        with pytest.raises(ValueError, match=named) as error:
            build(**kwargs)
        assert "\n" not in str(error.value)


# ------------------------------------------------------------------------------- gymnasium
@pytest.mark.parametrize(
    "env_id", ["torchrl_hrl/KeyDoorTreasure-16x16-v0", "torchrl_hrl/KeyDoorTreasure-v0"]
)
def test_gymnasium_ids_pass_the_task_through(env_id):
    env = gym.make(env_id, world=5, task=2, keep_door=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    _, info = env.reset(seed=5)
    size = env.unwrapped.config.size
    torchrl_env = KeyDoorTreasureEnv(size=size, world=5, seed=5, task=2, keep_door=True)
    torchrl_env.reset()  # gymnasium's reset(seed=) reseeds (a start drawn) and resets (another)
    assert env.unwrapped.config.task == 2 and env.unwrapped.config.keep_door
    assert torch.equal(layout(env.unwrapped), layout(torchrl_env))
    assert info["optimal_steps"] == int(torchrl_env.optimal_steps())
    wrapped = GymEnv(env_id, task=2, keep_door=True)  # torchrl's wrapper forwards the kwargs
    assert wrapped.unwrapped.config.task == 2


def test_gymnasium_episode_ends_at_the_task_goal():
    env = KeyDoorTreasureGymEnv(size=8, slip=0.0, task=1, render_mode="ansi")
    _, info = env.reset(seed=3)
    dyn = env.dynamics
    steps, terminated = 0, False
    while not terminated and steps < 200:
        obs, reward, terminated, truncated, _ = env.step(expert_action(dyn, 0))
        steps += 1
    assert steps == info["optimal_steps"] and reward == 1.0 and not truncated
    assert tuple(obs["position"].tolist()) == goal_cell(dyn, 0)
    with pytest.raises(RuntimeError, match="terminated"):
        env.step(0)
