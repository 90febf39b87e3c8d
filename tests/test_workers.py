"""Option workers: the two architectures, parameter counts, gradients and training with A2CLoss.

The thesis's reference code had three defects that these tests rule out: heads missing from the
optimiser (never trained), gradients leaking across options, and new options disturbing old ones.
"""

import pytest
import torch
from registries import registry_with
from tensordict import TensorDict
from torchrl.objectives import A2CLoss
from torchrl.objectives.utils import ValueEstimators

from torchrl_hrl.options import OptionRegistry, OptionWorkers, WorkerConfig

SEPARATE = WorkerConfig(architecture="separate")
MULTIHEAD = WorkerConfig(architecture="multihead")
MULTIHEAD_GLOBAL = WorkerConfig(architecture="multihead", trunk_sharing="global")
CONFIGS = [SEPARATE, MULTIHEAD, MULTIHEAD_GLOBAL]


def workers_for(registry, config):
    torch.manual_seed(0)
    return OptionWorkers(registry, config, num_cells=16, num_actions=4)


def test_parameter_counts_of_the_thesis_example():
    """8x8, 4 options, 16 inputs, 64 hidden, 4 actions: 2128 vs 5392 (§3.3, 60.5% fewer)."""
    # The four exploration options (ids 0..3) are never counted: they have no trained network.
    registry = OptionRegistry(num_regions=4, capacity=16)
    registry.register_navigation(torch.tensor([0, 0]), torch.tensor([1, 2]))
    registry.register_task(torch.tensor([0, 0]), torch.tensor([0, 1]), torch.tensor([1, 2]))
    for config in (MULTIHEAD, MULTIHEAD_GLOBAL):
        assert workers_for(registry, config).parameter_count()["policy"] == 2128
    assert workers_for(registry, SEPARATE).parameter_count()["policy"] == 5392
    assert workers_for(registry, MULTIHEAD).parameter_count()["value"] == 1088 + 4 * 65
    assert workers_for(registry, SEPARATE).parameter_count()["value"] == 4 * (1088 + 65)


def test_parameter_counts_follow_sharing_depth_and_capacity():
    registry = registry_with([0, 0, 1, 3], [1, 2, 0, 2])
    assert workers_for(registry, MULTIHEAD).parameter_count()["policy"] == 3 * 1088 + 4 * 260
    assert workers_for(registry, MULTIHEAD_GLOBAL).parameter_count()["policy"] == 1088 + 4 * 260
    deep = WorkerConfig(architecture="multihead", trunk_layers=2, head_layers=2, hidden=32)
    trunk, head = (16 * 32 + 32) + (32 * 32 + 32), (32 * 32 + 32) + (32 * 4 + 4)
    assert workers_for(registry, deep).parameter_count()["policy"] == 3 * trunk + 4 * head
    stored = workers_for(registry, SEPARATE).parameter_count(active_only=False)["policy"]
    # the capacity of 16 but the 4 exploration options, which have no layers (the first block
    # of 32 layers is cut at the capacity)
    assert stored == (16 - 4) * (1088 + 260)


@pytest.mark.parametrize("config", CONFIGS)
@pytest.mark.parametrize("batch_shape", [(5,), (3, 4)])
def test_actor_and_value_on_batches_of_option_ids(config, batch_shape):
    workers = workers_for(registry_with([0, 0], [1, 2]), config)
    td = TensorDict(
        {
            "local_cell": torch.randint(16, batch_shape),
            "option": torch.tensor([0, 4, 5])[torch.randint(3, batch_shape)],
        },
        batch_size=batch_shape,
    )
    workers.value(workers.actor(td))
    assert td["action"].shape == batch_shape and td["action"].dtype == torch.long
    assert td["action_log_prob"].shape == batch_shape
    assert td["state_value"].shape == (*batch_shape, 1)
    # Each row is computed by its own option: a batch equals its rows taken one at a time.
    flat = td.reshape(-1)
    logits = workers.policy_network(flat["local_cell"], flat["option"])
    for row in range(flat.shape[0]):
        alone = workers.policy_network(
            flat["local_cell"][row : row + 1], flat["option"][row : row + 1]
        )
        assert torch.allclose(alone[0], logits[row], atol=1e-6)


@pytest.mark.parametrize("config", CONFIGS)
def test_exploration_options_act_uniformly_without_gradient(config):
    registry = registry_with([0], [1])
    workers = workers_for(registry, config)
    cells = torch.arange(16)
    explore = torch.arange(16) % 4  # the exploration options of the four regions
    logits = workers.policy_network(cells, explore)
    assert torch.equal(logits, torch.zeros(16, 4))
    logits.sum().backward()
    assert all(p.grad is None or not p.grad.any() for p in workers.parameters())


def gradient_rows(parameter):
    return parameter.grad.flatten(1).abs().sum(1).nonzero().flatten().tolist()


def layers_of(options, num_regions=4):
    """The per-option stacks' layers of option ids: exploration ids have none."""
    return [option - num_regions for option in options]


@pytest.mark.parametrize("config", CONFIGS)
def test_gradients_reach_only_the_options_in_the_batch_and_their_trunk(config):
    registry = registry_with([0, 0, 1, 2], [1, 2, 0, 3])  # ids: explore 0..3, then 4..7
    workers = workers_for(registry, config)
    options = torch.tensor([4, 6, 6, 4])  # 0->1 (region 0) and 1->0 (region 1)
    out = workers.policy_network(torch.tensor([0, 5, 9, 15]), options)
    out.square().sum().backward()
    network = workers.policy_network
    for layer in network.head.layers:
        assert gradient_rows(layer.weight) == layers_of([4, 6])
    expected_trunks = {"separate": layers_of([4, 6]), "multihead": [0, 1]}[config.architecture]
    if config.trunk_sharing == "global" and config.architecture == "multihead":
        expected_trunks = [0]
    for layer in network.trunk.layers:
        assert gradient_rows(layer.weight) == expected_trunks
    assert all(p.grad is None for p in workers.value_network.parameters())


def worker_batch(workers, options, *, steps=8):
    """A [B, T] batch of worker transitions as a collector and OptionTermination write it."""
    batch_size = (options.numel(), steps)
    option = options.unsqueeze(-1).expand(batch_size).clone()
    ended = torch.zeros(*batch_size, 1, dtype=torch.bool)
    ended[:, 3::4] = True
    td = TensorDict(
        {
            "local_cell": torch.randint(16, batch_size),
            "option": option,
            "next": {
                "local_cell": torch.randint(16, batch_size),
                "option": option,
                "worker_reward": torch.randn(*batch_size, 1),
                "option_end": ended,
                "option_terminated": ended.clone(),
            },
        },
        batch_size=batch_size,
    )
    with torch.no_grad():
        workers.actor(td)
    return td


def a2c_loss(workers):
    loss = A2CLoss(workers.actor, workers.value, entropy_coeff=0.01)
    loss.set_keys(reward="worker_reward", done="option_end", terminated="option_terminated")
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)
    return loss


def train(loss, optimizer, batch, iterations=3):
    for _ in range(iterations):
        losses = loss(batch.clone())
        total = losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]
        optimizer.zero_grad()
        total.backward()
        optimizer.step()


def head_snapshot(workers):
    return [layer.weight.detach().clone() for layer in workers.policy_network.head.layers] + [
        layer.weight.detach().clone() for layer in workers.value_network.head.layers
    ]


@pytest.mark.parametrize("config", CONFIGS)
def test_a2c_trains_every_used_head_and_only_those(config):
    registry = registry_with([0, 0, 1, 2], [1, 2, 0, 3])
    workers = workers_for(registry, config)
    loss = a2c_loss(workers)
    optimizer = torch.optim.Adam(loss.parameters(), lr=1e-2)
    before = head_snapshot(workers)
    # 0->1, 0->2 and 2->3; 1->0 (id 6) is registered but not in the batch
    train(loss, optimizer, worker_batch(workers, torch.tensor([4, 5, 7])))
    for old, new in zip(before, head_snapshot(workers)):
        changed = (old != new).flatten(1).any(1)
        assert changed.nonzero().flatten().tolist() == layers_of([4, 5, 7])


@pytest.mark.parametrize("config", CONFIGS)
def test_a_new_option_leaves_the_others_untouched_and_trains(config):
    registry = registry_with([0, 0], [1, 2])
    workers = workers_for(registry, config)
    loss = a2c_loss(workers)
    optimizer = torch.optim.Adam(loss.parameters(), lr=1e-2)
    train(loss, optimizer, worker_batch(workers, torch.tensor([4, 5])), iterations=2)
    parameters = {name: p.detach().clone() for name, p in workers.named_parameters()}
    optimizer_state = [
        {key: value.clone() for key, value in optimizer.state[p].items()}
        for group in optimizer.param_groups
        for p in group["params"]
    ]

    new = registry.register_navigation(torch.tensor([1]), torch.tensor([0])).item()
    assert new == 6 and registry.active[new]

    for name, p in workers.named_parameters():
        assert torch.equal(p, parameters[name]), name
    after = [optimizer.state[p] for group in optimizer.param_groups for p in group["params"]]
    for old, current in zip(optimizer_state, after):
        assert old.keys() == current.keys()
        assert all(torch.equal(old[key], current[key]) for key in old)
    # The loss and optimiser built before the discovery train the new option's head.
    before = head_snapshot(workers)
    train(loss, optimizer, worker_batch(workers, torch.tensor([new])), iterations=1)
    (layer,) = layers_of([new])
    for old, current in zip(before, head_snapshot(workers)):
        assert not torch.equal(old[layer], current[layer])


def test_stage_input_is_optional():
    registry = registry_with([0], [1])
    plain = workers_for(registry, SEPARATE)
    staged = workers_for(registry, WorkerConfig(use_stage=True))
    assert plain.actor.in_keys == ["local_cell", "option"]
    assert set(staged.actor.in_keys) == {"local_cell", "option", "stage"}
    cells, options = torch.zeros(3, dtype=torch.long), torch.full((3,), 4)  # navigation 0->1
    logits = staged.policy_network(cells, options, torch.arange(3))
    assert not torch.allclose(logits[0], logits[1]) and not torch.allclose(logits[1], logits[2])
    assert staged.parameter_count()["policy"] == (19 * 64 + 64) + 260


@pytest.mark.parametrize("config", CONFIGS)
def test_state_dict_round_trip(config):
    registry = registry_with([0, 0], [1, 2])
    workers = workers_for(registry, config)
    torch.manual_seed(1)
    restored = OptionWorkers(
        OptionRegistry(num_regions=4, capacity=16), config, num_cells=16, num_actions=4
    )
    restored.load_state_dict(workers.state_dict())
    cells, options = torch.arange(16), torch.tensor([0, 4, 5])[torch.arange(16) % 3]
    assert torch.equal(
        restored.policy_network(cells, options), workers.policy_network(cells, options)
    )
    assert restored.parameter_count() == workers.parameter_count()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"architecture": "shared"}, "architecture"),
        ({"trunk_sharing": "stage"}, "trunk_sharing"),
        ({"hidden": 0}, "hidden"),
        ({"trunk_layers": 0}, "trunk_layers"),
        ({"head_layers": 0}, "head_layers"),
    ],
)
def test_bad_config_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        WorkerConfig(**kwargs)


def test_set_keys_renames_the_inputs_and_outputs_of_actor_and_value():
    workers = workers_for(registry_with([0], [1]), SEPARATE)
    networks = workers.policy_network, workers.value_network
    workers.set_keys(local_cell="cell", option="skill", state_value="value")
    assert (workers.policy_network, workers.value_network) == networks  # same networks
    assert workers.actor.in_keys == ["cell", "skill"]
    assert workers.value.in_keys == ["cell", "skill"] and workers.value.out_keys == ["value"]
    td = TensorDict({"cell": torch.tensor([3, 7]), "skill": torch.tensor([4, 0])}, [2])
    workers.value(workers.actor(td))
    assert {"action", "action_log_prob", "logits", "value"} <= set(td.keys())
    assert "state_value" not in td.keys() and "option" not in td.keys()
    torch.testing.assert_close(td["logits"], workers.policy_network(td["cell"], td["skill"]))


def test_set_keys_rejects_unknown_names():
    workers = workers_for(registry_with([0], [1]), SEPARATE)
    with pytest.raises(ValueError, match=r"\['bogus'\].*accepted: \[.*'local_cell'"):
        workers.set_keys(bogus="x")
