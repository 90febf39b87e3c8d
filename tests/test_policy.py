"""HierarchicalPolicy inside torchrl's Collector over the batched env (B=64)."""

import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs import Compose, InitTracker, TransformedEnv

from torchrl_hrl.compression import RegionCompression
from torchrl_hrl.envs.kdt import KeyDoorTreasureEnv
from torchrl_hrl.options import (
    HierarchicalPolicy,
    MissingOptionStateError,
    OptionDiscovery,
    OptionRegistry,
    OptionTermination,
    OptionWorkers,
    TabularManager,
    WorkerConfig,
)
from torchrl_hrl.options.registry import EXPLORATION, NAVIGATION

B = 64
STEPS = 16


def build(architecture="multihead", size=8, seed=0):
    torch.manual_seed(seed)
    compression = RegionCompression(size=size, region_size=4)
    registry = OptionRegistry(num_regions=compression.num_regions, capacity=128)
    workers = OptionWorkers(
        registry,
        WorkerConfig(architecture=architecture),
        num_cells=compression.cells_per_region,
        num_actions=4,
    )
    manager = TabularManager(registry)
    policy = HierarchicalPolicy(manager, workers.actor)
    env = TransformedEnv(
        KeyDoorTreasureEnv(size=size, batch_size=(B,), seed=seed),
        Compose(
            compression,
            InitTracker(),
            policy.primer(batch_size=(B,)),
            OptionTermination(),
        ),
    )
    return env, policy, workers


def collect(env, policy, batches, on_batch=None):
    collector = Collector(env, policy, frames_per_batch=B * STEPS, total_frames=B * STEPS * batches)
    collected = []
    for batch in collector:
        collected.append(batch.clone())
        if on_batch is not None:
            on_batch(batch)
    collector.shutdown()
    return collected


SETTINGS = {"separate": 16, "multihead": 8}  # architecture: grid size


@pytest.fixture(scope="module", params=list(SETTINGS))
def run(request):
    env, policy, _ = build(request.param, size=SETTINGS[request.param])
    registry = policy.manager.registry
    sizes = []

    discovery = OptionDiscovery(registry)

    def learn(batch):
        discovery(batch)
        policy.manager.update(**policy.manager.completed_options(batch))
        sizes.append(registry.num_options)

    batches = collect(env, policy, batches=4, on_batch=learn)
    return batches, policy, sizes, request.param


def test_batches_have_the_collector_shape(run):
    batches, *_ = run
    assert [batch.batch_size for batch in batches] == [torch.Size([B, STEPS])] * 4


def check_continuity(before, after):
    """``after`` is the step following ``before`` (both [B] slices of collector batches)."""
    ended = before["next", "option_end"].squeeze(-1)
    new = after["option_steps"] == 0
    # A new option is chosen exactly where the previous one ended.
    assert torch.equal(new, ended)
    kept = ~ended
    for key in ("option", "option_start_region", "option_start_stage", "option_steps"):
        assert torch.equal(after[key][kept], before["next", key][kept]), key
    assert torch.equal(after["option_start_region"][new], after["region"][new])
    assert torch.equal(after["option_start_stage"][new], after["stage"][new])


def test_options_persist_across_steps_and_batches(run):
    batches, *_ = run
    for index, batch in enumerate(batches):
        for t in range(STEPS - 1):
            check_continuity(batch[:, t], batch[:, t + 1])
        if index + 1 < len(batches):
            check_continuity(batch[:, -1], batches[index + 1][:, 0])


def test_chosen_options_were_available(run):
    batches, policy, *_ = run
    registry = policy.manager.registry
    for batch in batches:
        available = registry.available[
            batch["option_start_stage"], batch["option_start_region"], batch["option"]
        ]
        assert available.all()


def test_options_end_within_their_step_limit(run):
    batches, *_ = run
    for batch in batches:
        assert batch["next", "option_steps"].max() <= 6
        assert (batch["next", "option_end"].squeeze(-1) | (batch["next", "option_steps"] < 6)).all()


def test_discovered_options_grow_as_the_agent_explores(run):
    _, policy, sizes, _ = run
    registry = policy.manager.registry
    # from the regions' exploration options on: every grid walks the one world's layout
    assert sizes == sorted(sizes) and sizes[0] > registry.num_regions
    assert (registry.kind == NAVIGATION).any()


def test_manager_learns_from_collected_options(run):
    _, policy, *_ = run
    assert policy.manager.q_table.count_nonzero() > 0


def test_in_place_changes_reach_the_running_collector():
    """Options discovered after a batch, and a Q-table written after it, steer the next batch
    of the same collector (a single-process Collector runs the very policy object)."""
    env, policy, _ = build("multihead")
    manager, registry = policy.manager, policy.manager.registry
    discovery = OptionDiscovery(registry)
    snapshot = {}

    def prefer_trained_options(batch):
        if snapshot:
            return
        discovery(batch)
        manager.epsilon_min = 0.0
        manager.episodes.fill_(10_000)
        manager.q_table.copy_((registry.kind != EXPLORATION).float().expand_as(manager.q_table))
        snapshot["available"] = registry.available.clone()
        snapshot["trained"] = registry.kind != EXPLORATION

    first, second = collect(env, policy, batches=2, on_batch=prefer_trained_options)
    # before any discovery only the exploration options exist
    assert (registry.kind[first["option"]] == EXPLORATION).all()
    new = second["option_steps"] == 0
    stage, region = second["option_start_stage"][new], second["option_start_region"][new]
    has_trained = (snapshot["available"][stage, region] & snapshot["trained"]).any(-1)
    chosen_trained = registry.kind[second["option"][new]] != EXPLORATION
    assert has_trained.any()
    assert torch.equal(chosen_trained, has_trained)


def test_policy_without_its_option_state_names_what_is_missing():
    """The policy on an env without the option transforms: one error naming the keys."""
    _, policy, _ = build("multihead")
    bare = TransformedEnv(
        KeyDoorTreasureEnv(size=8, batch_size=(B,), seed=0),
        RegionCompression(size=8, region_size=4),
    )
    with pytest.raises(MissingOptionStateError, match="is_init.*option_end.*OptionTermination"):
        policy(bare.reset())


def test_policy_round_trips_through_state_dict(run):
    _, policy, _, architecture = run
    _, restored, _ = build(architecture, size=SETTINGS[architecture], seed=1)
    restored.load_state_dict(policy.state_dict())
    registry, other = policy.manager.registry, restored.manager.registry
    assert other.num_options == registry.num_options
    assert torch.equal(other.available, registry.available)
    assert torch.equal(restored.manager.q_table, policy.manager.q_table)
    for (name, p), (_, q) in zip(policy.named_parameters(), restored.named_parameters()):
        assert torch.equal(p, q), name
