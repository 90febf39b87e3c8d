"""The rules of Key-Door-Treasure on hand-built layouts, slip statistics and shortest solutions."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch
from kdt_layouts import hand_built_env, position, step

from torchrl_hrl.envs.kdt import KeyDoorTreasureEnv
from torchrl_hrl.envs.kdt.codes import Action, Stage, TaskEvent
from torchrl_hrl.envs.kdt.dynamics import KeyDoorTreasureConfig, KeyDoorTreasureDynamics

NORTH, EAST, SOUTH, WEST, PICKUP, TOGGLE = Action

# Layout A, size 8 (interior 1..6, goal (6, 6)): inner wall at x = 3, door at (3, 2),
# key at (1, 5), agent at (2, 1).
LAYOUT_A = {"wall_col": 3, "door_row": 2, "key": (1, 5), "agent": (2, 1)}
# Layout B, size 8: a one-cell-wide left room (x = 1) in which the key at (1, 3) sits between
# the agent at (1, 1) and the cell (1, 5) west of the door (2, 5).
LAYOUT_B = {"wall_col": 2, "door_row": 5, "key": (1, 3), "agent": (1, 1)}
# Layout C, size 5 (interior 1..3, goal (3, 3)): door at (2, 1), key at (1, 2), agent at (1, 1).
LAYOUT_C = {"size": 5, "wall_col": 2, "door_row": 1, "key": (1, 2), "agent": (1, 1)}


def manhattan(a: tuple[int, int], b: tuple[int, int]) -> int:
    return abs(a[0] - b[0]) + abs(a[1] - b[1])


def hand_counted_contact(layout: dict) -> int:
    """Start -> key, key -> cell west of the door, bump that opens it, enter it, door -> goal.

    Valid for layouts where each leg is a straight-line (Manhattan) walk, as A, B and C are.
    """
    size = layout.get("size", 8)
    door = (layout["wall_col"], layout["door_row"])
    pre_door = (door[0] - 1, door[1])
    goal = (size - 2, size - 2)
    return (
        manhattan(layout["agent"], layout["key"])
        + manhattan(layout["key"], pre_door)
        + 1
        + 1
        + manhattan(door, goal)
    )


HAND_COUNTED = {
    # A, explicit: (2, 1) -> (2, 5) or (1, 4) next to the key: 4; pickup 1; -> (2, 2): 3;
    # toggle 1; enter the door 1; door -> goal 7.
    ("A", "explicit"): 4 + 1 + 3 + 1 + 1 + 7,
    # B, explicit: (1, 1) -> (1, 2) next to the key: 1; pickup 1; -> (1, 5) through the key's cell:
    # 3; toggle 1; enter 1; (2, 5) -> (6, 6): 5.
    ("B", "explicit"): 1 + 1 + 3 + 1 + 1 + 5,
    # C, explicit: the agent starts next to the key and west of the door: pickup 1, toggle 1,
    # enter 1, (2, 1) -> (3, 3): 3.
    ("C", "explicit"): 1 + 1 + 1 + 3,
}
LAYOUTS = {"A": LAYOUT_A, "B": LAYOUT_B, "C": LAYOUT_C}
# Hand-written shortest solutions, to be replayed with slip 0.
PLANS = {
    ("A", "contact"): [WEST] + [SOUTH] * 4 + [NORTH] * 3 + [EAST] * 6 + [SOUTH] * 4,
    ("A", "explicit"): [SOUTH] * 4 + [PICKUP] + [NORTH] * 3 + [TOGGLE] + [EAST] * 4 + [SOUTH] * 4,
    ("B", "contact"): [SOUTH] * 4 + [EAST] * 6 + [SOUTH],
    ("B", "explicit"): [SOUTH, PICKUP] + [SOUTH] * 3 + [TOGGLE] + [EAST] * 5 + [SOUTH],
    ("C", "contact"): [SOUTH, NORTH, EAST, EAST, EAST, SOUTH, SOUTH],
    ("C", "explicit"): [PICKUP, TOGGLE, EAST, EAST, SOUTH, SOUTH],
}


def expected_optimal_steps(name: str, interaction: str) -> int:
    if interaction == "contact":
        return hand_counted_contact(LAYOUTS[name])
    return HAND_COUNTED[(name, interaction)]


# ------------------------------------------------------------------------------- blocking
def test_walls_block_and_cost_nothing_by_default():
    env = hand_built_env(**LAYOUT_A)
    for action in (NORTH, EAST):  # the outer wall above, the inner wall to the right
        out = step(env, action)
        assert position(env) == (2, 1)
        assert out["reward"].item() == 0.0
        assert out["event"].item() == TaskEvent.NONE


def test_locked_door_blocks_without_key():
    env = hand_built_env(**{**LAYOUT_A, "agent": (2, 2)})
    for _ in range(3):
        out = step(env, EAST)
        assert position(env) == (2, 2)
        assert not out["door_open"].item()
        assert out["reward"].item() == 0.0


def test_key_is_picked_up_on_contact_once():
    env = hand_built_env(**{**LAYOUT_A, "agent": (1, 4)})
    out = step(env, SOUTH)
    assert position(env) == (1, 5)
    assert out["has_key"].item() and out["stage"].item() == Stage.NEED_DOOR
    assert out["event"].item() == TaskEvent.KEY and out["reward"].item() == 1.0
    step(env, NORTH)
    again = step(env, SOUTH)
    assert again["reward"].item() == 0.0 and again["event"].item() == TaskEvent.NONE


def test_door_opens_with_key_agent_stays_then_enters():
    env = hand_built_env(**{**LAYOUT_A, "agent": (1, 4)})
    for action in (SOUTH, NORTH, NORTH, NORTH, EAST):
        step(env, action)
    assert position(env) == (2, 2) and env.dynamics.has_key.item()
    opened = step(env, EAST)
    assert position(env) == (2, 2), "the opening bump does not move the agent"
    assert opened["door_open"].item() and opened["stage"].item() == Stage.DOOR_OPEN
    assert opened["event"].item() == TaskEvent.DOOR and opened["reward"].item() == 1.0
    entered = step(env, EAST)
    assert position(env) == (3, 2)
    assert entered["reward"].item() == 0.0


def test_goal_terminates_with_total_reward_three():
    env = hand_built_env(**LAYOUT_A)
    plan = PLANS[("A", "contact")]
    rewards = []
    for i, action in enumerate(plan):
        out = step(env, action)
        rewards.append(out["reward"].item())
        last = i == len(plan) - 1
        assert out["terminated"].item() == last
        assert out["done"].item() == last
        assert not out["truncated"].item()
    assert sum(rewards) == 3.0
    assert out["event"].item() == TaskEvent.GOAL and out["position"].tolist() == [[6, 6]]


@pytest.mark.parametrize("max_steps", [300, 7])
def test_truncation_at_exactly_max_steps(max_steps):
    env = hand_built_env(**LAYOUT_A, batch=2, max_steps=max_steps)
    for t in range(1, max_steps + 1):
        out = step(env, NORTH)  # into the outer wall: the episode can never end at the goal
        assert out["elapsed_steps"].tolist() == [t, t]
        assert out["truncated"].all().item() == (t == max_steps), t
        assert out["done"].all().item() == (t == max_steps), t
        assert not out["terminated"].any()


# ------------------------------------------------------------------------------- explicit mode
def test_explicit_key_blocks_and_is_picked_up_by_action():
    env = hand_built_env(**{**LAYOUT_A, "agent": (1, 4)}, interaction="explicit")
    out = step(env, SOUTH)
    assert position(env) == (1, 4), "the key blocks in explicit mode"
    assert not out["has_key"].item() and out["reward"].item() == 0.0
    got = step(env, PICKUP)
    assert position(env) == (1, 4)
    assert got["has_key"].item() and got["event"].item() == TaskEvent.KEY
    assert got["reward"].item() == 1.0
    assert step(env, PICKUP)["reward"].item() == 0.0, "the key is picked up once"
    step(env, SOUTH)
    assert position(env) == (1, 5), "the key's cell is free once the key is held"


def test_explicit_pickup_needs_an_adjacent_key():
    env = hand_built_env(**LAYOUT_A, interaction="explicit")  # (2, 1) is far from (1, 5)
    out = step(env, PICKUP)
    assert not out["has_key"].item() and out["reward"].item() == 0.0


def test_explicit_door_toggle_needs_the_key_and_adjacency():
    env = hand_built_env(**{**LAYOUT_A, "agent": (2, 2)}, interaction="explicit")
    assert step(env, TOGGLE)["door_open"].item() is False, "no key: the door stays locked"
    env.dynamics.has_key.fill_(True)
    bumped = step(env, EAST)
    assert position(env) == (2, 2) and not bumped["door_open"].item(), "no opening on contact"
    step(env, SOUTH)
    assert not step(env, TOGGLE)["door_open"].item(), "(2, 3) is not next to the door"
    step(env, NORTH)
    opened = step(env, TOGGLE)
    assert opened["door_open"].item() and opened["event"].item() == TaskEvent.DOOR
    assert opened["reward"].item() == 1.0 and position(env) == (2, 2)
    step(env, EAST)
    assert position(env) == (3, 2)


# ------------------------------------------------------------------------------- bump penalty
def test_bump_penalty_on_blocked_moves_only():
    env = hand_built_env(**{**LAYOUT_A, "agent": (2, 2)}, bump_penalty=0.25)
    assert step(env, EAST)["reward"].item() == -0.25, "locked door"
    assert step(env, SOUTH)["reward"].item() == 0.0, "a free move"
    assert step(env, EAST)["reward"].item() == -0.25, "inner wall"
    env.dynamics.has_key.fill_(True)
    step(env, NORTH)
    assert step(env, EAST)["reward"].item() == 1.0, "the opening bump is not penalised"


def test_bump_penalty_explicit_mode_counts_moves_not_interactions():
    env = hand_built_env(**{**LAYOUT_A, "agent": (1, 4)}, interaction="explicit", bump_penalty=0.5)
    assert step(env, SOUTH)["reward"].item() == -0.5, "the key blocks"
    assert step(env, TOGGLE)["reward"].item() == 0.0, "a useless toggle is not a bump"


# ------------------------------------------------------------------------------- slip
# Executed action recovered from the displacement of an agent in an open cell.
DISPLACEMENT_TO_ACTION = {(0, -1): NORTH, (1, 0): EAST, (0, 1): SOUTH, (-1, 0): WEST, (0, 0): -1}
OPEN_CELL = (5, 4)  # in the right room of layout A: its four neighbours are floor


def executed_actions(slip: float, interaction: str = "contact", batch: int = 1024, steps: int = 20):
    """Intended action NORTH everywhere; returns the executed actions (-1: did not move)."""
    env = hand_built_env(
        **{**LAYOUT_A, "agent": OPEN_CELL}, batch=batch, slip=slip, interaction=interaction
    )
    dyn = env.dynamics
    executed = []
    for _ in range(steps):
        dyn.x.fill_(OPEN_CELL[0])
        dyn.y.fill_(OPEN_CELL[1])
        dyn.step(torch.full((batch,), NORTH))
        moves = zip((dyn.x - OPEN_CELL[0]).tolist(), (dyn.y - OPEN_CELL[1]).tolist())
        executed += [DISPLACEMENT_TO_ACTION[m] for m in moves]
    return torch.tensor(executed)


def assert_binomial_close(successes: int, trials: int, p: float, sigmas: float = 5.0) -> None:
    tolerance = sigmas * math.sqrt(p * (1 - p) / trials)
    assert abs(successes / trials - p) <= tolerance, (successes / trials, p, tolerance)


def test_no_slip_executes_the_intended_action():
    assert (executed_actions(0.0) == NORTH).all()


def test_full_slip_draws_uniformly_from_the_action_set():
    contact = executed_actions(1.0)
    for action in (NORTH, EAST, SOUTH, WEST):
        assert_binomial_close(int((contact == action).sum()), contact.numel(), 1 / 4)
    explicit = executed_actions(1.0, interaction="explicit")
    # pickup and toggle leave the agent in place: 2 of the 6 actions
    assert_binomial_close(int((explicit == -1).sum()), explicit.numel(), 2 / 6)


def test_slip_frequency_is_close_to_default_02():
    slip = KeyDoorTreasureEnv().config.slip
    assert slip == 0.2
    executed = executed_actions(slip)
    # a slip draws one of 4 actions uniformly, so 3 in 4 slips execute another action
    assert_binomial_close(int((executed != NORTH).sum()), executed.numel(), slip * 3 / 4)


# ------------------------------------------------------------------------------- optimal steps
@pytest.mark.parametrize("interaction", ["contact", "explicit"])
@pytest.mark.parametrize("name", ["A", "B", "C"])
def test_optimal_steps_matches_hand_count_and_hand_plan(name, interaction):
    env = hand_built_env(**LAYOUTS[name], interaction=interaction)
    expected = expected_optimal_steps(name, interaction)
    assert env.optimal_steps().tolist() == [expected]
    plan = PLANS[(name, interaction)]
    assert len(plan) == expected
    total = 0.0
    for action in plan:
        out = step(env, action)
        total += out["reward"].item()
    assert out["terminated"].item() and total == 3.0


def test_optimal_steps_observation_after_reset():
    env = KeyDoorTreasureEnv(size=8, batch_size=(16,), seed=3)
    td = env.reset()
    assert torch.equal(td["optimal_steps"], env.optimal_steps())
    assert (td["optimal_steps"] > 0).all()


def simulator(config: KeyDoorTreasureConfig) -> KeyDoorTreasureDynamics:
    """Slip-free dynamics wide enough to expand every ``(x, y, has_key, door_open)`` at once."""
    config = dataclasses.replace(config, slip=0.0)
    return KeyDoorTreasureDynamics(config, num_grids=4 * config.size**2 * config.num_actions)


def shortest_solution(env: KeyDoorTreasureEnv, sim: KeyDoorTreasureDynamics) -> list[int]:
    """Breadth-first search over ``(x, y, has_key, door_open)`` with the env's own rules.

    Every frontier state is expanded by every action in one batched step of ``sim`` given grid
    0's layout; returns the first action sequence that reaches the goal.
    """
    dyn = env.dynamics
    actions = sim.config.num_actions
    for name in ("wall_col", "door_row", "key_x", "key_y"):
        getattr(sim, name).fill_(int(getattr(dyn, name)[0]))
    start = (int(dyn.x[0]), int(dyn.y[0]), False, False)
    parent: dict[tuple, tuple | None] = {start: None}
    frontier = [start]
    while frontier:
        n = len(frontier) * actions
        state = torch.tensor(frontier).repeat_interleave(actions, dim=0)
        sim.x[:n], sim.y[:n] = state[:, 0], state[:, 1]
        sim.has_key[:n], sim.door_open[:n] = state[:, 2].bool(), state[:, 3].bool()
        tried = torch.arange(sim.num_grids) % actions
        _, goal, _ = sim.step(tried)
        reached = zip(
            sim.x[:n].tolist(),
            sim.y[:n].tolist(),
            sim.has_key[:n].tolist(),
            sim.door_open[:n].tolist(),
        )
        next_frontier = []
        for i, child in enumerate(reached):
            if child in parent:
                continue
            parent[child] = (frontier[i // actions], i % actions)
            if goal[i]:
                path = []
                while parent[child] is not None:
                    child, action = parent[child]
                    path.append(action)
                return path[::-1]
            next_frontier.append(child)
        frontier = next_frontier
    raise AssertionError("the goal is unreachable")


@pytest.mark.parametrize("interaction", ["contact", "explicit"])
@pytest.mark.parametrize("size", [5, 8, 11])
def test_bfs_agent_achieves_optimal_steps(size, interaction):
    sim = simulator(KeyDoorTreasureConfig(size=size, interaction=interaction))
    for seed in range(4):
        env = KeyDoorTreasureEnv(size=size, slip=0.0, interaction=interaction, seed=seed)
        env.reset()
        optimal = int(env.optimal_steps()[0])
        plan = shortest_solution(env, sim)
        assert len(plan) == optimal, (size, interaction, seed)
        total = 0.0
        for action in plan:
            out = step(env, action)
            total += out["reward"].item()
        assert out["terminated"].item() and total == 3.0
