"""The env-agnostic interface (issue 12): ragged tilings, CallableCompression, StageEvents."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import Compose, ExcludeTransform, RenameTransform, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_hrl.compression import (
    CallableCompression,
    ConnectedRegionCompression,
    RegionCompression,
)
from torchrl_hrl.envs.gym import ProgressReward, StageEvents
from torchrl_hrl.envs.kdt import KeyDoorTreasureEnv, Stage, TaskEvent


def all_cells(width: int, height: int) -> torch.Tensor:
    """Long ``[width * height, 2]``: every ``(x, y)`` of the grid, row-major."""
    ys, xs = torch.meshgrid(torch.arange(height), torch.arange(width), indexing="ij")
    return torch.stack((xs.flatten(), ys.flatten()), dim=-1)


def tiling_before_issue_12(position: torch.Tensor, size: int, k: int):
    """The formula of RegionCompression before ragged tilings (``size % k == 0`` only)."""
    x, y = position[..., 0], position[..., 1]
    return (y // k) * (size // k) + x // k, (y % k) * k + x % k


# ------------------------------------------------------------------------ RegionCompression
def test_ragged_tiling_golden_values():
    # size 10, blocks of 4: block columns (and rows) cover cells 0-3, 4-7 and the ragged 8-9,
    # so 3 x 3 = 9 regions numbered row-major; local_cell = (y % 4) * 4 + x % 4 as in a full
    # block. E.g. (8, 9) is block column 8 // 4 = 2, block row 9 // 4 = 2: region 2 * 3 + 2 = 8,
    # local (9 % 4) * 4 + 8 % 4 = 4; (7, 6) is block (1, 1): region 4, local 2 * 4 + 3 = 11.
    compression = RegionCompression(size=10, region_size=4)
    assert (compression.num_regions, compression.cells_per_region) == (9, 16)
    cells = torch.tensor([[0, 0], [9, 0], [8, 9], [9, 9], [5, 9], [3, 8], [7, 6]])
    region, local_cell = compression.compress(cells)
    assert region.tolist() == [0, 2, 8, 8, 7, 6, 4]
    assert local_cell.tolist() == [0, 1, 4, 5, 5, 3, 11]
    assert region.dtype == local_cell.dtype == torch.long


def test_ragged_tiling_on_all_cells():
    compression = RegionCompression(size=10, region_size=4)
    region, local_cell = compression.compress(all_cells(10, 10))
    # full blocks hold 16 cells, the right column and bottom row 4 x 2, the corner 2 x 2
    assert torch.bincount(region).tolist() == [16, 16, 8, 16, 16, 8, 8, 8, 4]
    assert local_cell.min() == 0 and local_cell.max() < compression.cells_per_region
    assert sorted(local_cell[region == 8].tolist()) == [0, 1, 4, 5]
    assert sorted(local_cell[region == 2].tolist()) == [0, 1, 4, 5, 8, 9, 12, 13]
    pairs = set(zip(region.tolist(), local_cell.tolist()))
    assert len(pairs) == 100, "(region, local_cell) identifies the cell"


def test_rectangular_grid():
    compression = RegionCompression(size=(6, 4), region_size=4)  # width 6, height 4
    assert compression.num_regions == 2
    region, local_cell = compression.compress(torch.tensor([[5, 3], [3, 3]]))
    assert region.tolist() == [1, 0] and local_cell.tolist() == [3 * 4 + 1, 3 * 4 + 3]
    assert compression.region_bounds(1) == (4, 0, 6, 4)


def test_ragged_region_bounds_match_compress():
    compression = RegionCompression(size=10, region_size=4)
    cells = all_cells(10, 10)
    region = compression.compress(cells)[0]
    for r in range(compression.num_regions):
        x0, y0, x1, y1 = compression.region_bounds(r)
        inside = (cells[:, 0] >= x0) & (cells[:, 0] < x1) & (cells[:, 1] >= y0) & (cells[:, 1] < y1)
        assert torch.equal(region == r, inside)
    assert compression.region_bounds(8) == (8, 8, 10, 10)


@pytest.mark.parametrize("size", range(4, 17))
def test_divisible_sizes_are_bit_identical_to_the_previous_tiling(size):
    cells = all_cells(size, size)
    for k in (d for d in range(1, size + 1) if size % d == 0):
        compression = RegionCompression(size=size, region_size=k)
        assert compression.num_regions == (size // k) ** 2
        assert compression.regions_per_row == size // k
        region, local_cell = compression.compress(cells)
        old_region, old_local_cell = tiling_before_issue_12(cells, size, k)
        assert region.dtype == old_region.dtype and torch.equal(region, old_region)
        assert torch.equal(local_cell, old_local_cell)


def test_ragged_tiling_on_the_env():
    env = TransformedEnv(
        KeyDoorTreasureEnv(size=10, batch_size=(8,), seed=0), RegionCompression(10, 4)
    )
    check_env_specs(env)
    assert env.observation_spec["region"].space.n == 9
    assert env.observation_spec["local_cell"].space.n == 16
    rollout = env.rollout(50, break_when_any_done=False)
    for td in (rollout, rollout["next"]):
        x, y = td["position"][..., 0], td["position"][..., 1]
        assert torch.equal(td["region"], (y // 4) * 3 + x // 4)
        assert torch.equal(td["local_cell"], (y % 4) * 4 + x % 4)


def test_integer_positions_of_any_dtype():
    compression = RegionCompression(size=10, region_size=4)
    cells = all_cells(10, 10)
    region, local_cell = compression.compress(cells.to(torch.int32))
    assert region.dtype == torch.long
    assert torch.equal(region, compression.compress(cells)[0])
    with pytest.raises(TypeError, match="reads integer cells; 'position' has dtype"):
        compression.compress(cells.float())
    with pytest.raises(ValueError, match=r"has shape \(100, 3\)"):
        compression.compress(torch.zeros(100, 3, dtype=torch.long))


def test_tiling_must_cover_a_rectangular_grid():
    env = TransformedEnv(KeyDoorTreasureEnv(size=10), RegionCompression(size=(10, 6)))
    with pytest.raises(ValueError, match=r"positions reach \(9, 9\)\): expected size >= \(10, 10"):
        env.observation_spec  # noqa: B018


@pytest.mark.parametrize("size", [(10, 0), (10,), 2.5, "10"])
def test_bad_sizes(size):
    with pytest.raises(ValueError, match="^size must be a positive integer or a pair"):
        RegionCompression(size=size)


def test_connected_compression_still_needs_full_blocks():
    # it cuts per-block views of the grid, so it keeps the divisibility check
    assert RegionCompression.any_grid and not ConnectedRegionCompression.any_grid
    with pytest.raises(ValueError, match=r"must divide size=10 .* allowed values \[1, 2, 5, 10\]"):
        ConnectedRegionCompression(size=10, region_size=4)


# ----------------------------------------------------------------------- CallableCompression
def tiles_of_four(position: torch.Tensor):
    """The 8x8 tiling in blocks of 4, as a user would write it."""
    x, y = position[..., 0], position[..., 1]
    return (y // 4) * 2 + x // 4, (y % 4) * 4 + x % 4


def test_callable_compression_on_the_env_matches_the_tiling():
    compression = CallableCompression(tiles_of_four, num_regions=4, cells_per_region=16)
    env = TransformedEnv(KeyDoorTreasureEnv(size=8, batch_size=(8,), seed=0), compression)
    check_env_specs(env)
    assert env.observation_spec["region"].space.n == 4
    assert env.observation_spec["region"].shape == (8,)
    rollout = env.rollout(40, break_when_any_done=False)
    reference = RegionCompression(size=8, region_size=4)
    for td in (rollout, rollout["next"]):
        region, local_cell = reference.compress(td["position"])
        assert torch.equal(td["region"], region) and torch.equal(td["local_cell"], local_cell)


def block_and_heading(position: torch.Tensor, direction: torch.Tensor):
    """MiniGrid-style: a 3x3 block of the agent's cell; the cell in it times the direction."""
    x, y = position[..., 0], position[..., 1]
    return (y // 3) * 3 + x // 3, ((y % 3) * 3 + x % 3) * 4 + direction


def test_callable_compression_with_several_inputs_on_a_batch():
    compression = CallableCompression(
        block_and_heading,
        num_regions=9,
        cells_per_region=36,
        in_keys=["agent_pos", "direction"],
    ).set_keys(region="block", local_cell="cell_and_heading")
    batch = TensorDict(
        {
            "agent_pos": torch.tensor([[[0, 0], [4, 1]]]),
            "direction": torch.tensor([[3, 0]]),
            "next": {
                "agent_pos": torch.tensor([[[4, 1], [8, 8]]]),
                "direction": torch.tensor([[0, 2]]),
            },
        },
        batch_size=[1, 2],
    )
    compression(batch)
    # (4, 1): block 0 * 3 + 1 = 1, cell (1 * 3 + 1) = 4, heading 0 -> 16; (8, 8): block 8,
    # cell 2 * 3 + 2 = 8, heading 2 -> 34
    assert batch["block"].tolist() == [[0, 1]] and batch["cell_and_heading"].tolist() == [[3, 16]]
    assert batch["next", "block"].tolist() == [[1, 8]]
    assert batch["next", "cell_and_heading"].tolist() == [[16, 34]]
    assert "region" not in batch.keys() and compression.in_keys == ["agent_pos", "direction"]


def test_callable_compression_errors_name_the_function():
    cells = torch.tensor([[1, 1], [6, 6]])

    def floats(position):
        return position[..., 0].float(), position[..., 1]

    def too_far(position):
        return position[..., 0], position[..., 1]

    def one_output(position):
        return position[..., 0]

    with pytest.raises(TypeError, match="floats returned region of dtype torch.float32"):
        CallableCompression(floats, num_regions=8, cells_per_region=8).compress(cells)
    with pytest.raises(ValueError, match=r"too_far returned region values outside \[0, 4\)"):
        CallableCompression(too_far, num_regions=4, cells_per_region=8).compress(cells)
    with pytest.raises(TypeError, match="one_output must return two tensors"):
        CallableCompression(one_output, num_regions=8, cells_per_region=8).compress(cells)
    # the range check can be skipped for a trusted function
    unchecked = CallableCompression(too_far, num_regions=4, cells_per_region=8, check_range=False)
    assert unchecked.compress(cells)[0].tolist() == [1, 6]


def test_callable_compression_needs_the_batch_shape():
    def with_trailing_dim(position):
        region, local_cell = tiles_of_four(position)
        return region.unsqueeze(-1), local_cell.unsqueeze(-1)

    compression = CallableCompression(with_trailing_dim, num_regions=4, cells_per_region=16)
    td = TensorDict({"position": torch.tensor([[1, 1], [6, 6]])}, batch_size=[2])
    with pytest.raises(
        ValueError, match=r"with_trailing_dim returned .* shape \(2, 1\); .* \(2,\)"
    ):
        compression(td)


def test_callable_compression_arguments():
    with pytest.raises(TypeError, match="fn must be callable"):
        CallableCompression(3, num_regions=4, cells_per_region=16)
    with pytest.raises(ValueError, match="num_regions must be a positive integer"):
        CallableCompression(tiles_of_four, num_regions=0, cells_per_region=16)
    with pytest.raises(ValueError, match="cells_per_region must be a positive integer"):
        CallableCompression(tiles_of_four, num_regions=4, cells_per_region=2.0)
    with pytest.raises(ValueError, match="in_keys must name at least one key"):
        CallableCompression(tiles_of_four, num_regions=4, cells_per_region=16, in_keys=[])
    with pytest.raises(ValueError, match="unknown key names \\['position'\\]"):
        CallableCompression(tiles_of_four, num_regions=4, cells_per_region=16).set_keys(
            position="cell"
        )


# ------------------------------------------------------------------------------- StageEvents
def transition(stage, next_stage, reward, terminated) -> TensorDict:
    """A flat batch of steps from ``stage`` to ``next_stage``."""
    return TensorDict(
        {
            "stage": torch.tensor(stage),
            "next": {
                "stage": torch.tensor(next_stage),
                "reward": torch.tensor(reward).unsqueeze(-1),
                "terminated": torch.tensor(terminated).unsqueeze(-1),
            },
        },
        batch_size=[len(stage)],
    )


def test_stage_events_mapping():
    steps = transition(
        stage=[0, 0, 1, 1, 2, 2, 2, 1, 3],
        next_stage=[0, 1, 2, 1, 2, 2, 2, 0, 3],
        reward=[0.0, 1.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 2.0],
        terminated=[False, False, False, False, True, True, False, False, True],
    )
    events = StageEvents(num_stages=4)(steps)["next", "event"]
    # stay: 0; enter 1: 1; enter 2: 2; stay: 0; terminated with reward > 0: the goal (4);
    # terminated without reward: 0; reward without termination: 0; back to stage 0: 0; goal
    assert events.tolist() == [0, 1, 2, 0, 4, 0, 0, 0, 4]
    assert events.dtype == torch.long


def test_the_goal_wins_over_a_stage_change_in_the_same_step():
    steps = transition(stage=[1], next_stage=[2], reward=[1.0], terminated=[True])
    assert StageEvents(num_stages=3)(steps)["next", "event"].tolist() == [3]


def test_a_custom_goal_rule():
    steps = transition(stage=[0, 1], next_stage=[0, 1], reward=[0.0, 0.0], terminated=[True, False])
    events = StageEvents(num_stages=2, goal_rule=lambda td: td["terminated"])(steps)
    assert events["next", "event"].tolist() == [2, 0]
    with pytest.raises(TypeError, match="goal_rule must return a bool tensor"):
        StageEvents(num_stages=2, goal_rule=lambda td: td["reward"])(steps)
    with pytest.raises(ValueError, match="num_stages must be a positive integer"):
        StageEvents(num_stages=0)


def kdt(interaction: str, size: int, *transforms) -> TransformedEnv:
    env = KeyDoorTreasureEnv(size=size, batch_size=(32,), seed=0, interaction=interaction)
    return TransformedEnv(env, Compose(*transforms))


@pytest.mark.parametrize("interaction", ["contact", "explicit"])
@pytest.mark.parametrize("size", [5, 8])
def test_stage_events_equal_the_key_door_treasure_events(interaction, size):
    env = kdt(interaction, size, StageEvents(num_stages=len(Stage)).set_keys(event="derived"))
    check_env_specs(env)
    torch.manual_seed(0)
    rollout = env.rollout(300, break_when_any_done=False)
    assert torch.equal(rollout["next", "derived"], rollout["next", "event"])
    assert torch.equal(rollout["derived"], rollout["event"])  # 0 after resets, then carried on
    codes = set(rollout["next", "event"].unique().tolist())
    assert codes == set(TaskEvent), f"the rollout should show every event, got {codes}"
    # called directly on the collected [B, T] batch
    batch = rollout.exclude("derived", ("next", "derived"))
    StageEvents(num_stages=len(Stage)).set_keys(event="derived")(batch)
    assert torch.equal(batch["next", "derived"], rollout["next", "event"])


def test_key_door_treasure_without_its_event_codes():
    # the generic path: drop the env's own events and derive them; same seeds, same tensors
    own = kdt("contact", 5)
    generic = kdt("contact", 5, ExcludeTransform("event"), StageEvents(num_stages=len(Stage)))
    torch.manual_seed(0)
    expected = own.rollout(200, break_when_any_done=False)
    torch.manual_seed(0)
    derived = generic.rollout(200, break_when_any_done=False)
    assert torch.equal(derived["next", "position"], expected["next", "position"])
    assert torch.equal(derived["next", "event"], expected["next", "event"])
    assert torch.equal(derived["event"], expected["event"])
    check_env_specs(generic)  # after the rollouts: it steps the env's random stream


# ---------------------------------------------------------------------- renamed keys end to end
def test_renamed_keys_through_an_env_stack():
    env = kdt(
        "contact",
        8,
        RenameTransform(["position", "stage"], ["agent_pos", "phase"]),
        RegionCompression(size=8, region_size=4).set_keys(
            position="agent_pos", region="abstract_state", local_cell="cell_in_region"
        ),
        StageEvents(num_stages=len(Stage)).set_keys(stage="phase", event="sub_goal"),
    )
    check_env_specs(env)
    torch.manual_seed(0)
    rollout = env.rollout(100, break_when_any_done=False)
    assert "position" not in rollout.keys() and "region" not in rollout["next"].keys()
    region, local_cell = tiling_before_issue_12(rollout["next", "agent_pos"], 8, 4)
    assert torch.equal(rollout["next", "abstract_state"], region)
    assert torch.equal(rollout["next", "cell_in_region"], local_cell)
    assert torch.equal(rollout["next", "sub_goal"], rollout["next", "event"])


def test_renamed_reward_and_terminated_on_a_batch():
    steps = transition(stage=[1, 2], next_stage=[2, 2], reward=[1.0, 1.0], terminated=[False, True])
    steps = steps.rename_key_(("next", "reward"), ("next", "gain"))
    steps = steps.rename_key_(("next", "terminated"), ("next", "solved"))
    events = StageEvents(num_stages=3).set_keys(reward="gain", terminated="solved", event="e")
    assert events(steps)["next", "e"].tolist() == [2, 3]
    assert events.in_keys == ["stage", "gain", "solved"] and events.out_keys == ["e"]


# ------------------------------------------------------------------------ ProgressReward
def test_progress_reward_pays_new_highs_and_the_goal_only():
    step = TensorDict(
        {
            "progress": torch.tensor([0, 1, 1, 2, 2]),
            "next": {
                "progress": torch.tensor([1, 1, 1, 2, 2]),
                # a sub-goal; nothing; the dropped key picked up again; the goal; a native
                # MiniGrid reward without an event
                "event": torch.tensor([1, 0, 1, 3, 0]),
                "reward": torch.tensor([[0.0], [0.0], [0.0], [0.7], [0.5]]),
            },
        },
        batch_size=[5],
    )
    out = ProgressReward(goal_event=3, scale=2.0)._step(step, step["next"])
    assert out["reward"].squeeze(-1).tolist() == [2.0, 0.0, 0.0, 2.0, 0.0]
    assert out["reward"].shape == (5, 1)


def test_progress_reward_arguments():
    with pytest.raises(ValueError, match="goal_event"):
        ProgressReward(goal_event=0)
    with pytest.raises(ValueError, match="scale"):
        ProgressReward(goal_event=3, scale=float("nan"))
