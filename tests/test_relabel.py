"""OptionSegmentRelabeler on hand-built segments, and on a real rollout."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import Compose, InitTracker, TransformedEnv
from torchrl.envs.utils import step_mdp

from torchrl_hrl.compression import RegionCompression
from torchrl_hrl.data import OptionSegmentRelabeler
from torchrl_hrl.data.segments import segment_returns, steps_to_segment_end
from torchrl_hrl.envs.kdt import KeyDoorTreasureEnv
from torchrl_hrl.options import (
    HierarchicalPolicy,
    OptionDiscovery,
    OptionRegistry,
    OptionTermination,
    OptionWorkers,
    TabularManager,
    WorkerConfig,
    WorkerReward,
    option_outcome,
)
from torchrl_hrl.options.registry import EXPLORATION, NAVIGATION, TASK

G = 0.99


def _registry():
    """Exploration options 0..3 (from the start), navigation 0 -> 1 (id 4), task (0, key) in
    stage 0 (id 5)."""
    registry = OptionRegistry(num_regions=4, capacity=32)
    registry.register_navigation(torch.tensor([0]), torch.tensor([1]))
    registry.register_task(torch.tensor([0]), torch.tensor([0]), torch.tensor([1]))
    return registry


EXPLORE_0, NAV_0_1, TASK_0_KEY = 0, 4, 5


def step(
    option,
    region,
    next_region=None,
    *,
    reward=0.0,
    end=False,
    terminated=None,
    event=0,
    cell=0,
    next_cell=0,
    start_region=None,
    stage=0,
    steps=0,
):
    """One transition, the option's ``steps``-th; ``end`` marks the last step of its option."""
    next_region = region if next_region is None else next_region
    return {
        "local_cell": cell,
        "option": option,
        "action": 1,
        "region": region,
        "stage": stage,
        "option_start_region": region if start_region is None else start_region,
        "option_start_stage": stage,
        "option_steps": steps,
        ("next", "local_cell"): next_cell,
        ("next", "option"): option,
        ("next", "option_steps"): steps + 1,
        ("next", "region"): next_region,
        ("next", "stage"): stage + (event in (1, 2)),
        ("next", "event"): event,
        ("next", "worker_reward"): [reward],
        ("next", "option_end"): [end],
        ("next", "option_terminated"): [end if terminated is None else terminated],
    }


def batch(*rows, env_rows=None):
    """A [B, T] collector batch from B lists of T steps; ``env_rows``: their global row ids."""
    keys = rows[0][0].keys()
    data = {key: torch.tensor([[s[key] for s in row] for row in rows]) for key in keys}
    td = TensorDict(batch_size=[len(rows), len(rows[0])])
    for key, value in data.items():
        td.set(key, value)
    if env_rows is not None:
        td.set("env_row", torch.tensor(env_rows).unsqueeze(-1).expand(td.shape).clone())
    return td


def _as_rows(written):
    """(option, local_cell, sil_return, last worker_reward) of each written transition."""
    return [
        (int(o), int(c), pytest.approx(float(r), abs=1e-6), pytest.approx(float(w), abs=1e-6))
        for o, c, r, w in zip(
            written["option"],
            written["local_cell"],
            written["sil_return"].squeeze(-1),
            written["next", "worker_reward"].squeeze(-1),
        )
    ]


def test_segment_returns_and_steps_to_end_by_hand():
    reward = torch.tensor([[1.0, 2.0, 3.0, 4.0], [0.5, 0.5, 0.5, 0.5]])
    end = torch.tensor([[False, True, False, True], [True, False, False, True]])
    expected = torch.tensor(
        [[1 + G * 2, 2, 3 + G * 4, 4], [0.5, 0.5 + G * (0.5 + G * 0.5), 0.5 + G * 0.5, 0.5]]
    )
    torch.testing.assert_close(segment_returns(reward, end, G), expected)
    assert steps_to_segment_end(end).tolist() == [[1, 0, 1, 0], [0, 2, 1, 0]]
    with pytest.raises(ValueError, match="same shape"):
        segment_returns(reward, end[:, :2], G)


def test_successful_navigation_is_written_once():
    relabeler = OptionSegmentRelabeler(_registry(), gamma=G)
    written = relabeler(
        batch(
            [
                step(NAV_0_1, 0, cell=1),
                step(NAV_0_1, 0, cell=2),
                step(NAV_0_1, 0, 1, reward=0.8, end=True, cell=3),
            ]
        )
    )
    assert _as_rows(written) == [
        (NAV_0_1, 1, G * G * 0.8, 0.0),
        (NAV_0_1, 2, G * 0.8, 0.0),
        (NAV_0_1, 3, 0.8, 0.8),
    ]
    assert relabeler.pending_steps == 0


def test_navigation_into_another_region_is_also_a_success_of_that_navigation():
    registry = _registry()
    assert registry.navigation_id(torch.tensor(0), torch.tensor(2)) == -1
    relabeler = OptionSegmentRelabeler(registry, gamma=G)
    # a wall bump costs -0.1 on the first step; the option 0 -> 1 ends in region 2 (-0.1)
    written = relabeler(
        batch(
            [
                step(NAV_0_1, 0, reward=-0.1, cell=1),
                step(NAV_0_1, 0, 2, reward=-0.1, end=True, cell=2, next_cell=7),
            ]
        )
    )
    new = int(registry.navigation_id(torch.tensor(0), torch.tensor(2)))
    assert new >= 0 and registry.kind[new] == NAVIGATION and registry.target[new] == 2
    assert _as_rows(written) == [
        # the failure of the intended option, as acted
        (NAV_0_1, 1, -0.1 + G * -0.1, -0.1),
        (NAV_0_1, 2, -0.1, -0.1),
        # the success of 0 -> 2: the bump stays, the end bonus becomes +0.8
        (new, 1, -0.1 + G * 0.8, -0.1),
        (new, 2, 0.8, 0.8),
    ]
    assert written["next", "option"].tolist() == written["option"].tolist()
    assert written["next", "local_cell"].tolist() == [0, 7, 0, 7]
    assert written["next", "option_terminated"].squeeze(-1).tolist() == [False, True] * 2
    assert written["relabeled"].tolist() == [False, False, True, True]


def test_exploration_is_stored_only_as_what_it_achieved():
    registry = _registry()
    relabeler = OptionSegmentRelabeler(registry, gamma=G)
    written = relabeler(
        batch(
            # explores region 0 and walks into region 1 (exploration earns no bonus)
            [step(EXPLORE_0, 0, cell=1), step(EXPLORE_0, 0, 1, end=True, cell=2)],
            # explores region 0 until the step limit, achieving nothing
            [step(EXPLORE_0, 0, cell=1), step(EXPLORE_0, 0, end=True, terminated=False, cell=2)],
        )
    )
    assert _as_rows(written) == [(NAV_0_1, 1, G * 0.8, 0.0), (NAV_0_1, 2, 0.8, 0.8)]


def test_an_unintended_task_event_is_a_success_of_that_task_option():
    registry = _registry()
    relabeler = OptionSegmentRelabeler(registry, gamma=G)
    # navigation 0 -> 1 picks up the key inside region 0 (no bonus for it), then the task
    # option "key in region 0" of stage 0 ... and a door event in region 0, stage 1, not yet known
    written = relabeler(
        batch(
            [step(NAV_0_1, 0, cell=1), step(NAV_0_1, 0, event=1, end=True, cell=2)],
            [
                step(TASK_0_KEY, 0, cell=4),
                step(TASK_0_KEY, 0, event=1, reward=1.0, end=True, cell=5),
            ],
            [
                step(EXPLORE_0, 0, cell=6, stage=1),
                step(EXPLORE_0, 0, event=2, end=True, cell=8, stage=1),
            ],
        )
    )
    door = int(registry.task_id(torch.tensor(0), torch.tensor(2)))
    assert door >= 0 and registry.kind[door] == TASK and registry.task_stage[door] == 1
    assert registry.available[1, 0, door] and not registry.available[0, 0, door]
    assert sorted(_as_rows(written)) == sorted(
        [
            (NAV_0_1, 1, 0.0, 0.0),
            (NAV_0_1, 2, 0.0, 0.0),
            (TASK_0_KEY, 4, G * 1.0, 0.0),  # aimed and achieved: written once
            (TASK_0_KEY, 5, 1.0, 1.0),
            (TASK_0_KEY, 1, G * 1.0, 0.0),  # the navigation segment, relabelled
            (TASK_0_KEY, 2, 1.0, 1.0),
            (door, 6, G * 1.0, 0.0),  # the exploration segment, relabelled
            (door, 8, 1.0, 1.0),
        ]
    )


def test_a_segment_straddling_a_batch_boundary_is_written_whole():
    relabeler = OptionSegmentRelabeler(_registry(), gamma=G)
    first = relabeler(
        batch(
            [
                step(NAV_0_1, 0, 1, reward=0.8, end=True, cell=9),
                step(NAV_0_1, 0, cell=1),
                step(NAV_0_1, 0, cell=2),
            ]
        )
    )
    assert _as_rows(first) == [(NAV_0_1, 9, 0.8, 0.8)]
    assert relabeler.pending_steps == 2
    second = relabeler(
        batch(
            [
                step(NAV_0_1, 0, cell=3),
                step(NAV_0_1, 0, 2, reward=-0.1, end=True, cell=4),
                step(NAV_0_1, 1, cell=5),
            ]
        )
    )
    nav_0_2 = int(relabeler.registry.navigation_id(torch.tensor(0), torch.tensor(2)))
    assert _as_rows(second) == [
        (NAV_0_1, 1, -0.1 * G**3, 0.0),
        (NAV_0_1, 2, -0.1 * G**2, 0.0),
        (NAV_0_1, 3, -0.1 * G, 0.0),
        (NAV_0_1, 4, -0.1, -0.1),
        (nav_0_2, 1, 0.8 * G**3, 0.0),
        (nav_0_2, 2, 0.8 * G**2, 0.0),
        (nav_0_2, 3, 0.8 * G, 0.0),
        (nav_0_2, 4, 0.8, 0.8),
    ]
    assert relabeler.pending_steps == 1
    relabeler.reset()
    assert relabeler.pending_steps == 0


def test_state_dict_round_trip_keeps_the_unfinished_segments():
    registry = _registry()
    relabeler = OptionSegmentRelabeler(registry, gamma=G)
    relabeler(batch([step(NAV_0_1, 0, cell=1), step(NAV_0_1, 0, cell=2)]))
    restored = OptionSegmentRelabeler(registry, gamma=G)
    restored.load_state_dict(relabeler.state_dict())
    assert restored.pending_steps == 2
    written = restored(batch([step(NAV_0_1, 0, 1, reward=0.8, end=True, cell=3)]))
    assert _as_rows(written) == [
        (NAV_0_1, 1, G * G * 0.8, 0.0),
        (NAV_0_1, 2, G * 0.8, 0.0),
        (NAV_0_1, 3, 0.8, 0.8),
    ]
    with pytest.raises(ValueError, match="max_option_steps"):
        OptionSegmentRelabeler(registry, max_option_steps=3).load_state_dict(relabeler.state_dict())
    fresh = OptionSegmentRelabeler(registry)
    fresh.load_state_dict(OptionSegmentRelabeler(registry).state_dict())
    assert fresh.pending_steps == 0


def test_segments_stop_at_a_grid_episode_end():
    relabeler = OptionSegmentRelabeler(_registry(), gamma=G)
    # the episode is truncated during option 0 -> 1 (the option ends, no bootstrap flag);
    # the next episode starts a new segment of the same option whose rewards stay apart
    written = relabeler(
        batch(
            [
                step(NAV_0_1, 0, reward=-0.1, cell=1),
                step(NAV_0_1, 0, reward=0.0, end=True, terminated=False, cell=2),
                step(NAV_0_1, 0, cell=3),
                step(NAV_0_1, 0, 1, reward=0.8, end=True, cell=4),
            ]
        )
    )
    assert _as_rows(written) == [
        (NAV_0_1, 1, -0.1, -0.1),
        (NAV_0_1, 2, 0.0, 0.0),
        (NAV_0_1, 3, G * 0.8, 0.0),
        (NAV_0_1, 4, 0.8, 0.8),
    ]


def test_several_grids_in_one_batch_stay_apart():
    relabeler = OptionSegmentRelabeler(_registry(), gamma=G)
    written = relabeler(
        batch(
            [
                step(NAV_0_1, 0, 1, reward=0.8, end=True, cell=1),
                step(NAV_0_1, 0, cell=2),
                step(NAV_0_1, 0, cell=3),
            ],
            [
                step(NAV_0_1, 0, cell=11),
                step(NAV_0_1, 0, cell=12),
                step(NAV_0_1, 0, 1, reward=0.8, end=True, cell=13),
            ],
        )
    )
    # grid 0's unfinished segment must not borrow grid 1's success
    assert _as_rows(written) == [
        (NAV_0_1, 1, 0.8, 0.8),
        (NAV_0_1, 11, G * G * 0.8, 0.0),
        (NAV_0_1, 12, G * 0.8, 0.0),
        (NAV_0_1, 13, 0.8, 0.8),
    ]
    assert relabeler.pending_steps == 2


def test_bad_input_raises():
    relabeler = OptionSegmentRelabeler(_registry(), max_option_steps=2)
    with pytest.raises(ValueError, match="max_option_steps"):
        relabeler(batch([step(NAV_0_1, 0)] * 3))
    relabeler.reset()
    relabeler(batch([step(NAV_0_1, 0)]))
    with pytest.raises(ValueError, match="env rows"):
        relabeler(batch([step(NAV_0_1, 0)], [step(NAV_0_1, 0)]))
    with pytest.raises(ValueError, match=r"\[B, T\]"):
        relabeler(batch([step(NAV_0_1, 0)])[0])
    relabeler.reset()
    relabeler(batch([step(NAV_0_1, 0)]))
    with pytest.raises(ValueError, match="reset"):  # a new option without an end before it
        relabeler(batch([step(EXPLORE_0, 0, end=True)]))
    with pytest.raises(ValueError, match="max_option_steps"):
        OptionSegmentRelabeler(_registry(), max_option_steps=0)
    with pytest.raises(ValueError, match="gamma"):
        OptionSegmentRelabeler(_registry(), gamma=1.5)


def test_env_row_batches_may_hold_any_subset_of_the_rows():
    """As an asynchronous collector delivers them: each batch some rows, in any order."""
    relabeler = OptionSegmentRelabeler(_registry(), gamma=G)
    first = relabeler(
        batch(
            [step(NAV_0_1, 0, cell=10)],
            [step(NAV_0_1, 0, cell=20)],
            [step(NAV_0_1, 0, cell=30)],
            env_rows=[0, 1, 2],
        )
    )
    assert first.batch_size == (0,) and relabeler.pending_steps == 3
    relabeler(batch([step(NAV_0_1, 0, cell=31, steps=1)], env_rows=[2]))
    assert relabeler.pending_steps == 4
    third = relabeler(
        batch(
            [step(NAV_0_1, 0, 1, reward=0.8, end=True, cell=11, steps=1)],
            [step(NAV_0_1, 0, cell=21, steps=1)],
            env_rows=[0, 1],
        )
    )
    assert _as_rows(third) == [(NAV_0_1, 10, G * 0.8, 0.0), (NAV_0_1, 11, 0.8, 0.8)]
    assert relabeler.pending_steps == 4  # rows 1 and 2: two steps each
    fourth = relabeler(
        batch(
            [step(NAV_0_1, 0, 1, reward=0.8, end=True, cell=32, steps=2)],
            [step(NAV_0_1, 0, 2, reward=-0.1, end=True, cell=22, steps=2)],
            env_rows=[2, 1],
        )
    )
    nav_0_2 = int(relabeler.registry.navigation_id(torch.tensor(0), torch.tensor(2)))
    assert _as_rows(fourth) == [
        (NAV_0_1, 30, G * G * 0.8, 0.0),  # env row 2, the batch's first row
        (NAV_0_1, 31, G * 0.8, 0.0),
        (NAV_0_1, 32, 0.8, 0.8),
        (NAV_0_1, 20, -0.1 * G * G, 0.0),  # env row 1: astray into region 2
        (NAV_0_1, 21, -0.1 * G, 0.0),
        (NAV_0_1, 22, -0.1, -0.1),
        (nav_0_2, 20, 0.8 * G * G, 0.0),
        (nav_0_2, 21, 0.8 * G, 0.0),
        (nav_0_2, 22, 0.8, 0.8),
    ]
    assert relabeler.pending_steps == 0


def test_the_first_env_row_batch_may_skip_rows():
    relabeler = OptionSegmentRelabeler(_registry(), gamma=G)
    relabeler(batch([step(NAV_0_1, 0, cell=1)], [step(NAV_0_1, 0, cell=2)], env_rows=[0, 2]))
    assert relabeler.pending_steps == 2


def test_a_later_env_row_batch_may_bring_new_rows():
    relabeler = OptionSegmentRelabeler(_registry(), gamma=G)
    relabeler(batch([step(NAV_0_1, 0, cell=1)], env_rows=[0]))
    relabeler(batch([step(NAV_0_1, 0, cell=2)], env_rows=[1]))
    assert relabeler.pending_steps == 2


def test_an_env_row_segment_whose_next_steps_never_arrived_is_dropped():
    """Row 0's second batch does not continue its held-over step (an asynchronous collector
    dropped the batch in between): the step is dropped and counted, the new one is kept."""
    relabeler = OptionSegmentRelabeler(_registry(), gamma=G)
    relabeler(batch([step(NAV_0_1, 0, cell=1)], [step(NAV_0_1, 0, cell=2)], env_rows=[0, 1]))
    written = relabeler(
        batch(
            [step(NAV_0_1, 0, cell=3, steps=3)],
            [step(NAV_0_1, 0, cell=4, steps=1)],
            env_rows=[0, 1],
        )
    )
    assert written.shape[0] == 0
    assert relabeler.dropped_steps == 1
    assert relabeler.pending_steps == 3  # row 0: the new step; row 1: both steps
    written = relabeler(
        batch(
            [step(NAV_0_1, 0, 1, cell=5, steps=4, end=True, reward=0.8)],
            [step(NAV_0_1, 0, 1, cell=6, steps=2, end=True, reward=0.8)],
            env_rows=[0, 1],
        )
    )
    cells = sorted(written["local_cell"].tolist())
    assert cells == [2, 3, 4, 5, 6]  # cell 1 was dropped with its lost continuation


def test_stored_keys_follow_set_keys():
    relabeler = OptionSegmentRelabeler(_registry())
    assert set(relabeler.stored_keys) == set(step(0, 0).keys())
    relabeler.set_keys(option="skill", worker_reward="skill_reward", sil_return="skill_return")
    assert "skill" in relabeler.stored_keys and ("next", "skill") in relabeler.stored_keys
    assert ("next", "skill_reward") in relabeler.stored_keys
    assert not {"option", ("next", "option"), ("next", "worker_reward")} & set(
        relabeler.stored_keys
    )
    data = batch([step(NAV_0_1, 0, 2, reward=-0.1, end=True, cell=3)])
    for old, new in [("option", "skill"), (("next", "option"), ("next", "skill"))]:
        data.rename_key_(old, new)
    data.rename_key_(("next", "worker_reward"), ("next", "skill_reward"))
    written = relabeler(data)
    nav_0_2 = int(relabeler.registry.navigation_id(torch.tensor(0), torch.tensor(2)))
    assert written["skill"].tolist() == [NAV_0_1, nav_0_2]
    assert written["next", "skill"].tolist() == [NAV_0_1, nav_0_2]
    assert written["skill_return"].squeeze(-1).tolist() == pytest.approx([-0.1, 0.8])
    assert written["next", "skill_reward"].squeeze(-1).tolist() == pytest.approx([-0.1, 0.8])
    assert "option" not in written.keys() and "sil_return" not in written.keys()


def test_set_keys_rejects_unknown_names():
    with pytest.raises(ValueError, match=r"\['bogus'\].*accepted: \[.*'env_row'"):
        OptionSegmentRelabeler(_registry()).set_keys(bogus="x")


def test_a_real_rollout_is_written_completely_and_consistently():
    """Every finished step of a trained option is written once; relabels match option_outcome.

    The learner's pipeline: OptionDiscovery and WorkerReward on each collected batch, then the
    relabeler."""
    torch.manual_seed(0)
    rows, steps = 16, 10
    compression = RegionCompression(size=8, region_size=4)
    registry = OptionRegistry(num_regions=compression.num_regions, capacity=64)
    workers = OptionWorkers(registry, WorkerConfig(), num_cells=16, num_actions=4)
    policy = HierarchicalPolicy(TabularManager(registry), workers.actor)
    termination = OptionTermination()
    discovery, worker_reward = OptionDiscovery(registry), WorkerReward(registry)
    env = TransformedEnv(
        KeyDoorTreasureEnv(size=8, batch_size=(rows,), seed=0),
        Compose(compression, InitTracker(), policy.primer(batch_size=(rows,)), termination),
    )
    relabeler = OptionSegmentRelabeler(registry, max_option_steps=termination.max_steps)
    state, rollouts, written = env.reset(), [], []
    for _ in range(3):
        rollout = env.rollout(
            steps, policy, tensordict=state, auto_reset=False, break_when_any_done=False
        )
        state = step_mdp(rollout[:, -1])
        rollout = worker_reward(discovery(rollout))
        rollouts.append(rollout)
        written.append(relabeler(rollout))
    assert registry.num_options > compression.num_regions  # discovered on the learner side
    acted, written = torch.cat(rollouts, 1), torch.cat(written)

    # the acted steps of trained options that a later option_end closes, counted directly
    end = acted["next", "option_end"].squeeze(-1)
    closed = end.flip(1).cumsum(1).flip(1) > 0
    trained = registry.kind[acted["option"]] != EXPLORATION
    originals = written[~written["relabeled"]]
    assert originals.numel() == int((closed & trained).sum())
    assert relabeler.pending_steps == int((~closed).sum())
    assert written["relabeled"].any()

    # a written step is a step of the option it names: its last step earns that option's bonus
    # (the env has no bump penalty by default), every other step earns nothing
    last = written["next", "option_end"].squeeze(-1)
    bonus = option_outcome(
        kind=registry.kind[written["option"]],
        target=registry.target[written["option"]],
        start_region=written["option_start_region"],
        next_region=written["next", "region"],
        event=written["next", "event"],
        ended=last,
    )
    torch.testing.assert_close(written["next", "worker_reward"].squeeze(-1), bonus)
    torch.testing.assert_close(written["sil_return"][last], written["next", "worker_reward"][last])
    assert (registry.kind[written["option"]] != EXPLORATION).all()
    relabels = written[written["relabeled"]]
    assert (registry.kind[relabels["option"]] != EXPLORATION).all()
    assert (bonus[written["relabeled"] & last] > 0).all()
