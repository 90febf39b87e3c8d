"""Worker encoders: the ``mlp`` encoder reads any observation keys as one dense vector.

The one-hot encoder is covered by tests/test_workers.py and tests/test_table_evaluation.py; here
the dense one: its config checks, its input (cast, flattened, concatenated), both architectures,
exploration, gradients kept to one option, the parameter count, the keys every consumer carries,
and a short training run that checkpoints and resumes.
"""

import csv
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from registries import registry_with
from tensordict import TensorDict

from torchrl_hrl.data import OptionSegmentRelabeler
from torchrl_hrl.experiment import (
    HRLTrainer,
    KDTEnvConfig,
    ReplayConfig,
    TrainConfig,
)
from torchrl_hrl.experiment.build import worker_in_features
from torchrl_hrl.options import OptionWorkers, WorkerConfig
from torchrl_hrl.options.registry import NAVIGATION

KEYS = ["position", "stage"]  # [*B, 2] and [*B]: three features
SEPARATE = WorkerConfig(architecture="separate", encoder="mlp", input_keys=KEYS)
MULTIHEAD = WorkerConfig(architecture="multihead", encoder="mlp", input_keys=KEYS)
MULTIHEAD_GLOBAL = WorkerConfig(
    architecture="multihead", trunk_sharing="global", encoder="mlp", input_keys=KEYS
)
CONFIGS = [SEPARATE, MULTIHEAD, MULTIHEAD_GLOBAL]


def workers_for(registry, config):
    torch.manual_seed(0)
    return OptionWorkers(registry, config, num_actions=4, in_features=3)


def observations(option, generator_seed=0):
    """Integer positions and stages, as the Key-Door-Treasure env writes them."""
    generator = torch.Generator().manual_seed(generator_seed)
    shape = option.shape
    return {
        "option": option,
        "position": torch.randint(8, (*shape, 2), generator=generator),
        "stage": torch.randint(3, shape, generator=generator),
    }


# ----------------------------------------------------------------------------------- config
@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"encoder": "conv"}, r"worker\.encoder must be one of \('one_hot', 'mlp'\)"),
        ({"encoder": "mlp"}, r"worker\.input_keys must list the observation keys"),
        ({"input_keys": ["position"]}, r"worker\.input_keys must be empty with .*'one_hot'"),
        (
            {"encoder": "mlp", "input_keys": ["position"], "use_stage": True},
            r"worker\.use_stage .* list 'stage' in worker\.input_keys instead",
        ),
        (
            {"encoder": "mlp", "input_keys": ["position"], "table_evaluation": "registered"},
            r"worker\.table_evaluation must be 'auto' or 'rows' with worker\.encoder='mlp'",
        ),
    ],
)
def test_bad_encoder_settings_raise_one_line(kwargs, match):
    with pytest.raises(ValueError, match=match) as error:
        WorkerConfig(**kwargs)
    assert "\n" not in str(error.value)


def test_the_config_is_a_hydra_schema():
    schema = OmegaConf.structured(WorkerConfig)
    assert schema.input_keys == [] and schema.encoder == "one_hot"
    merged = OmegaConf.merge(schema, OmegaConf.from_dotlist(["encoder=mlp", "input_keys=[a,b]"]))
    assert OmegaConf.to_object(merged) == WorkerConfig(encoder="mlp", input_keys=["a", "b"])


def test_the_mlp_needs_its_width():
    with pytest.raises(ValueError, match="in_features"):
        OptionWorkers(registry_with([0], [1]), SEPARATE, num_actions=4)


# ---------------------------------------------------------------------------------- outputs
@pytest.mark.parametrize("config", CONFIGS)
@pytest.mark.parametrize("batch_shape", [(5,), (3, 4)])
def test_actor_and_value_read_the_input_keys(config, batch_shape):
    workers = workers_for(registry_with([0, 0], [1, 2]), config)
    assert workers.actor.in_keys == workers.value.in_keys == ["option", "position", "stage"]
    option = torch.tensor([0, 4, 5])[torch.arange(batch_shape[-1]) % 3].expand(batch_shape)
    td = TensorDict(observations(option), batch_size=batch_shape)
    workers.value(workers.actor(td))
    assert td["logits"].shape == (*batch_shape, 4)
    assert td["action"].shape == td["action_log_prob"].shape == batch_shape
    assert td["state_value"].shape == (*batch_shape, 1)


@pytest.mark.parametrize("config", CONFIGS)
def test_the_input_is_the_float_concatenation_of_the_keys(config):
    """Each row equals the option's own MLP on ``[x, y, stage]``, computed from its weights."""
    registry = registry_with([0, 1], [1, 0])  # 0->1 (id 4, region 0), 1->0 (id 5, region 1)
    network = workers_for(registry, config).policy_network
    option = torch.tensor([4, 5, 5])
    inputs = observations(option)
    out = network(inputs["option"], inputs["position"], inputs["stage"])
    layers = option - 4  # the per-option stacks' layers: exploration ids 0..3 have none
    trunk_ids = {"separate": layers, "multihead": torch.tensor([0, 1, 1])}[config.architecture]
    if config.trunk_sharing == "global" and config.architecture == "multihead":
        trunk_ids = torch.zeros(3, dtype=torch.long)
    (trunk,), (head,) = network.trunk.layers, network.head.layers
    for row in range(3):
        x = torch.tensor([*inputs["position"][row].tolist(), inputs["stage"][row].item()]).float()
        t, o = trunk_ids[row], layers[row]
        hidden = torch.relu(trunk.weight[t] @ x + trunk.bias[t])
        torch.testing.assert_close(out[row], head.weight[o] @ hidden + head.bias[o])


def test_inputs_of_the_wrong_width_are_refused():
    network = workers_for(registry_with([0], [1]), SEPARATE).policy_network
    option = torch.tensor([4, 4])
    with pytest.raises(ValueError, match=r"hold 2 features.*in_features=3"):
        network(option, torch.zeros(2, 2))


@pytest.mark.parametrize("config", CONFIGS)
def test_exploration_options_act_uniformly_without_gradient(config):
    workers = workers_for(registry_with([0], [1]), config)
    explore = torch.arange(12) % 4  # the exploration options of the four regions
    inputs = observations(explore)
    logits = workers.policy_network(explore, inputs["position"], inputs["stage"])
    assert torch.equal(logits, torch.zeros(12, 4))
    logits.sum().backward()
    assert all(p.grad is None or not p.grad.any() for p in workers.parameters())


# -------------------------------------------------------------------------------- gradients
def changed_rows(before, parameter):
    return (before != parameter.detach()).flatten(1).any(1).nonzero().flatten().tolist()


@pytest.mark.parametrize("config", CONFIGS)
def test_a_step_on_one_option_changes_only_its_networks(config):
    registry = registry_with([0, 0, 1], [1, 2, 0])  # ids 4: 0->1, 5: 0->2, 6: 1->0
    workers = workers_for(registry, config)
    network = workers.policy_network
    before = {name: p.detach().clone() for name, p in workers.named_parameters()}
    optimizer = torch.optim.SGD(workers.parameters(), lr=0.1)
    option = torch.tensor([0, 5, 6, 5, 4])
    inputs = observations(option)
    logits = network(inputs["option"], inputs["position"], inputs["stage"])
    # the loss of option 6 alone (the other rows are in the batch but not in the loss)
    logits[option == 6].logsumexp(-1).sum().backward()
    optimizer.step()
    # the layer of id 6 in the per-option stacks is 2 (exploration ids 0..3 have none)
    expected_trunk = {"separate": [2], "multihead": [1]}[config.architecture]
    if config.trunk_sharing == "global" and config.architecture == "multihead":
        expected_trunk = [0]
    for name, parameter in workers.named_parameters():
        if name.startswith("actor"):
            expected = expected_trunk if ".trunk." in name else [2]
        else:
            expected = []  # the critic is not in the loss
        assert changed_rows(before[name], parameter) == expected, name


@pytest.mark.parametrize(
    "config, policy, value",
    [
        # 3 options: trunk 3 * 64 + 64 = 256 each; heads 64 * 4 + 4 = 260 and 64 + 1 = 65
        (SEPARATE, 3 * (256 + 260), 3 * (256 + 65)),
        (MULTIHEAD, 2 * 256 + 3 * 260, 2 * 256 + 3 * 65),  # start regions 0 and 1
        (MULTIHEAD_GLOBAL, 256 + 3 * 260, 256 + 3 * 65),
    ],
)
def test_parameter_counts(config, policy, value):
    workers = workers_for(registry_with([0, 0, 1], [1, 2, 0]), config)
    assert workers.parameter_count() == {"policy": policy, "value": value}
    deep = WorkerConfig(encoder="mlp", input_keys=KEYS, hidden=8, trunk_layers=2, head_layers=2)
    per_option = (3 * 8 + 8) + (8 * 8 + 8) + (8 * 8 + 8) + (8 * 4 + 4)
    assert workers_for(registry_with([0], [1]), deep).parameter_count()["policy"] == per_option


# --------------------------------------------------------------------------------- consumers
def test_the_relabeler_stores_what_the_workers_read():
    registry = registry_with([0], [1])
    workers = workers_for(registry, SEPARATE)
    relabeler = OptionSegmentRelabeler(registry, worker_keys=workers.actor.in_keys)
    nav = torch.tensor([[4]])
    batch = TensorDict(  # one grid, one step: option 0 -> 1 landed in region 2
        {
            "local_cell": torch.tensor([[5]]),
            "position": torch.tensor([[[2, 1]]]),
            "option": nav,
            "action": torch.tensor([[2]]),
            "region": torch.tensor([[0]]),
            "stage": torch.tensor([[0]]),
            "option_start_region": torch.tensor([[0]]),
            "option_start_stage": torch.tensor([[0]]),
            "option_steps": torch.tensor([[0]]),
            "next": {
                "local_cell": torch.tensor([[1]]),
                "position": torch.tensor([[[2, 2]]]),
                "option": nav,
                "option_steps": torch.tensor([[1]]),
                "region": torch.tensor([[2]]),
                "stage": torch.tensor([[0]]),
                "event": torch.tensor([[0]]),
                "worker_reward": torch.tensor([[[-0.1]]]),
                "option_end": torch.tensor([[[True]]]),
                "option_terminated": torch.tensor([[[True]]]),
            },
        },
        [1, 1],
    )
    written = relabeler(batch)
    assert written["option"].tolist() == [4, 5]  # itself and the relabelled 0 -> 2
    assert written["position"].tolist() == [[2, 1], [2, 1]]
    assert written["next", "position"].tolist() == [[2, 2], [2, 2]]
    assert len(relabeler.stored_keys) == len(set(relabeler.stored_keys))  # stage once


def small_config(**overrides) -> TrainConfig:
    settings = {
        "episodes": 8,
        "checkpoint_every": 4,
        "env": KDTEnvConfig(size=8, num_envs=4, max_steps=40),
        "replay": ReplayConfig(batch_size=32),
        "worker": WorkerConfig(encoder="mlp", input_keys=["position", "stage"]),
    }
    config = TrainConfig(**(settings | overrides))
    config.logger.progress = False
    return config


def test_the_width_comes_from_the_env_spec():
    assert worker_in_features(small_config()) == 3
    assert worker_in_features(small_config(worker=WorkerConfig())) is None
    missing = small_config(worker=WorkerConfig(encoder="mlp", input_keys=["position", "pos"]))
    with pytest.raises(ValueError, match=r"'pos' is not an observation.*'position', 'region'"):
        worker_in_features(missing)


def test_a_run_with_mlp_workers_trains_discovers_and_resumes(tmp_path: Path):
    trainer = HRLTrainer.from_config(small_config(), tmp_path)
    summary = trainer.train()
    assert summary["episodes"] == 8 and (tmp_path / "checkpoint.pt").is_file()
    registry = trainer.updater.agent.registry
    assert bool((registry.kind == NAVIGATION).any())
    sample = trainer.updater.buffer.sample()
    assert sample["position"].shape == sample["next", "position"].shape == (32, 2)
    resumed = HRLTrainer.from_config(
        small_config(episodes=12, resume=str(tmp_path)), tmp_path
    ).train()
    assert resumed["episodes"] == 12 and resumed["options"] >= summary["options"]
    with open(tmp_path / "episodes.csv", newline="") as handle:
        episodes = [int(row["episode"]) for row in csv.DictReader(handle)]
    assert episodes == list(range(1, 13))
